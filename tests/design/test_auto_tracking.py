"""The shipped --auto design on paper_strong (config/controllers/icsmc_auto_strong.toml,
made by `piezoctl design --auto --plant paper_strong`) against the issue 15 goals that its
feedback alone reaches: every corner stable, the 1 Hz 10 um sine tracked far better than
the paper's poles, the paper's step disturbance rejected to <= 0.1 um."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from piezoctl.analysis.robust import analyse
from piezoctl.engines.sim import simulate
from piezoctl_core.experiment import Experiment


def _tail_peak_error(ctrl: str) -> tuple[float, float]:
    exp = replace(Experiment.load("track_sine_1hz_strong"), controller=ctrl)
    log = simulate(exp).log
    tail = log["t"] >= log["t"][-1] - 1.0
    return (float(np.max(np.abs((log["r"] - log["y"])[tail]))) / 1e-5,
            float(np.max(np.abs(log["u"]))))


def test_every_corner_stable_with_margin():
    res = analyse("icsmc_auto_strong", "paper_strong", 0.10, 1e4, nonlinear=False)
    assert len(res.corners) == 256
    assert max(c.spectral_radius for c in res.corners) <= 1 - 1e-4


def test_tracks_the_1hz_sine_better_than_the_paper_poles():
    auto_err, auto_u = _tail_peak_error("icsmc_auto_strong")
    paper_err, _ = _tail_peak_error("icsmc_strong")
    # measured 2.86 % (goal of the issue: 2 %, which needs the feedforward, not done)
    assert auto_err <= 0.04 and auto_u < 76.0
    assert paper_err > 0.5  # the -4 rad/s pole: ~89 %


def test_step_disturbance_rejected():
    exp = replace(Experiment.load("paper_step_disturbance"), plant="paper_strong",
                  controller="icsmc_auto_strong")
    log = simulate(exp).log
    after = log["t"] >= 2.5
    assert float(np.max(np.abs((log["y"] - log["r"])[after]))) <= 0.1e-6


def test_report_tracking_section():
    from piezoctl.analysis.tracking import CONTROLLERS, tracking_markdown, tracking_rows

    rows = tracking_rows()
    assert len(rows) == 6
    by = {(r.frequency_hz, r.controller): r for r in rows}
    for f in (1.0, 5.0):  # the auto design tracks better than both at both frequencies
        assert all(by[f, "icsmc_auto_strong"].peak_error_rel < by[f, c].peak_error_rel
                   for c in CONTROLLERS[1:])
    md = "\n".join(tracking_markdown(rows))
    assert "Tracking beyond the paper" in md and md.count("| track_sine_") == 6
