"""The Fig. 8 LQR input-weight search that produced ``config/controllers/lqr_fig8.toml``
(``python -m piezoctl.analysis.casestudies fit-lqr-fig8``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

from piezoctl_core.plant import PlantParams


def fit_lqr_equal_peak(icsmc_experiment: str = "fig08_sine_lqr_vs_icsmc_icsmc",
                       base_preset: str = "lqr_paper", xtol: float = 1e-4
                       ) -> dict[str, Any]:
    """Input weight r of the LQR (state weights q of ``base_preset``) for which the LQR's
    peak |u| equals the ICSMC's on the same sinusoid with F_m = 0.

    Each evaluation designs K = lqr_design(nominal plant, q, r) (continuous Riccati) and
    simulates the ICSMC experiment with the LQR in its place; ``scipy.optimize.brentq``
    finds the root of peak|u|_LQR(log10 r) - peak|u|_ICSMC.

    Parameters
    ----------
    icsmc_experiment : str, optional
        The ICSMC experiment whose sinusoid and peak |u| are matched.
    base_preset : str, optional
        LQR preset whose state weights q are kept.
    xtol : float, optional
        Tolerance of ``brentq`` on log10 r.
    """
    from piezoctl_core.experiment import Experiment
    from scipy.optimize import brentq

    from piezoctl.analysis.design import lqr_design
    from piezoctl.engines.sim import simulate
    from piezoctl.laws.baselines import Lqr, LqrParams

    exp = Experiment.load(icsmc_experiment)
    target = simulate(exp).metrics["peak_abs_u_V"]
    base = LqrParams.from_toml(base_preset, exp.Ts)
    plant = PlantParams.from_preset(exp.plant)
    q = list(base.q)
    evals: list[tuple[float, float]] = []

    def peak(log_r: float) -> float:
        K = lqr_design(plant, q, 10.0 ** log_r)
        params = base.with_(k=tuple(float(v) for v in K))
        res = simulate(replace(exp, controller=base_preset),
                       controller_factory=lambda e: Lqr(params.with_(Ts=e.Ts)))
        evals.append((10.0 ** log_r, res.metrics["peak_abs_u_V"]))
        return res.metrics["peak_abs_u_V"] - target

    lo, hi = -6.0, 2.0
    log_r = brentq(peak, lo, hi, xtol=xtol)
    r = 10.0 ** log_r
    K = lqr_design(plant, q, r)
    return {"r": r, "q": q, "k": [float(v) for v in K], "target_peak_u_V": target,
            "peak_u_V": target + peak(log_r), "evaluations": evals,
            "experiment": icsmc_experiment, "base": base_preset}


def write_lqr_fig8(path: str | Path, fit: Mapping[str, Any], name: str = "lqr_fig8") -> Path:
    """Write the result of :func:`fit_lqr_equal_peak` as an LQR controller preset.

    Parameters
    ----------
    path : str or Path
        The TOML file to write.
    fit : mapping
        What :func:`fit_lqr_equal_peak` returned.
    name : str, optional
        ``[controller] name``.

    Returns
    -------
    Path
    """
    import tomli_w

    head = f"""# LQR with integral action for Fig. 8 ("we adjust the weightings in the LQR design so that
# the peak control voltage requirements for both controllers are the same under zero external
# excitations"). Written by `python -m piezoctl.analysis.casestudies fit-lqr-fig8 --experiment
# {fit['experiment']} --name {name}`
# (piezoctl.analysis.casestudies.fit_lqr_equal_peak): the state weights q are those of lqr_paper.toml;
# the input weight r was searched with scipy.optimize.brentq over log10 r in [-6, 2] so that
# the LQR's peak |u| on {fit['experiment']} (F_m = 0, paper plant, 10 kHz)
# equals the ICSMC's: target {fit['target_peak_u_V']:.6f} V, reached {fit['peak_u_V']:.6f} V
# after {len(fit['evaluations'])} simulations. K = piezoctl.analysis.design.lqr_design(
# PlantParams.from_preset("paper"), q, r) (continuous Riccati), u = -K [x1, x2, x3, x4, z].
# design.q: diag weights on [x1, x2, x3, x4, z] (SI), as lqr_paper; design.r [1/V^2] found
# by the search. hysteresis_estimate off: the paper's LQR treats the hysteresis as a
# disturbance.
"""
    doc = {
        "controller": {"kind": "lqr", "name": name,
                       "description": "LQR + integral, input weight set for equal peak |u| "
                                      f"with ICSMC on {fit['experiment']}",
                       "nominal_plant": "paper"},
        "design": {"method": "continuous", "q": [float(v) for v in fit["q"]],
                   "r": float(f"{fit['r']:.10g}")},
        "gains": {"k": [float(f"{v:.10g}") for v in fit["k"]]},
        "hysteresis_estimate": {"enabled": False, "preset": "table1"},
        "output": {"u_limit": 80.0, "antiwindup": True},
    }
    path = Path(path)
    path.write_text(head + "\n" + tomli_w.dumps(doc), encoding="utf-8")
    return path


def _main(argv: Sequence[str] | None = None) -> int:
    import argparse

    p = argparse.ArgumentParser(prog="python -m piezoctl.analysis.casestudies")
    p.add_argument("command", choices=["fit-lqr-fig8"])
    p.add_argument("--experiment", default="fig08_sine_lqr_vs_icsmc_icsmc",
                   help="the ICSMC experiment whose peak |u| the LQR must match")
    p.add_argument("--name", default="lqr_fig8", help="preset name (default lqr_fig8)")
    p.add_argument("--out", default=None, help="preset to write (default "
                   "config/controllers/NAME.toml)")
    a = p.parse_args(argv)
    from piezoctl_core.config import config_dir

    fit = fit_lqr_equal_peak(a.experiment)
    out = Path(a.out) if a.out else config_dir() / "controllers" / f"{a.name}.toml"
    write_lqr_fig8(out, fit, a.name)
    for r, pk in fit["evaluations"]:
        print(f"  r = {r:.6g}  peak |u| = {pk:.6f} V")
    print(f"r = {fit['r']:.6g}, K = {fit['k']}, peak {fit['peak_u_V']:.6f} V "
          f"(target {fit['target_peak_u_V']:.6f} V) -> {out}")
    return 0
