"""The --auto design with the reference feedforward (config/controllers/icsmc_auto_strong_ff
.toml: the icsmc_auto_strong feedback, kind icsmc_ff) against the issue 15 goals: the 1 Hz
10 um sine on paper_strong within 2 % peak error over the last period, every corner of
the +-10 % box stable, |u| within 80 V, the paper's step disturbance rejected to 0.1 um."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from piezoctl.analysis.robust import analyse
from piezoctl.engines.sim import simulate
from piezoctl_core.experiment import Experiment

FF = "icsmc_auto_strong_ff"


def _tail(log, f: float) -> tuple[float, float]:
    tail = log["t"] >= log["t"][-1] - 1.0 / f
    return (float(np.max(np.abs((log["r"] - log["y"])[tail]))) / 1e-5,
            float(np.max(np.abs(log["u"]))))


def test_every_corner_stable_with_margin():
    """The feedforward does not enter the loop: the linearization is the feedback's."""
    res = analyse(FF, "paper_strong", 0.10, 1e4, nonlinear=False)
    assert len(res.corners) == 256
    assert max(c.spectral_radius for c in res.corners) <= 1 - 1e-4


def test_1hz_sine_goal_and_beats_feedback_only():
    exp = replace(Experiment.load("track_sine_1hz_strong"), controller=FF)
    err, peak_u = _tail(simulate(exp).log, 1.0)
    fb_err, _ = _tail(simulate(replace(exp, controller="icsmc_auto_strong")).log, 1.0)
    # goal 2 % (measured 0.034 %); peak |u| within the limit and not at it (measured 9.6 V)
    assert err <= 0.02 and peak_u < 80.0
    # the inverse removes the phase lag the feedback alone leaves (2.9 %): 10x smaller
    assert err <= fb_err / 10


def test_1hz_sine_at_box_corners():
    """With the model wrong by 10 % (the inverse of the nominal model on a corner plant)
    the feedback still keeps the 1 Hz sine within the 2 % goal: the four m, k corners and
    the worst of all 256 in a full scan (0.22 %; 5 Hz: 0.44 %, peak |u| <= 12.7 V)."""
    from piezoctl_emulator.presets import load_plant

    exp = replace(Experiment.load("track_sine_1hz_strong"), controller=FF, duration=2.0)
    nominal, hyst = load_plant("paper_strong")
    worst = {"m": 1.1, "g": 0.9, "k": 1.1, "k1": 0.9, "L": 0.9, "R": 0.9, "k2": 1.1, "k3": 0.9}
    for fac in ({"m": 0.9, "k": 0.9}, {"m": 1.1, "k": 1.1}, {"m": 0.9, "k": 1.1},
                {"m": 1.1, "k": 0.9}, worst):
        params = replace(nominal, **{p: getattr(nominal, p) * v for p, v in fac.items()})
        log = simulate(exp, plant=(params, hyst.copy())).log
        err, peak_u = _tail(log, 1.0)
        assert err <= 0.02 and peak_u < 80.0, (fac, err, peak_u)


def test_step_disturbance_rejected_and_the_step_smoothed():
    exp = replace(Experiment.load("paper_step_disturbance"), plant="paper_strong",
                  controller=FF)
    log = simulate(exp).log
    after = log["t"] >= 2.5
    assert float(np.max(np.abs((log["y"] - log["r"])[after]))) <= 0.1e-6
    # the 20 ms smoothed step asks for far less than the rail (feedback only: 80 V)
    assert float(np.max(np.abs(log["u"]))) < 40.0


def test_equal_voltage_comparison():
    """The report's comparison: the LQR's gain bisected to the feedforward design's peak
    |u| (within 1 %), and the feedforward design tracks better than both baselines."""
    from piezoctl.analysis.tracking import BASELINES, equal_voltage_markdown, equal_voltage_rows

    rows = equal_voltage_rows()
    by = {(r.frequency_hz, r.controller): r for r in rows}
    for f in (1.0, 5.0):
        ff = by[f, FF]
        assert abs(by[f, "lqr_paper"].peak_abs_u_V - ff.peak_abs_u_V) <= 0.01 * ff.peak_abs_u_V
        assert all(ff.peak_error_rel < by[f, b].peak_error_rel for b in BASELINES)
    assert "| lqr_paper |" in "\n".join(equal_voltage_markdown(rows))
