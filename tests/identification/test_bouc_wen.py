"""The Bouc-Wen emulated actuator (a non-MRC hysteresis): its loop, the Python-plant
fallback of the C engine, and an MRC-based controller against it (|u| <= 80 V)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from piezoctl.engines.sim import simulate
from piezoctl_core.experiment import Experiment
from piezoctl_emulator.bouc_wen import BoucWenModel
from piezoctl_emulator.presets import load_plant


def test_preset_loads_as_bouc_wen_and_the_loop_is_hysteretic_and_bounded():
    p, h = load_plant("paper_bouc_wen")
    assert isinstance(h, BoucWenModel)
    area = p.w_p * p.l_p
    # small-signal slope against a finite difference from the virgin state
    dq = 1e-12
    assert h.voltage(dq) / dq == pytest.approx(h.slope_at_origin(), rel=1e-3)
    Q = 2e-5 * np.sin(np.linspace(0, 4 * np.pi, 4001))
    h.reset()
    f = np.array([h.update(q) for q in Q])
    assert np.max(np.abs(f)) <= h.saturation_voltage() * (1 + 1e-9)
    # second period: ascending and descending branches differ at Q = 0 (a loop)
    i_up = 3000 + np.argmin(np.abs(Q[3000:4001]))   # rising through 0 near the end
    i_dn = 2000 + np.argmin(np.abs(Q[2000:2600]))   # falling through 0
    assert abs(f[i_up] - f[i_dn]) > 0.5 * h.saturation_voltage()
    assert area > 0


def test_c_engine_falls_back_to_the_python_plant_for_bouc_wen():
    exp = replace(Experiment.load("hysteresis_strong_icsmc"), plant="paper_bouc_wen",
                  duration=0.3)
    a, b = simulate(exp, engine="c"), simulate(exp, engine="python")
    for c in ("u", "y", "Q"):
        np.testing.assert_array_equal(a.log[c], b.log[c], err_msg=c)


def test_mrc_controller_against_bouc_wen_stays_within_80_V():
    exp = replace(Experiment.load("hysteresis_strong_icsmc"), plant="paper_bouc_wen",
                  duration=1.5)
    res = simulate(exp)
    assert np.all(np.isfinite(res.log["u"])) and np.max(np.abs(res.log["u"])) <= 80.0
    assert np.max(np.abs(res.log["y"])) < 1e-3
