"""The filter stage on the target (issue 22.3): a controller preset's ``[filter]`` (a notch)
is uploaded to the firmware servo (FILT_N, FILT_SEL, FILT_B0..FILT_A2, FILT_LIMIT, every
value read back), the ISR runs pz_filter on the law's command in float32, and ``make
hil-servo`` on a 0.2 s step in QEMU gives the log of the float32 twin
(piezoctl.engines.servo_reference, the same C chain) to the bit. On 5d8412b ``target run``
refused such a preset (exit 2, "does not run yet"). ``run --remote`` (the co-processor's
ControlRequest step) still refuses it, in one line."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from piezoctl_core.config import config_dir

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "controller_c" / "firmware" / "tools"))
import fwrun  # noqa: E402

_missing = fwrun.tools_missing()
if _missing:
    pytest.skip(f"ARM toolchain / QEMU not installed: {_missing}", allow_module_level=True)

BIN = Path(sys.executable).parent
NOTCH = "[filter]\nnotch_hz = [300.0, 900.0]\nnotch_width_hz = [60.0, 180.0]\n"


def _files(tmp: Path, with_filter: bool = True) -> Path:
    base = (config_dir() / "controllers" / "icsmc_paper.toml").read_text()
    base = base.replace('nominal_plant = "paper"',
                        f'nominal_plant = "{config_dir() / "plants" / "paper.toml"}"')
    ctrl = tmp / ("icsmc_paper_notch.toml" if with_filter else "icsmc_paper_plain.toml")
    ctrl.write_text(base + ("\n" + NOTCH if with_filter else ""))
    exp = tmp / f"step_{ctrl.stem}.toml"
    exp.write_text(f'[experiment]\nname = "step_{ctrl.stem}"\nplant = "paper"\n'
                   f'controller = "{ctrl}"\nduration = 0.2\nrate_hz = 10000.0\n'
                   '[reference]\nkind = "step"\namplitude = 1.0e-5\nt0 = 0.01\n'
                   '[disturbance]\nkind = "none"\n')
    return exp


def test_filter_on_the_target_equals_the_twin_to_the_bit(tmp_path):
    from piezoctl.engines import hil_servo
    from piezoctl.engines.servo_reference import simulate_servo
    from piezoctl.logs.recorder import read_log
    from piezoctl_core.experiment import Experiment
    from piezoctl_emulator.devices import DeviceConfig

    exp_file = _files(tmp_path)
    out = tmp_path / "hil"
    assert hil_servo.main([str(exp_file), "--out", str(out), "--time-limit", "600"]) == 0
    cmp = json.loads((out / "compare.json").read_text())
    assert cmp["max_abs_du_V"] == 0.0 and cmp["max_abs_dy_m"] == 0.0
    m = json.loads((out / "metrics.json").read_text())
    filt = m["metrics"]["filter"] if "metrics" in m else m["filter"]
    assert filt == {"sections": 2, "limit_V": 80.0}
    log = read_log(out / "log.csv")
    assert log["u"].size == 2000 and np.max(np.abs(log["u"])) > 1.0
    # the chain is in the loop: the twin without it commands another u
    plain = simulate_servo(Experiment.load(str(_files(tmp_path, False))),
                           DeviceConfig.from_dict(hil_servo.BENCH), observer="paper_kalman")
    assert np.max(np.abs(plain["u"] - log["u"])) > 1e-3
    np.testing.assert_array_equal(log["u_unsat"][log["u_unsat"] == log["u"]],
                                  log["u"][log["u_unsat"] == log["u"]])


def test_run_remote_still_refuses_a_filter_in_one_line(tmp_path):
    exp = _files(tmp_path)
    r = subprocess.run([str(BIN / "piezoctl"), "run", str(exp), "--transport", "inproc",
                        "--remote", "firmware:socket://127.0.0.1:1"], cwd=tmp_path,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2, (r.stdout, r.stderr)
    err = r.stderr.strip().splitlines()
    assert len(err) == 1 and "[filter]" in err[0] and "target run" in err[0], err


CPI, CORE_HZ, PERIOD_S = 1.3, 168e6, 20e-6


@pytest.fixture(scope="module")
def servobench(firmware_build):
    """piezoctl_servobench.elf in QEMU -icount shift=0 (1 instruction = 1 ns of virtual
    time, calibrated by the CAL line), once: (parts {name: (n, ticks, state)}, MAX lines
    {name: ticks}, instructions per tick)."""
    build, _ = firmware_build("RATE_HZ=10000")
    res = subprocess.run(fwrun.qemu_cmd(build / "piezoctl_servobench.elf",
                                        "-semihosting-config", "enable=on,target=native",
                                        "-serial", "stdio"),
                         capture_output=True, text=True, timeout=300, **fwrun.popen_kwargs())
    assert res.returncode == 0, res.stdout + res.stderr
    parts, mx, cal = {}, {}, None
    for line in res.stdout.splitlines():
        f = line.split()
        if f[:1] == ["CAL"]:
            cal = int(f[1]) / int(f[2])
        elif f[:1] == ["PART"]:
            parts[f[1]] = [int(v) for v in f[2:]]
        elif f[:1] == ["MAX"]:
            mx[f[1]] = int(f[2])
    return parts, mx, cal


def test_servo_isr_with_a_two_biquad_chain_within_half_of_20us(servobench):
    """The whole sample ISR with the stage on (2 biquads, part isr_filt2) against the ISR
    without it and the chain alone (filt2). Cycles assume CPI 1.3 at 168 MHz
    (docs/firmware.md "Budget"); the goal is half a 20 us period."""
    parts, _, cal = servobench
    assert cal and {"isr", "isr_filt2", "filt2", "base"} <= parts.keys()
    instr = {k: (v[1] - parts["base"][1]) * cal / v[0] for k, v in parts.items()}
    print({k: round(v, 1) for k, v in instr.items()})
    assert parts["isr_filt2"][2] == 2  # SERVO_STATE running: the arm took the chain
    # 2 sections x 5 multiply-adds + loads / stores / the finiteness check
    assert 40 < instr["filt2"] < 120
    added = instr["isr_filt2"] - instr["isr"]
    assert instr["filt2"] <= added < instr["filt2"] + 30  # the stage is the chain + a clip
    assert instr["isr_filt2"] * CPI / CORE_HZ < 0.5 * PERIOD_S


def test_servo_isr_with_feedforward_and_learning(servobench):
    """Issue 21.4: the whole ISR with the feedforward (icsmc_ff) and the learning (10
    harmonics, a 400-sample period: the 1000 samples include two updates), mean and the
    dearest sample (the counter's 40-instruction resolution). On 8e7f357 (same bench):
    1581 / 1922 (the arm's sample: law and observer reset in the ISR), feedback only
    1083 / 1419; now ~1414 / ~1500 and ~973 / ~1000 (the resets at the arm, the law's
    feedforward over its nonzero entries, -O3 on the ISR's law, estimator and servo)."""
    parts, mx, cal = servobench
    base = parts["base"][1] / parts["base"][0]
    mean = {k: (v[1] / v[0] - base) * cal for k, v in parts.items()}
    worst = {k: (t - base) * cal for k, t in mx.items()}
    print({k: (round(mean[k]), round(worst[k])) for k in worst})
    assert parts["isr_ff_ilc10"][2] == 2 and parts["isr_ilc10"][2] == 2  # running
    assert mean["isr_ff_ilc10"] < 1480 and worst["isr_ff_ilc10"] < 1620
    assert worst["isr"] < mean["isr"] + 120  # the arm's sample is no longer the dearest
    # the learning's share: its step (10 harmonics) and the update samples' extra
    assert mean["ilc_h10"] < 360 and worst["ilc_h10"] < mean["ilc_h10"] + 130
