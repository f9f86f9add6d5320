"""The list of case studies (:data:`CASES`) and lookup by name.
"""

from __future__ import annotations

from .claims import CONDITIONAL, CaseStudy, Run
from .evaluate import (
    FIG05_LARGE_QDOT,
    _eval_fig05,
    _eval_fig07,
    _eval_fig08,
    _eval_fig09,
    _eval_fig10,
    _eval_fig11,
    _eval_fig13,
    _eval_fig14,
    _eval_fig15,
    _eval_hyst,
    _eval_robust,
    _fig08_evaluator,
    _special_fig07,
    _special_robust,
)
from .plots import _plot_fig05, _plot_fig07, _plot_fig11, _plot_generic, _plot_hyst, _plot_robust

CASES: tuple[CaseStudy, ...] = (
    CaseStudy("fig05_free_vibration", "Fig. 5", "Free vibration and the MRC loop f(Q)",
              (Run("table1", "fig05_free_vibration"),
               Run("strong", "fig05_free_vibration",
                   {"plant": "paper_strong", "name": "fig05_free_vibration_strong"}),
               Run("strong_large", "fig05_free_vibration",
                   {"plant": "paper_strong", "name": "fig05_free_vibration_strong_large",
                    "x0": (0.0, FIG05_LARGE_QDOT, 0.0, 0.0)})),
              _eval_fig05, _plot_fig05),
    CaseStudy("fig07_bode", "Fig. 7", "Bode diagram of the sliding dynamics (eq. 30)", (),
              _eval_fig07, _plot_fig07, _special_fig07),
    CaseStudy("fig08_sine_lqr_vs_icsmc", "Fig. 8", "Sinusoid tracking: LQR vs ICSMC",
              (Run("icsmc", "fig08_sine_lqr_vs_icsmc_icsmc"),
               Run("lqr", "fig08_sine_lqr_vs_icsmc_lqr")),
              _eval_fig08, _plot_generic("Fig. 8: ICSMC vs LQR (equal peak |u|), 5 µm 1 Hz")),
    CaseStudy("fig08_slow_sine", "Fig. 8",
              "Sinusoid tracking at the 10 % bandwidth of the Table 5 sliding dynamics",
              (Run("icsmc", "fig08_slow_sine_icsmc"), Run("lqr", "fig08_slow_sine_lqr")),
              _fig08_evaluator("fig08_slow_sine", CONDITIONAL),
              _plot_generic("Fig. 8 at 0.062 Hz: ICSMC vs LQR (equal peak |u|), 5 µm")),
    CaseStudy("fig09_csmc_step_disturbance", "Fig. 9", "CSMC: step reference, step disturbance",
              (Run("csmc", "fig09_csmc_step_disturbance"), Run("icsmc", "fig11_12_icsmc")),
              _eval_fig09, _plot_generic("Fig. 9: CSMC (Table 3) vs ICSMC, step + disturbance")),
    CaseStudy("fig10_csmc_saturated", "Fig. 10", "CSMC under ±80 V saturation",
              (Run("csmc_step", "fig10_csmc_saturated"),
               Run("csmc_rate", "fig09_csmc_step_disturbance")),
              _eval_fig10, _plot_generic("Fig. 10: CSMC, paper-literal step, ±80 V")),
    CaseStudy("fig11_12_ivsc_vs_icsmc", "Figs. 11-12", "IVSC vs ICSMC: control smoothness",
              (Run("ivsc", "fig11_12_ivsc"), Run("icsmc", "fig11_12_icsmc")),
              _eval_fig11, _plot_fig11),
    CaseStudy("fig13_square_gaussian", "Fig. 13", "Square wave + Gaussian disturbance",
              (Run("ivsc", "fig13_square_gaussian_ivsc"),
               Run("icsmc", "fig13_square_gaussian_icsmc")),
              _eval_fig13, _plot_generic("Fig. 13: square wave, Gaussian F_m")),
    CaseStudy("fig14_zero_gaussian", "Fig. 14", "Zero reference + Gaussian disturbance",
              (Run("ivsc", "fig14_zero_gaussian_ivsc"),
               Run("icsmc", "fig14_zero_gaussian_icsmc"),
               Run("icsmc_no_offset", "fig14_zero_gaussian_icsmc",
                   {"controller": "icsmc_paper_no_beta_offset"})),
              _eval_fig14, _plot_generic("Fig. 14: vibration suppression, Gaussian F_m")),
    CaseStudy("fig15_initial_velocity", "Fig. 15", "Initial tip velocity + Gaussian disturbance",
              (Run("uncontrolled", "fig15_initial_velocity_uncontrolled"),
               Run("ivsc", "fig15_initial_velocity_ivsc"),
               Run("icsmc", "fig15_initial_velocity_icsmc")),
              _eval_fig15, _plot_generic("Fig. 15: initial velocity, Gaussian F_m", (0, 1.5))),
    CaseStudy("hysteresis_fhat", "Sec. 4.1", "What fhat buys: table1 vs strong_pzt",
              tuple(Run(f"{pl}_{c}", f"hysteresis_{pl}_{c}")
                    for pl in ("paper", "strong") for c in ("icsmc", "icsmc_nofhat", "lqr")),
              _eval_hyst, _plot_hyst),
    CaseStudy("robust_table5", "Sec. 4.2", "Robust stability of Table 5 over the ±10 % box", (),
              _eval_robust, _plot_robust, _special_robust),
)


def case(name: str) -> CaseStudy:
    """The case study called ``name`` (KeyError lists the names)."""
    for c in CASES:
        if c.name == name:
            return c
    raise KeyError(f"no case study {name!r} (have: {', '.join(c.name for c in CASES)})")
