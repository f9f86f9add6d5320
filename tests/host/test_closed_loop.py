"""Closed loop on the `paper` preset: the paper's step + step-disturbance experiment."""

from __future__ import annotations

import math

import numpy as np
import pytest
from piezoctl.engines.sim import simulate
from piezoctl_core.experiment import Experiment
from piezoctl_emulator.presets import load_plant


def dominant_sliding_pole(exp: Experiment, params) -> float:
    """Slowest root of the sliding dynamics, eq. (31), for the plant and manifold used."""
    pl, _ = load_plant(exp.plant)
    c1, c2, c3, c4, c5 = params.c
    poly = [1.0,
            pl.g / pl.m + c3 / c4,
            pl.k / pl.m + pl.g / pl.m * c3 / c4 - pl.k1 / pl.m * c2 / c4,
            -pl.k1 / pl.m * c1 / c4 + pl.k / pl.m * c3 / c4,
            pl.k1 / pl.m * pl.phi_l * c5 / c4]
    roots = np.roots(poly)
    assert np.all(roots.real < 0)
    return float(-np.max(roots.real))


@pytest.fixture(scope="module", params=["f64", "f32"])
def paper_run(request):
    from dataclasses import replace

    exp = replace(Experiment.load("paper_step_disturbance"), precision=request.param)
    return exp, simulate(exp)


def test_step_tracked_and_disturbance_rejected(paper_run):
    """Tolerance: inside the boundary layer the error decays with the slowest sliding
    pole (a = 4 rad/s for Table 5). From the peak error e_p at t_p, |e(t)| <=
    e_p exp(-a (t - t_p)); we allow a factor 2 over that envelope. Before the
    disturbance the window [2.3, 2.5) s gives ~1.5 nm; after it, [4.5, 5.0) s gives ~0.2 nm.
    A controller without integral action (CSMC) leaves a constant offset instead."""
    exp, res = paper_run
    log = res.log
    from piezoctl.engines.sim import build_controller

    a = dominant_sliding_pole(exp, build_controller(exp).params)
    assert a == pytest.approx(4.0, rel=0.02)
    t, e = log["t"], log["r"] - log["y"]
    for (t_from, t_to), (w0, w1) in [((0.1, 2.5), (2.3, 2.5)), ((2.5, 5.0), (4.5, 5.0))]:
        seg = (t >= t_from) & (t < t_to)
        i = np.argmax(np.abs(e[seg]))
        e_p, t_p = abs(e[seg][i]), t[seg][i]
        assert e_p > 1e-7  # the step and the disturbance really perturb the tip
        win = (t >= w0) & (t < w1)
        bound = 2 * e_p * math.exp(-a * (w0 - t_p))
        assert np.max(np.abs(e[win])) <= bound, (w0, np.max(np.abs(e[win])), bound)
        assert bound < 5e-9  # i.e. a few nm on a 10 um step: zero steady-state error


def test_voltage_within_limits_and_no_faults(paper_run):
    _, res = paper_run
    assert np.all(np.abs(res.log["u"]) <= 80.0)
    assert res.metrics["n_faults"] == 0
    # the paper's claim of a continuous law: the largest jump is at the reference step
    # and is a few volts, not a rail-to-rail switch
    assert res.metrics["max_abs_du_V"] < 10.0


def test_f32_controller_agrees_with_f64():
    """The float32 build (as on the MCU) tracks like the double build: the compensated
    integral has no nm-level dead band. Difference bound: 1 nm on the tip."""
    from dataclasses import replace

    exp = replace(Experiment.load("paper_step_disturbance"), duration=3.0)
    y64 = simulate(exp).log["y"]
    y32 = simulate(replace(exp, precision="f32")).log["y"]
    assert np.max(np.abs(y64 - y32)) < 1e-9


def test_sim_with_observer_reports_estimation_error(tmp_path):
    """The experiment with the Kalman observer writes observer.png and the estimation
    error per state; before the (unmodelled) force step it is negligible, after it the
    4-state observer explains the constant force by a velocity bias (shown, not hidden)."""
    import json
    from dataclasses import replace

    exp = replace(Experiment.load("paper_step_disturbance_observer"), duration=3.0)
    res = simulate(exp, out_dir=tmp_path)
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert (tmp_path / "observer.png").exists()
    assert m["observer_rms_error_q"] < 1e-9  # < 1 nm on q (0.09 nm on the tip)
    assert 0 < m["observer_rms_error_qdot"] < 1e-5
    assert np.max(np.abs(res.log["r"] - res.log["y"])[res.log["t"] > 2.3]) < 1e-6
