"""Why the feedforward design misses the tracking goals at the corners of ±10 % (issue 22).

``piezoctl.analysis.design.ff_corners`` linearizes the loop of an ``icsmc_ff`` law through
the bench and the observer with the reference as its input. On the shipped 3-mode design it
gives the nonlinear corner figures (benchmarks/tracking_corners.py: worst 21.1 %, median
9.97 % at 10 Hz) and splits them: the loop's input sensitivity at 10 Hz is ~0.24, so the
nominal feedforward's own error (26 % open loop at the worst corner) would leave ~6 %;
the rest comes from x_d, whose charge Q_d is the nominal model's and not what the corner
plant needs for the tip, a state error the ICSMC's equivalent control turns into volts.
"""

from __future__ import annotations

import numpy as np
import pytest
from piezoctl.analysis.design.ff_corners import FfLoop, split

#: the worst corner at 10 Hz of the 256 (the linear and the nonlinear runs agree on it)
WORST_10HZ = dict(m=0.9, g=1.1, k=1.1, k1=0.9, L=0.9, R=1.1, k2=1.1, k3=0.9)


@pytest.fixture(scope="module")
def loop() -> FfLoop:
    return FfLoop("icsmc_bench_strong_3modes_ff", "paper_strong_3modes", "strong_kalman_3modes")


def _run_corner(loop: FfLoop, factors: dict, f: float, duration: float) -> float:
    """The corner's nonlinear run as benchmarks/tracking_corners.py runs it (the C batch
    loop of ``run --transport inproc --bench realistic``): last-period peak |r - y| / amp."""
    from piezoctl.engines.batch import disturbance_series, reference_series, run_batch
    from piezoctl.laws.controller import load_controller
    from piezoctl.observer import load_observer
    from piezoctl_core.experiment import Experiment
    from piezoctl_emulator.disturbance import NoDisturbance
    from piezoctl_emulator.presets import load_plant

    exp = Experiment.load("track_sine_10hz_strong_3modes",
                          {"reference.frequency": f, "experiment.duration": duration})
    Ts, n = 1.0 / exp.rate_hz, exp.n_steps
    _, hyst = load_plant(exp.plant)
    r = reference_series(exp.reference, n, Ts)
    ctrl = load_controller(exp.controller, Ts)
    ctrl.set_reference(exp.reference)
    obs = load_observer(exp.observer, Ts)
    obs.reset()
    run = run_batch(ctrl, obs, loop.corner_params(factors), hyst.copy(), Ts=Ts, n=n,
                    substeps=exp.substeps, x0=exp.x0, r=r,
                    f_m=disturbance_series(NoDisturbance(), n, Ts), timing=False,
                    command_delay=0, devices=loop.dev)
    period = int(round(1.0 / (f * Ts)))
    return float(np.max(np.abs((r - run.meas[:, 0])[n - period:]))) / 1e-5


def test_the_linear_loop_gives_the_worst_corner_of_the_runs(loop):
    """10 Hz, worst corner: linear 21.09 %, the 0.5 s nonlinear run 21.16 % (the 3 s runs of
    the benchmark 21.1 %); nominal linear 0.186 % (the run 0.182 %)."""
    lin = loop.track(WORST_10HZ, 10.0)
    assert lin.rho < 1.0
    assert lin.error == pytest.approx(0.2109, abs=0.003)
    run = _run_corner(loop, WORST_10HZ, 10.0, 0.5)
    assert run == pytest.approx(lin.error, rel=0.05)
    assert loop.track({}, 10.0).error == pytest.approx(0.00186, abs=0.0002)


def test_the_charge_reference_not_the_feedback_bandwidth_makes_most_of_it(loop):
    """|Sv(10 Hz)| 0.24 x the feedforward's open-loop error 26.1 % = 6.2 %; the loop leaves
    21.1 %. With x_d of the corner's own model (u_lin still nominal) 3.9 %; with the corner's
    u_lin and the nominal x_d 17.5 %; with the exact inverse 0.77 % (the observer's nominal
    model, the charge gain error)."""
    s = split(loop, WORST_10HZ, 10.0)
    assert s["law_rows"] == pytest.approx(s["law"], rel=0.05)  # the rows are the law's
    assert s["sv"] == pytest.approx(0.239, abs=0.01)
    assert s["ff_open_loop"] == pytest.approx(0.261, abs=0.01)
    assert s["law"] > 3.0 * s["voltage_path"]
    assert s["xd_corner"] < 0.25 * s["law"] < s["ulin_corner"]
    assert s["exact"] < 0.01


#: the corner where the learning converges slowest among the runs (0.105 % after 60 updates)
SLOWEST_LEARNING = dict(m=1.1, g=0.9, k=0.9, k1=0.9, L=0.9, R=0.9, k2=0.9, k3=0.9)


@pytest.fixture(scope="module")
def learning_setup():
    from piezoctl.setup import resolve
    from piezoctl_emulator.options import device_config

    return resolve("track_sine_10hz_strong_3modes_learn",
                   bench=device_config("realistic", None), strict=False)


def test_the_learning_converges_at_every_corner(loop, learning_setup):
    """track_sine_10hz_strong_3modes_learn: its filter made from the nominal model (the
    twin), max_h |Q_h (1 - L_h P_h)| over the 256 corners' linear loops 0.837 (nominal 0.752),
    P the loop from the correction (added to r_f, the derivatives the reference's) to the tip.
    With the 100 Hz filter it was 0.956 at 30 Hz, and the run at m+ g- k- k1+ L+ R+ k2- k3+
    grew from 3.1 % to 7.1 % until the freeze."""
    from piezoctl.analysis.robust import box_corners
    from piezoctl.engines.learning_host import prepare

    p = prepare(learning_setup).params
    L, Q = np.array(p.L), np.array(p.Q)
    row = np.r_[loop.Jr[0], 0.0, 0.0, 0.0, 0.0]
    freqs = [10.0 * h for h in range(len(L))]
    worst = max(float(np.max(np.abs(Q * (1 - L * loop.tips(c, freqs, row)))))
                for c in box_corners(0.1))
    assert worst == pytest.approx(0.837, abs=0.02)


@pytest.mark.parametrize(("factors", "measured"), [(WORST_10HZ, 0.00080),
                                                   (SLOWEST_LEARNING, 0.00105)])
def test_the_learning_meets_the_goal_at_the_corners(learning_setup, factors, measured):
    """The 7 s run (60 updates, the C batch loop of ``run --transport inproc --bench
    realistic``), the learning's filter from the nominal model, the plant at a corner:
    0.080 % at the worst corner without learning (21 %), 0.105 % at the learning's slowest;
    over the 256 corners worst 0.105 %, median 0.078 % (goal 0.5 %)."""
    from piezoctl.engines.batch import disturbance_series, reference_series, run_batch
    from piezoctl.engines.learning_host import prepare
    from piezoctl_emulator.disturbance import NoDisturbance
    from piezoctl_emulator.presets import load_plant

    s = learning_setup
    exp = s.experiment
    Ts, n = exp.Ts, exp.n_steps
    nominal, hyst = load_plant(exp.plant)
    from dataclasses import replace

    params = replace(nominal, **{k: getattr(nominal, k) * v for k, v in factors.items()})
    ctrl, obs = s.law, s.observer
    ctrl.reset()
    ctrl.set_reference(exp.reference)
    obs.reset()
    r = reference_series(exp.reference, n, Ts)
    run = run_batch(ctrl, obs, params, hyst.copy(), Ts=Ts, n=n, substeps=exp.substeps,
                    x0=exp.x0, r=r, f_m=disturbance_series(NoDisturbance(), n, Ts),
                    timing=False, command_delay=0, devices=s.bench, learning=prepare(s))
    err = float(np.max(np.abs((r - run.meas[:, 0])[n - 1000:]))) / 1e-5
    assert err < 0.005
    assert err == pytest.approx(measured, abs=0.0002)
