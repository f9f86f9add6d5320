"""The report's run figures (casestudies.plots.runs_figure) have what plot.png has, where
the case has it: the F_m panel with the disturbance onset marked, zooms on the reference
step and on the response to a step disturbance, the ±limit only when a run comes near it,
and each run's key metrics in the figure (as piezoctl.logs.plots formats them)."""

from __future__ import annotations

from types import SimpleNamespace

import matplotlib.pyplot as plt
import numpy as np
from piezoctl.analysis.casestudies.plots import runs_figure
from piezoctl.logs.plots import metric_value
from piezoctl_core.experiment import Experiment


def _run(exp, peak_u, seed=0):
    """A synthetic log shaped like the experiment (the step at 0.1 s, F_m from the
    experiment's disturbance) and metrics computed from it."""
    t = np.arange(0.0, 5.0, 1e-3)
    r = np.where(t >= exp.reference.t0, 1e-5, 0.0) if exp.reference.kind == "step" else 0 * t
    y = r * (1 - np.exp(-np.maximum(t - 0.1, 0) / 0.02))
    d = exp.disturbance
    if d["kind"] == "step":
        fm = np.where(t >= d["t0"], d["amplitude"], 0.0)
    else:
        fm = np.random.default_rng(seed).normal(0.0, d["std"], t.size)
    y = y + 1e-2 * fm * np.exp(-np.maximum(t - d.get("t0", 0.0), 0) / 0.05) * (t >= d.get("t0", 0))
    u = 9.0 * r / 1e-5
    u[100] = peak_u  # one-sample spike at the step
    e = r - y
    m = {"peak_abs_u_V": float(np.max(np.abs(u))), "rms_error_m": float(np.sqrt(np.mean(e**2))),
         "peak_abs_error_m": float(np.max(np.abs(e))), "final_error_m": float(e[-1])}
    return SimpleNamespace(experiment=exp, log={"t": t, "r": r, "y": y, "u": u, "F_m": fm},
                           metrics=m)


def _by_gid(fig, gid):
    return [a for ax in fig.axes for a in [ax, *ax.get_children()] if a.get_gid() == gid]


def _text(fig):
    return "\n".join(t.get_text() for ax in fig.axes for t in ax.texts)


def test_step_and_disturbance_case_has_zooms_fm_onset_and_metrics():
    exp = Experiment.load("fig09_csmc_step_disturbance")
    res = {"csmc": _run(exp, 41.1), "icsmc": _run(exp, 9.8)}
    fig = runs_figure(res, "Fig. 9")
    try:
        assert _by_gid(fig, "zoom_step") and _by_gid(fig, "zoom_disturbance")
        assert _by_gid(fig, "F_m")
        onsets = _by_gid(fig, "onset")
        assert onsets and all(ln.get_xdata()[0] == exp.disturbance["t0"] for ln in onsets)
        (fm_ax,) = _by_gid(fig, "F_m")
        assert fm_ax.get_lines()[0].get_ydata().max() == exp.disturbance["amplitude"] * 1e6
        text = _text(fig)
        for name, r in res.items():
            row = next(ln for ln in text.splitlines() if ln.startswith(name + " "))
            for key in ("peak_abs_u_V", "rms_error_m", "final_error_m"):
                assert metric_value(r.metrics, key) in row
        # 41.1 V >= half the 80 V limit: the +80 V line is drawn (not the -80 V one)
        lims = [ln.get_ydata()[0] for ln in _by_gid(fig, "u_limit")]
        assert 80.0 in lims and -80.0 not in lims
    finally:
        plt.close(fig)


def test_limit_line_only_when_near_and_no_zoom_without_a_step():
    exp = Experiment.load("fig09_csmc_step_disturbance")
    fig = runs_figure({"icsmc": _run(exp, 9.8)}, "small u")
    try:
        assert not _by_gid(fig, "u_limit")
    finally:
        plt.close(fig)
    exp = Experiment.load("fig14_zero_gaussian_ivsc")  # zero reference, F_m from t = 0
    fig = runs_figure({"ivsc": _run(exp, 3.0), "icsmc": _run(exp, 3.0)}, "Fig. 14")
    try:
        assert not _by_gid(fig, "zoom_step") and not _by_gid(fig, "zoom_disturbance")
        assert _by_gid(fig, "F_m") and _by_gid(fig, "metrics")
        assert not _by_gid(fig, "onset")  # on from the first sample: no onset to mark
        (fm_ax,) = _by_gid(fig, "F_m")
        assert len(fm_ax.get_lines()) == 1  # the same F_m in both runs: drawn once
    finally:
        plt.close(fig)
