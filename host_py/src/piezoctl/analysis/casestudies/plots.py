"""The case-study figures (matplotlib, Agg).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from .bode import plot_bode
from .evaluate import FIG05_KEYS
from .signals import hysteresis_voltage, window


def _plot_fig05(res: dict[str, Any], path: Path) -> Path:
    plt = _plt()
    fig, ax = plt.subplots(1, 4, figsize=(16, 4))
    for i, key in enumerate(FIG05_KEYS):
        r = res[key]
        Q = r.log["Q"]
        f = hysteresis_voltage(r.experiment.plant, Q)
        ax[i].plot(Q * 1e6, f * 1e3, "C0-", lw=0.8)
        ax[i].set_xlabel("Q [µC]")
        ax[i].set_ylabel("f(Q) [mV]")
        ax[i].set_title(f"{r.experiment.plant}, q'0 = {r.experiment.x0[1]:g} m/s", fontsize=9)
        ax[i].grid(True, alpha=0.3)
        ax[3].plot(r.log["t"], r.log["y"] / np.max(np.abs(r.log["y"])), lw=0.8,
                   label=f"{r.experiment.plant}, q'0 = {r.experiment.x0[1]:g}")
    ax[3].set_xlabel("t [s]")
    ax[3].set_ylabel("tip y / max|y|")
    ax[3].legend(fontsize=7)
    ax[3].grid(True, alpha=0.3)
    fig.suptitle("Fig. 5: free vibration, u = 0, F_m = 0, initial tip velocity: f(Q) vs Q")
    return _save(fig, path)


def _plot_fig07(res: dict[str, Any], path: Path) -> Path:
    return plot_bode(res["bode"], path, "Fig. 7: sliding dynamics eq. (30), Table 5 manifold")


def _plot_robust(res: dict[str, Any], path: Path) -> Path:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(9, 4))
    for c, st in (("icsmc_paper", "C3o"), ("icsmc_robust", "C0."), ):
        rho = [k.spectral_radius for k in res[c].corners]
        ax.plot(range(len(rho)), rho, st, ms=3, label=c)
    ax.axhline(1.0, color="k", lw=1)
    ax.set_xlabel("corner #")
    ax.set_ylabel("spectral radius")
    ax.legend()
    ax.grid(True, alpha=0.3)
    ax.set_title("Robustness over the ±10 % box (linearized, 10 kHz)")
    return _save(fig, path)


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    _plt().close(fig)
    return Path(path)


STYLES = ("C0--", "C1-", "C2-.", "C3:", "C5-", "C6--")
#: The metrics of each run in a report figure: (column head, metrics key).
REPORT_METRICS = (("peak|u| V", "peak_abs_u_V"), ("RMS e µm", "rms_error_m"),
                  ("peak|e| µm", "peak_abs_error_m"), ("final e nm", "final_error_m"))


def report_zooms(exp: Any, ev: dict[str, float], t_end: float) -> list[tuple[str, float, float]]:
    """The zooms a report figure has: on the reference step (a step or the first edge of a
    square wave) and on the response to a step disturbance, as (kind, onset, latest end).

    Parameters
    ----------
    exp : Experiment
        The experiment drawn.
    ev : dict of str to float
        Its onsets [s] (:func:`piezoctl.logs.plots.onsets`).
    t_end : float
        End of the run [s].
    """
    ref, dist = exp.reference, exp.disturbance
    zooms = []
    t_dist = ev.get("disturbance") if dist.get("kind") == "step" else None
    if ref.kind in ("step", "square") and "reference" in ev:
        t_on = ev["reference"]
        stop = t_end if ref.kind == "step" else t_on + 0.5 / float(ref.frequency)
        if t_dist is not None and t_dist > t_on:
            stop = min(stop, t_dist)
        zooms.append(("step", t_on, min(stop, t_end)))
    if t_dist is not None:
        later = [v for k, v in ev.items() if k != "disturbance" and v > t_dist]
        zooms.append(("disturbance", t_dist, min([t_end, *later])))
    return zooms


def _metrics_table(runs: dict[str, Any]) -> str:
    from piezoctl.logs.plots import metric_value

    w = max(len(k) for k in runs)
    head = f"{'run':<{w}s}" + "".join(f"{h:>12s}" for h, _ in REPORT_METRICS)
    rows = [head] + [f"{k:<{w}s}" + "".join(f"{metric_value(r.metrics, key) or '-':>12s}"
                                             for _, key in REPORT_METRICS)
                     for k, r in runs.items()]
    return "\n".join(rows)


def plot_runs(res: dict[str, Any], path: Path, title: str, xlim: tuple[float, float] | None = None
              ) -> Path:
    """Draw :func:`runs_figure` to ``path`` (PNG) and close it.

    Parameters
    ----------
    res : dict
        The case study's runs (name -> result).
    path : Path
        The PNG to write.
    title : str
        Figure title.
    xlim : tuple of float, optional
        Time axis limits [s].
    """
    return _save(runs_figure(res, title, xlim), path)


def runs_figure(res: dict[str, Any], title: str, xlim: tuple[float, float] | None = None) -> Any:
    """Every run of a case, one style per run: the layout of ``plot.png``
    (:func:`piezoctl.logs.plots.run_figure`) for several runs.

    Left, over the run (or ``xlim``): reference and tip, voltage (scaled to the signals,
    the ±limit only when near), error and, with a disturbance, F_m; the reference and
    disturbance onsets marked. Right: the zooms of :func:`report_zooms` (displacement at the
    step, error after the disturbance, with the voltage on a second axis) and the key
    metrics of each run.

    Parameters
    ----------
    res : the case's results by run name (those with a ``log`` are drawn)
    title : the figure title
    xlim : the time range of the left column (None: the whole run)

    Returns
    -------
    matplotlib.figure.Figure
        The figure (the caller saves and closes it).
    """
    from piezoctl.logs.plots import mark_onsets, onsets, run_layout, voltage_axis, zoom_window

    runs = {k: v for k, v in res.items() if hasattr(v, "log")}
    first = next(iter(runs.values()))
    exp, t0 = first.experiment, first.log["t"]
    t_end = float(t0[-1])
    # an event at the first sample (a disturbance on from the start) has no onset to mark
    ev = {k: v for k, v in onsets(first.log, exp).items() if t0[0] < v <= t_end}
    fms = [r.log.get("F_m") for r in runs.values()]
    has_fm = any(f is not None and f.size and np.all(np.isfinite(f)) and np.max(np.abs(f)) > 0
                 for f in fms)
    n_left = 4 if (has_fm or "disturbance" in ev) else 3
    fig, gs, left = run_layout(n_left)
    ax_y, ax_u, ax_e = left[:3]
    ax_y.plot(t0, first.log["r"] * 1e6, "k-", lw=1, label="reference")
    for (k, r), st in zip(runs.items(), STYLES, strict=False):
        lg = r.log
        ax_y.plot(lg["t"], lg["y"] * 1e6, st, lw=1, label=k)
        ax_u.plot(lg["t"], lg["u"], st, lw=1, label=k)
        ax_e.plot(lg["t"], (lg["r"] - lg["y"]) * 1e6, st, lw=1, label=k)
    sel = [slice(None) if xlim is None else (r.log["t"] >= xlim[0]) & (r.log["t"] <= xlim[1])
           for r in runs.values()]
    voltage_axis(ax_u, [r.log["t"][s] for r, s in zip(runs.values(), sel, strict=True)],
                 [r.log["u"][s] for r, s in zip(runs.values(), sel, strict=True)])
    ax_y.set_ylabel("tip y [µm]")
    ax_u.set_ylabel("u [V]")
    ax_e.set_ylabel("error r − y [µm]")
    if n_left == 4:
        ax_f = left[3]
        ax_f.set_gid("F_m")
        same = all(f is not None and fms[0] is not None and np.array_equal(f, fms[0]) for f in fms)
        for (k, r), st in list(zip(runs.items(), STYLES, strict=False))[:1 if same else None]:
            if r.log.get("F_m") is not None:
                ax_f.plot(r.log["t"], r.log["F_m"] * 1e6, "C4-" if same else st, lw=0.8,
                          label="all runs" if same else k)
        ax_f.set_ylabel("F_m [µN]")
    left[-1].set_xlabel("t [s]")
    mark_onsets(left, ev, ax_y)
    for a in left:
        a.grid(True, alpha=0.3)
        if xlim:
            a.set_xlim(*xlim)
    for a in left[:3]:
        a.legend(loc="best", fontsize=8)
    zooms = report_zooms(exp, ev, t_end)
    for j, (kind, t_on, t_stop) in enumerate(zooms):
        az = fig.add_subplot(gs[j * (n_left - 1) // len(zooms):(j + 1) * (n_left - 1)
                                // len(zooms), 2])
        az.set_gid(f"zoom_{kind}")
        av = az.twinx()
        wins = [zoom_window(r.log["t"], r.log["r"] - r.log["y"], t_on, t_stop)
                for r in runs.values()]
        a, b = min(w[0] for w in wins), max(w[1] for w in wins)
        if kind == "step":
            m = (t0 >= a) & (t0 <= b)
            az.plot(t0[m], first.log["r"][m] * 1e6, "k-", lw=1)
        us, ts = [], []
        for (k, r), st in zip(runs.items(), STYLES, strict=False):
            lg = r.log
            m = (lg["t"] >= a) & (lg["t"] <= b)
            x = lg["y"] if kind == "step" else lg["r"] - lg["y"]
            az.plot(lg["t"][m], x[m] * 1e6, st, lw=1, label=k)
            av.plot(lg["t"][m], lg["u"][m], st[:2] + "-", lw=0.6, alpha=0.45)
            ts.append(lg["t"][m])
            us.append(lg["u"][m])
        voltage_axis(av, ts, us, mark_peak=False)
        av.set_ylabel("u [V] (light)", fontsize=8)
        av.tick_params(axis="y", labelsize=7)
        az.set_ylabel("tip y [µm]" if kind == "step" else "error [µm]")
        az.set_title(f"zoom: {'reference' if kind == 'step' else 'disturbance'} at {t_on:g} s",
                     fontsize=9)
        if kind == "disturbance":
            az.axvline(t_on, color="C4", ls=":", lw=1, gid="onset")
        az.set_xlim(a, b)
        az.tick_params(labelsize=7)
        az.grid(True, alpha=0.3)
    am = fig.add_subplot(gs[n_left - 1, 2] if zooms else gs[:, 2])
    am.set_gid("metrics")
    am.axis("off")
    am.text(0.0, 1.0, _metrics_table(runs), va="top", ha="left", family="monospace",
            fontsize=7, transform=am.transAxes)
    fig.suptitle(title)
    return fig


def _plot_fig11(res: dict[str, Any], path: Path) -> Path:
    from piezoctl.logs.plots import mark_onsets, onsets, voltage_axis

    plt = _plt()
    fig, ax = plt.subplots(2, 2, figsize=(11, 7.6))
    runs = {key: res[key] for key in ("ivsc", "icsmc")}
    zooms = ((0.09, 0.13), (2.49, 2.6))
    for key, st in (("ivsc", "C1-"), ("icsmc", "C0--")):
        log = runs[key].log
        ax[0, 0].plot(log["t"], log["y"] * 1e6, st, lw=1, label=key)
        ax[0, 1].plot(log["t"], log["u"], st, lw=1, label=key)
        for a, (t0, t1) in zip(ax[1], zooms, strict=True):
            sel = window(log, t0, t1)
            a.plot(log["t"][sel], log["u"][sel], st, lw=1, label=key)
    ax[0, 0].plot(log["t"], log["r"] * 1e6, "k-", lw=0.8, label="reference")
    logs = [r.log for r in runs.values()]
    voltage_axis(ax[0, 1], [lg["t"] for lg in logs], [lg["u"] for lg in logs])
    for a, (t0, t1) in zip(ax[1], zooms, strict=True):
        sels = [window(lg, t0, t1) for lg in logs]
        voltage_axis(a, [lg["t"][m] for lg, m in zip(logs, sels, strict=True)],
                     [lg["u"][m] for lg, m in zip(logs, sels, strict=True)], mark_peak=False)
    ev = onsets(log, runs["icsmc"].experiment)
    mark_onsets(list(ax[0]), ev, ax[0, 0])
    mark_onsets([ax[1, 0]], {k: v for k, v in ev.items() if k == "reference"}, None)
    mark_onsets([ax[1, 1]], {k: v for k, v in ev.items() if k == "disturbance"}, None)
    ax[0, 0].set_ylabel("tip [µm]")
    ax[0, 1].set_ylabel("u [V]")
    ax[1, 0].set_title("u near the reference step (0.1 s)")
    ax[1, 1].set_title("u near the disturbance step (2.5 s)")
    for a in ax.ravel():
        a.grid(True, alpha=0.3)
        a.legend(fontsize=8)
        a.set_xlabel("t [s]")
    fig.text(0.01, 0.005, _metrics_table(runs), family="monospace", fontsize=7, va="bottom")
    fig.suptitle("Figs. 11-12: IVSC (Table 4) vs ICSMC (Table 5)")
    fig.tight_layout(rect=(0, 0.06, 1, 1))
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return Path(path)


def _plot_hyst(res: dict[str, Any], path: Path) -> Path:
    plt = _plt()
    fig, ax = plt.subplots(2, 1, figsize=(13, 7), sharex=True)
    for i, pl in enumerate(("paper", "strong")):
        for c, st in (("icsmc", "C0-"), ("icsmc_nofhat", "C1--"), ("lqr", "C2-.")):
            log = res[f"{pl}_{c}"].log
            ax[i].plot(log["t"], (log["r"] - log["y"]) * 1e6, st, lw=1, label=c)
        lab = "paper (table1)" if pl == "paper" else "paper_strong (strong_pzt)"
        ax[i].set_title(f"tracking error, plant {lab}")
        ax[i].set_ylabel("r − y [µm]")
        ax[i].grid(True, alpha=0.3)
        ax[i].legend(fontsize=8, loc="upper left")
        table = _metrics_table({c: res[f"{pl}_{c}"] for c in ("icsmc", "icsmc_nofhat", "lqr")})
        ax[i].text(1.02, 0.5, table, transform=ax[i].transAxes, ha="left", va="center",
                   family="monospace", fontsize=7, gid="metrics")
    ax[1].set_xlabel("t [s]")
    fig.suptitle("Hysteresis compensation: ICSMC with / without fhat, LQR; 5 µm 1 Hz sine")
    return _save(fig, path)


def _plot_generic(title: str, xlim: tuple[float, float] | None = None):
    return lambda res, path: plot_runs(res, path, title, xlim)
