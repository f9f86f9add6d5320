"""The PI/PID baseline (controller_c/src/pz_pid.c, piezoctl.laws.pid), the law added through
the one law table: C against the independent reference tests/reference/pid_reference.py,
bit for bit in float64 and in float32; its limits and faults; the preset."""

from __future__ import annotations

import numpy as np
import pytest
from piezoctl.laws import LAWS
from piezoctl.laws.controller import FAULT_MASK, STATUS_BITS, load_controller
from piezoctl.laws.pid import Pid, PidParams
from piezoctl_core.config import ConfigError

from tests.reference.pid_reference import ReferencePID

TS = 1e-4
SAT, HELD = STATUS_BITS["STATUS_SATURATED"], STATUS_BITS["STATUS_INT_HELD"]


@pytest.fixture(scope="module")
def preset():
    return PidParams.from_toml("pid_paper", Ts=TS)


def _variants(p):
    """The preset, and a hard one: kp > 0, a big ki, no derivative filter, 10 V limit."""
    return [p, p.with_(kp=2e5, ki=4e8, kd=50.0, tau_d=0.0, u_limit=10.0)]


def _inputs(seed, n=6000):
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(n, 4)) * np.array([2e-4, 2e-2, 4e-6, 2e-4])
    x[:, 0] *= 0.05
    levels = rng.choice([0.0, 1e-4, -1e-4, 3e-6, -2e-3], size=n // 300 + 1)
    return x, np.repeat(levels, 300)[:n]


def _compare(ctrl, ref, x, r):
    n_sat = n_held = 0
    for k, (xi, ri) in enumerate(zip(x, r)):
        out = ctrl.step(xi, ri)
        exp = ref.step(xi, ri)
        got = (out.u, out.u_unsat, out.s, out.z)
        want = tuple(float(exp[f]) for f in ("u", "u_unsat", "s", "z"))
        assert got == want, (k, got, want)  # bit for bit
        assert bool(out.status & SAT) == exp["saturated"], k
        assert bool(out.status & HELD) == exp["held"], k
        assert out.status & FAULT_MASK == 0 and out.fhat == 0.0
        n_sat += exp["saturated"]
        n_held += exp["held"]
    return n_sat, n_held


@pytest.mark.parametrize("antiwindup", [True, False])
@pytest.mark.parametrize("which", [0, 1])
@pytest.mark.parametrize(("precision", "real"), [("f64", float), ("f32", np.float32)])
def test_c_equals_reference_bit_for_bit(preset, antiwindup, which, precision, real):
    """float64 and float32 builds against the reference in the same arithmetic: every
    output equal to the last bit, saturation and anti-windup flags included."""
    p = _variants(preset)[which].with_(antiwindup=antiwindup)
    ctrl = Pid(p, precision)
    n_sat, n_held = _compare(ctrl, ReferencePID.from_params(p, real), *_inputs(40 + which))
    assert n_sat > 100 and (n_sat < 5900 or not antiwindup)  # unwound: may stay railed
    assert (n_held > 0) == antiwindup
    ctrl.reset()  # reset: the same run again from the start
    assert _compare(ctrl, ReferencePID.from_params(p, real), *_inputs(40 + which))[0] == n_sat


def test_output_never_beyond_80_volts(preset):
    c = Pid(preset.with_(kp=1e9, ki=1e12))
    for r in (1.0, -1.0, 1e-3, -1e-3):
        for _ in range(50):
            out = c.step([0.0, 0.0, 0.0, 0.0], r)
            assert abs(out.u) <= 80.0 and out.status & SAT


def test_non_finite_input_is_0V_and_commits_nothing(preset):
    a, b = Pid(preset), Pid(preset)
    for k in range(200):
        x, r = [1e-5 * np.sin(k / 7), 0.0, 0.0, 0.0], 1e-5
        if k == 100:
            out = a.step([float("nan"), 0, 0, 0], r)
            assert out.u == 0.0 and out.status & STATUS_BITS["FAULT_INPUT"]
        assert a.step(x, r) == b.step(x, r)


@pytest.mark.parametrize(("field", "value"), [("tau_d", -1e-3), ("Ts", 0.0), ("kp", float("inf")),
                                              ("u_limit", 81.0)])
def test_c_refuses_bad_parameters(preset, field, value):
    with pytest.raises(ConfigError, match="rejected the PID parameters"):
        Pid(preset.with_(**{field: value}))


def test_preset_and_registry(preset):
    assert preset.kp < 0 < preset.ki and preset.kd > 0 and preset.tau_d == 3e-3
    assert preset.mrc is None and preset.antiwindup and preset.u_limit == 80.0
    law = LAWS["pid"]
    assert law.params_cls is PidParams and law.c_type == "pz_pid_params_t"
    assert law.read_preset("pid_paper", TS) == preset
    assert isinstance(load_controller("pid_paper", TS), Pid)
