"""The paper's case studies (Section 4, Figs. 5 and 7-15): experiments, claims, metrics.

One module per concern; importing the package registers nothing (the ``open_loop``
controller kind of the uncontrolled cases is :mod:`piezoctl.open_loop`, listed in
:data:`piezoctl.laws.controller.CONTROLLER_KINDS`).

* :mod:`.bode` -- :func:`run_analysis`: ``[analysis] kind = "bode"`` experiments (Fig. 7,
  eq. 30), called by ``piezoctl sim``; :func:`bode_data`, :func:`bode_metrics`.
* :mod:`.signals` -- generic signal metrics of a logged run.
* :mod:`.claims` -- :class:`CaseStudy`, :class:`Run`, :class:`ClaimResult`, the verdicts.
* :mod:`.evaluate` -- per-figure claims (quoted from the paper) and their evaluation.
* :mod:`.plots` -- the case-study figures.
* :mod:`.cases` -- :data:`CASES`: every case study; :mod:`piezoctl.analysis.report` runs them.
* :mod:`.lqr_fit` -- :func:`fit_lqr_equal_peak`: the Fig. 8 LQR input-weight search that
  produced ``config/controllers/lqr_fig8.toml`` (``python -m piezoctl.analysis.casestudies
  fit-lqr-fig8``).

Nothing here tunes a controller to make a claim pass: the experiments are fixed files in
``config/experiments``; a claim that fails is reported as such, with its numbers.
"""

from .bode import bode_data, bode_metrics, plot_bode, run_analysis
from .cases import CASES, case
from .claims import CONDITIONAL, NOT_REPRODUCED, REPRODUCED, CaseStudy, ClaimResult, Run
from .evaluate import FIG05_LARGE_QDOT, sine_errors
from .lqr_fit import fit_lqr_equal_peak, write_lqr_fig8
from .plots import plot_runs
from .signals import (
    du_metrics,
    du_sign_changes,
    hysteresis_voltage,
    loop_width_at_zero,
    oscillation,
    overshoot,
    quasi_static_loop,
    rail_switches,
    settling,
    stroke_charge_voltage,
    window,
)

__all__ = [
    "CASES", "CONDITIONAL", "FIG05_LARGE_QDOT", "NOT_REPRODUCED", "REPRODUCED", "CaseStudy",
    "ClaimResult", "Run", "bode_data", "bode_metrics", "case", "du_metrics", "du_sign_changes",
    "fit_lqr_equal_peak", "hysteresis_voltage", "loop_width_at_zero", "oscillation",
    "overshoot", "plot_bode", "plot_runs", "quasi_static_loop", "rail_switches", "run_analysis",
    "settling", "sine_errors", "stroke_charge_voltage", "window", "write_lqr_fig8",
]
