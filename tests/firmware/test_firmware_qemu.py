"""The firmware on a Cortex-M4F in QEMU (mps2-an386) against the host's float32 build.

Skipped only when arm-none-eabi-gcc or qemu-system-arm is missing AND the environment
variable PIEZOCTL_REQUIRE_ARM is unset; with it set (CI) a missing tool is a failure.
QEMU always runs under `timeout`, so a hung image fails instead of hanging the run.

Tolerance (host f32 cffi vs target). Both sides compile the same C with -std=c11 (GCC then
uses -ffp-contract=off: no fused multiply-add on either side), use IEEE-754 binary32 with
round-to-nearest, correctly rounded sqrt (VSQRT.F32 / SQRTSS), and keep subnormals (the
M4's FPSCR.FZ is 0 after reset). So the outputs are expected to be bit-identical, and the
test reports how many are. The asserted tolerance leaves room for a toolchain that does
contract a*b+c into an FMA (one rounding less per term): the law (13) is a sum of terms
of up to ~500 V that cancel to |u| <= 80 V, so a few float32 ulps of those terms (ulp(512)
= 6.1e-5 V) may show in u. Tolerance: 1e-3 V (16 ulp of the largest term, 1.25e-5 of the
80 V range) + 1e-6 relative for u, u_unsat, fhat; 1e-9 + 1e-6 rel for s (terms ~1e-2:
ulp ~1e-9); 1e-6 relative + 1e-15 for z. Status words must be equal.
"""

from __future__ import annotations

import math
import os
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "controller_c" / "firmware" / "tools"))
import fwrun  # noqa: E402

RATE_HZ = 10000
N_STEPS = 1200  # PZ_SELFTEST_N
PZ_STATUS_SATURATED, PZ_STATUS_INT_HELD, PZ_FAULT_INPUT = 0x100, 0x200, 0x1
TOL = {  # signal: (absolute, relative)
    "u": (1e-3, 1e-6),
    "u_unsat": (1e-3, 1e-6),
    "s": (1e-9, 1e-6),
    "z": (1e-15, 1e-6),
    "fhat": (1e-3, 1e-6),
}
NAMES = ("u", "u_unsat", "s", "z", "fhat")

_missing = fwrun.tools_missing()
if _missing and not os.environ.get("PIEZOCTL_REQUIRE_ARM"):
    pytest.skip(f"ARM toolchain / QEMU not installed: {_missing}", allow_module_level=True)


@pytest.fixture(scope="module")
def build(firmware_build):
    out, log = firmware_build(f"RATE_HZ={RATE_HZ}")
    assert "Size report" in log
    return out


@pytest.fixture(scope="module")
def selftest(build):
    return fwrun.run_selftest(build / "piezoctl_selftest.elf")


def host_controller():
    from piezoctl.laws.controller import Icsmc, IcsmcParams

    return Icsmc(IcsmcParams.from_toml("icsmc_paper", Ts=1.0 / RATE_HZ), precision="f32")


def test_selftest_boots_and_exits_zero(selftest):
    assert selftest.returncode == 0, selftest.raw[-2000:]
    assert selftest.banner.startswith("PZFW selftest board=mps2-an386 controller=icsmc_paper")
    assert selftest.end
    assert len(selftest.steps) == N_STEPS
    words = [w for step in selftest.steps for w in step]
    assert fwrun.fnv1a(words) == selftest.checksum  # nothing lost or garbled on the UART


def test_target_matches_host_float32(selftest):
    ctl = host_controller()
    worst = dict.fromkeys(NAMES, 0.0)
    exact = 0
    for k, ((x, r), words) in enumerate(zip(fwrun.synthetic_inputs(N_STEPS), selftest.steps)):
        ref = ctl.step(x, r)
        tgt = [fwrun.f32(w) for w in words[:5]]
        assert words[5] == ref.status, f"step {k}: status {words[5]:#x} != host {ref.status:#x}"
        same = True
        for name, t in zip(NAMES, tgt):
            h = getattr(ref, name)
            assert math.isfinite(t), f"step {k}: target {name} = {t}"
            d = abs(t - h)
            atol, rtol = TOL[name]
            assert d <= atol + rtol * abs(h), f"step {k}: {name} target {t!r} host {h!r}"
            worst[name] = max(worst[name], d)
            same &= t == h
        exact += same
    print(f"\nhost-vs-target: {exact}/{N_STEPS} steps bit-identical; max |diff| "
          + ", ".join(f"{n}={worst[n]:.3g}" for n in NAMES))


def test_sequence_covers_the_branches(selftest):
    """The synthetic inputs exercise every path of the step, not just the linear one."""
    status = [w[5] for w in selftest.steps]
    fhat = [abs(fwrun.f32(w[4])) for w in selftest.steps]
    assert sum(s == 0 for s in status) > 50                      # unsaturated law
    assert sum(bool(s & PZ_STATUS_SATURATED) for s in status) > 50
    assert any(s & PZ_STATUS_INT_HELD for s in status)           # anti-windup
    assert sum(bool(s & PZ_FAULT_INPUT) for s in status) == N_STEPS // 397  # NaN input
    # Sliding MRC elements: the largest |Q| would give a linear (no slip) estimate above
    # h_p * sum(e_rc), the most the clipped elements can give; |fhat| gets near that bound
    # but never above it.
    h_p, area = 0.000267, 0.0343 * 0.0524
    beta = (0.30868e6, 0.23188e6, 0.18356e6, 0.41700e6)
    limit = h_p * (0.08996e6 + 0.13515e6 + 0.16048e6 + 0.16529e6)
    q_max = max(abs(x[2]) for x, _ in fwrun.synthetic_inputs(N_STEPS))
    assert h_p * sum(beta) * q_max / area > 1.1 * limit
    assert 0.8 * limit < max(fhat) <= limit * (1 + 1e-6)


def test_step_budget_is_measured(selftest):
    cal_instr, cal_ticks, hz = selftest.cal
    assert hz == 25_000_000 and cal_instr / cal_ticks == pytest.approx(40.0, rel=0.01)
    instr = {}
    for name in ("paper4_small", "paper4_sat", "mrc5_slip_worst", "codec_only",
                 "full_paper4_sat", "full_mrc5_worst"):
        n, t_step, t_base = selftest.bench[name][:3]
        instr[name] = (t_step - t_base) * selftest.instr_per_tick() / n
        assert 50 < instr[name] < 20000, (name, instr[name])
    for name in ("codec_only", "full_paper4_sat", "full_mrc5_worst"):
        assert selftest.bench[name][5] == 0, f"{name}: frames not decoded"
    # the whole control step costs more than its parts
    assert instr["full_mrc5_worst"] > instr["mrc5_slip_worst"] + instr["codec_only"]


# The control image over the UART (protocol v1 frames, observer + ICSMC, watchdog, params,
# bad frames) is tested in test_hil_qemu.py.
