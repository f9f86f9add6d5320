"""Sweeps and Monte Carlo over the plant uncertainty box, on Dask (``piezoctl sweep``).

A sweep file (``config/sweeps/*.toml``) names a base experiment and controller and what
varies: a grid and/or seeded random draws per plant parameter::

    [sweep]
    name = "paper_box_montecarlo"
    experiment = "paper_step_disturbance"  # base experiment (reference, disturbance, rate)
    controller = "icsmc_paper"             # optional: replaces the experiment's
    plant = "paper"                        # optional: replaces the experiment's
    n = 1000                               # random draws (per grid point); --n overrides
    seed = 1
    duration = 5.0                         # optional: replaces the experiment's
    settle_tol = 0.02                      # tail error / reference amplitude for "settled"
    nonlinear = true                       # false: the linearised check only

    [random]                               # relative to the nominal plant
    m = { dist = "uniform", rel = 0.10 }   # factor uniform in [1 - rel, 1 + rel]
    k = { dist = "normal", sigma = 0.05 }  # factor 1 + sigma * N(0, 1)

    [grid]                                 # every combination (x the random draws)
    "plant.k2" = [0.9, 1.0, 1.1]           # factor on a plant parameter
    "controller.lam" = [50.0, 100.0]       # a scalar field of the controller's parameters
    "reference.amplitude" = [5e-6, 1e-5]   # m
    "experiment.rate_hz" = [5000.0, 10000.0]

Every point runs the nonlinear closed loop of the experiment in C (:mod:`piezoctl.engines.batch`)
and the linearised stability check of :mod:`piezoctl.analysis.robust` (the discrete closed loop
with the C controller's own Jacobian), and gives one row:

* ``unstable``: spectral radius >= 1, or the voltage at the limit over the last 10 % of
  the run, or a non-finite state;
* ``not_settled``: otherwise, when max |r - y| over the last 10 % is >= ``settle_tol``
  times the largest |r|;
* ``stable``: otherwise. (``invalid``: the drawn plant is not a plant, e.g. m <= 0.)

Row i's random draw comes from ``numpy.random.default_rng([seed, i])``, so a sweep with
``--n 100`` is the first 100 points of the one with ``--n 10000``. Each point is keyed by
a hash of everything that defines it; finished chunks go to ``DIR/parts/`` as they
arrive, so an interrupted sweep keeps them and a rerun skips them.
"""

from __future__ import annotations

from piezoctl.analysis.sweep.driver import SweepResult, run_sweep
from piezoctl.analysis.sweep.plot import plot_sweep
from piezoctl.analysis.sweep.point import evaluate_point, evaluate_points
from piezoctl.analysis.sweep.results import separating_pair, summarize, wilson_interval
from piezoctl.analysis.sweep.spec import (
    DISTRIBUTIONS,
    MAX_POINTS,
    PARAMETERS,
    ROW_VERSION,
    STATUSES,
    UNITS,
    RandomParam,
    SweepSpec,
    load_sweep,
    points,
)

__all__ = ["DISTRIBUTIONS", "MAX_POINTS", "PARAMETERS", "ROW_VERSION", "STATUSES", "UNITS",
           "RandomParam", "SweepResult", "SweepSpec", "evaluate_point", "evaluate_points",
           "load_sweep", "plot_sweep", "points", "run_sweep", "separating_pair", "summarize",
           "wilson_interval"]
