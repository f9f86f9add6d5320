"""Figures that tell the story of a run: ``plot.png`` of ``sim`` / ``run`` / target runs.

Layout of :func:`run_figure` (every artist that a test or a reader looks for has a
``gid``):

* left, over the whole run: reference and tip, voltage, error and (when the log or the
  experiment has one) the disturbance F_m with its onset marked (``gid="onset"``);
* right: a zoom on the reference step (or the initial transient) and a zoom on the
  disturbance response, each with the voltage on a second axis, and the key metrics;
* samples a host-loop run missed (no row in its log) are shaded on the time axes
  (``gid="gap"``, the longest :data:`MAX_GAP_MARKS`) and counted above them;
* the voltage axis is scaled to the signal; the ±limit lines (``gid="u_limit"``) are drawn
  and labelled only when the signal comes within :data:`LIMIT_NEAR` of the limit, and the
  peak of |u| is marked (``gid="u_peak"``) so that a one-sample spike is visible.

Matplotlib with the Agg backend only (headless benches, CI).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.axes import Axes  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from piezoctl.logs.robust_plot import (  # noqa: E402  (robust.png: see piezoctl.logs.robust_plot)
    VERDICT_COLOURS,
    corner_verdict,
    parameter_influence,
    plot_robust,
    robust_figure,
)

__all__ = ["LIMIT_NEAR", "MAX_GAP_MARKS", "METRIC_ROWS", "U_LIMIT", "VERDICT_COLOURS",
           "corner_verdict", "mark_gaps", "mark_onsets", "metric_value", "onsets",
           "parameter_influence", "plot_robust", "plot_run", "robust_figure", "run_figure",
           "run_layout", "run_title", "voltage_axis", "wire_subtitle", "zoom_window"]

#: The ±limit lines are drawn when the peak |u| reaches this fraction of the limit.
LIMIT_NEAR = 0.5
#: The amplifier's output limit [V] (the controllers' default ``u_limit``).
U_LIMIT = 80.0
#: At most this many gaps (missed samples) are shaded in a run figure (the longest).
MAX_GAP_MARKS = 200


def voltage_axis(ax: Axes, t: np.ndarray | Sequence[np.ndarray],
                 u: np.ndarray | Sequence[np.ndarray], u_limit: float | None = U_LIMIT,
                 near: float = LIMIT_NEAR, mark_peak: bool = True) -> bool:
    """Scale ``ax``'s y axis to the voltage signal(s) ``u`` and draw the ±``u_limit``
    lines only on the side(s) the signal comes near.

    Parameters
    ----------
    ax : the voltage axes (the traces are already drawn)
    t, u : one time/voltage array pair, or sequences of them (one per run)
    u_limit : the output limit [V], or None
    near : fraction of the limit the peak must reach for the line to be drawn
    mark_peak : mark and label the largest |u| (so a single-sample spike is visible)

    Returns
    -------
    bool
        Whether a limit line was drawn.
    """
    ts = [np.asarray(t)] if isinstance(t, np.ndarray) else [np.asarray(x) for x in t]
    us = [np.asarray(u)] if isinstance(u, np.ndarray) else [np.asarray(x) for x in u]
    finite = [x[np.isfinite(x)] for x in us]
    allu = np.concatenate(finite) if finite else np.zeros(0)
    if allu.size == 0:
        return False
    lo, hi = float(np.min(allu)), float(np.max(allu))
    drawn = False
    if u_limit is not None and math.isfinite(u_limit) and u_limit > 0:
        for sgn, reach in ((1, hi), (-1, -lo)):
            if reach >= near * u_limit:
                ax.axhline(sgn * u_limit, color="0.35", ls="--", lw=0.9, gid="u_limit")
                ax.annotate(f"{'+' if sgn > 0 else '−'}{u_limit:g} V limit",
                            xy=(1.0, sgn * u_limit), xycoords=("axes fraction", "data"),
                            xytext=(-4, -10 if sgn > 0 else 4), textcoords="offset points",
                            ha="right", fontsize=7, color="0.3", gid="u_limit_label")
                lo, hi = min(lo, sgn * u_limit), max(hi, sgn * u_limit)
                drawn = True
    span = hi - lo
    pad = 0.08 * span if span > 0 else max(0.5, 0.1 * abs(hi))
    ax.set_ylim(lo - pad, hi + pad)
    if mark_peak:
        best = max(range(len(us)), key=lambda i: np.nanmax(np.abs(us[i])) if us[i].size else -1)
        i = int(np.nanargmax(np.abs(us[best])))
        tp, up = float(ts[best][i]), float(us[best][i])
        ax.plot([tp], [up], marker="v" if up >= 0 else "^", color="k", ms=5, ls="none",
                gid="u_peak")
        ax.annotate(f"peak |u| {abs(up):.3g} V at {tp:.4g} s", xy=(tp, up),
                    xytext=(6, -10 if up >= 0 else 4), textcoords="offset points", fontsize=7)
    return drawn


def onsets(log: Mapping[str, np.ndarray], exp: Any = None) -> dict[str, float]:
    """Times of the reference change and the disturbance onset.

    From the experiment when given (its reference ``t0``, its disturbance ``t0``), else
    from the log (the first sample where ``r`` or a finite ``F_m`` leaves its first value).

    Parameters
    ----------
    log : mapping of str to ndarray
        The log's columns (``t`` [s], ``r`` [m], ``F_m``).
    exp : Experiment, optional
        The experiment the log is of.
    """
    ev: dict[str, float] = {}
    if exp is not None:
        ref = exp.reference
        if ref.kind != "zero":
            ev["reference"] = float(ref.t0)
        if exp.disturbance.get("kind", "none") != "none":
            ev["disturbance"] = float(exp.disturbance.get("t0", 0.0))
        return ev
    t = log["t"]
    for key, col in (("reference", "r"), ("disturbance", "F_m")):
        x = log.get(col)
        if x is None or x.size == 0 or not np.all(np.isfinite(x)):
            continue
        scale = float(np.max(np.abs(x)))
        if scale == 0.0:
            continue
        moved = np.flatnonzero(np.abs(x - x[0]) > 1e-9 * scale)
        if x[0] != 0.0:
            ev[key] = float(t[0])
        elif moved.size:
            ev[key] = float(t[max(moved[0] - 1, 0)]) if moved[0] > 0 else float(t[0])
    return ev


def zoom_window(t: np.ndarray, e: np.ndarray, t0: float, t_end: float) -> tuple[float, float]:
    """A zoom window from just before ``t0`` to where the error ``e`` has settled (within
    5 % of the transient's size around its final value), at least 20 samples, at most to
    ``t_end``.

    Parameters
    ----------
    t, e : time [s] and error of the run
    t0 : the event (reference step, disturbance onset) [s]
    t_end : the window ends at the latest here (the next event, or the end of the run)

    Returns
    -------
    tuple of float
        The window's start and end [s].
    """
    Ts = float(t[1] - t[0]) if t.size > 1 else 1.0
    sel = (t >= t0) & (t < t_end)
    if np.count_nonzero(sel) < 3:
        return t0 - 5 * Ts, t0 + 20 * Ts
    ts, es = t[sel], e[sel]
    es = np.where(np.isfinite(es), es, 0.0)
    final = float(np.mean(es[-max(1, es.size // 20):]))
    dev = np.abs(es - final)
    size = float(np.max(dev))
    if size == 0.0:
        w = 20 * Ts
    else:
        out = np.flatnonzero(dev > 0.05 * size)
        w = (float(ts[out[-1]]) - t0) * 1.3 if out.size else 20 * Ts
    w = min(max(w, 20 * Ts), t_end - t0)
    return t0 - 0.1 * w, t0 + w


#: The metrics shown in the figures: (label, metrics.json key, scale, unit, format).
METRIC_ROWS = (("peak |u|", "peak_abs_u_V", 1.0, "V", ".3f"),
               ("max |Δu|", "max_abs_du_V", 1.0, "V", ".3f"),
               ("TV(u)", "total_variation_u_V", 1.0, "V", ".1f"),
               ("at limit", "time_at_limit_s", 1.0, "s", ".4f"),
               ("RMS error", "rms_error_m", 1e6, "µm", ".4f"),
               ("peak |error|", "peak_abs_error_m", 1e6, "µm", ".4f"),
               ("final error", "final_error_m", 1e9, "nm", ".3f"),
               ("loop rate", "loop_rate_hz", 1.0, "Hz", ".0f"),
               ("latency p99", "latency_p99_s", 1e6, "µs", ".0f"),
               ("deadline misses", "deadline_misses", 1, "", "d"),
               ("missed samples", "missed_samples", 1, "", "d"),
               ("exit", "exit_code", 1, "", "d"))


def metric_value(m: Mapping[str, Any], key: str) -> str | None:
    """The metric ``key`` of ``m`` formatted as in the figures (scaled to the unit of
    :data:`METRIC_ROWS`, without the unit), or None when absent or not finite.

    Parameters
    ----------
    m : mapping
        Metrics (``metrics.json``'s numbers).
    key : str
        A metric name of :data:`METRIC_ROWS`, e.g. ``"peak_abs_u_V"``.
    """
    for _label, k, scale, _unit, fmt in METRIC_ROWS:
        if k == key:
            v = m.get(key)
            if v is None or (isinstance(v, float) and not math.isfinite(v)):
                return None
            return format(int(v) if fmt == "d" else v * scale, fmt)
    raise KeyError(f"no figure metric {key!r}")


def _metrics_text(m: Mapping[str, Any]) -> str:
    lines = []
    for label, key, _scale, unit, _fmt in METRIC_ROWS:
        val = metric_value(m, key)
        if val is not None:
            lines.append(f"{label:<16s}{val:>12s} {unit}")
    if m.get("reason") and m.get("reason") != "completed":
        import textwrap

        lines += textwrap.wrap(f"stop: {m['reason']}", 34)[:3]
    return "\n".join(lines)


def mark_onsets(axes: Sequence[Axes], ev: Mapping[str, float], label_ax: Axes | None) -> None:
    """Mark the events ``ev`` (:func:`onsets`) on every axes of ``axes`` with a dotted
    line (the disturbance's ``gid="onset"``, the reference's ``gid="reference_onset"``)
    and name them, with their time, above ``label_ax`` (None: no names).

    Parameters
    ----------
    axes : sequence of Axes
        The axes to mark.
    ev : mapping of str to float
        Event name -> time [s] (:func:`onsets`).
    label_ax : Axes or None
        The axes above which the names are written (None: no names).
    """
    for name, t_on in ev.items():
        for a in axes:
            a.axvline(t_on, color="C4" if name == "disturbance" else "0.5", ls=":", lw=1,
                      gid="onset" if name == "disturbance" else "reference_onset")
        if label_ax is None:
            continue
        label_ax.annotate(f"{name} at {t_on:g} s", xy=(t_on, 1.0),
                          xycoords=("data", "axes fraction"), xytext=(3, 2),
                          textcoords="offset points", fontsize=7,
                          color="C4" if name == "disturbance" else "0.35")


def mark_gaps(axes: Sequence[Axes], gaps: Sequence[tuple[int, int]], Ts: float,
              label_ax: Axes | None) -> None:
    """Shade the missed samples ``gaps`` ((first sample, length), the longest
    :data:`MAX_GAP_MARKS`) on every axes of ``axes`` (``gid="gap"``) and count them above
    ``label_ax``.

    Parameters
    ----------
    axes : sequence of Axes
        The axes to shade.
    gaps : sequence of (int, int)
        (first sample, number of samples) of each gap.
    Ts : float
        Control period [s] (sample -> time).
    label_ax : Axes or None
        The axes above which the count is written (None: not written).
    """
    shown = sorted(gaps, key=lambda g: -g[1])[:MAX_GAP_MARKS]
    for k0, length in shown:
        for a in axes:
            # at least a pixel-wide band: a one-sample gap in a long run stays visible
            a.axvspan((k0 - 0.5) * Ts, (k0 + length - 0.5) * Ts, color="C3", alpha=0.25,
                      lw=0.8, gid="gap")
    if label_ax is not None:
        missed = sum(g for _, g in gaps)
        label_ax.annotate(f"{missed} samples missed in {len(gaps)} gaps (shaded)",
                          xy=(1.0, 1.0), xycoords="axes fraction", xytext=(-3, 2),
                          textcoords="offset points", ha="right", fontsize=7, color="C3",
                          gid="gap_label")


def run_layout(n_left: int) -> tuple[Figure, Any, list[Axes]]:
    """The layout of a run figure: ``n_left`` stacked time axes sharing x in the left two
    thirds (displacement, voltage, error and, for 4, the disturbance; tick labels on the
    last only) and a third column for zooms and metrics.

    Parameters
    ----------
    n_left : int
        3 or 4.

    Returns
    -------
    fig : Figure
    gs : GridSpec
        ``n_left`` rows by 3 columns (the right column is ``gs[:, 2]``).
    left : list of Axes
        The time axes, top to bottom.
    """
    fig = plt.figure(figsize=(13, 2.0 * n_left + 1.2))
    gs = fig.add_gridspec(n_left, 3, width_ratios=(2.2, 2.2, 1.6),
                          height_ratios=(1, 1, 1, 0.7)[:n_left])
    ax0 = fig.add_subplot(gs[0, :2])
    left = [ax0] + [fig.add_subplot(gs[i, :2], sharex=ax0) for i in range(1, n_left)]
    for a in left[:-1]:
        a.tick_params(labelbottom=False)
    return fig, gs, left


def run_figure(log: Mapping[str, np.ndarray], title: str = "", u_limit: float | None = None,
               *, exp: Any = None, subtitle: str = "",
               metrics: Mapping[str, Any] | None = None, show_disturbance: bool = True,
               gaps: Sequence[tuple[int, int]] = (), Ts: float | None = None) -> Figure:
    """The ``plot.png`` figure of one run (see the module docstring for its layout).

    Parameters
    ----------
    log : the run log by column (``t, r, y, u`` at least; ``F_m`` when known)
    title : first title line (experiment, controller, plant)
    u_limit : the controller's output limit [V]
    exp : the :class:`~piezoctl.experiment.Experiment` (onsets, and F_m on a bench)
    subtitle : second title line (wire runs: transport, bench, observer, clock)
    metrics : the run's metrics (shown in the figure)
    show_disturbance : False: the experiment's disturbance is not marked (a run over a
        wire: the bench applies its own, which the host does not know)
    gaps : missed samples as (first sample, length) (:func:`piezoctl.logs.verdict.sample_loss`)
    Ts : the control period [s] (needed with ``gaps``)

    Returns
    -------
    matplotlib.figure.Figure
        The figure (the caller saves and closes it).
    """
    t, r, y, u = log["t"], log["r"], log["y"], log["u"]
    e = r - y
    t_last = float(t[-1]) if t.size else 0.0
    # events after the last sample (a run that stopped early) are not drawn
    ev = {k: v for k, v in onsets(log, exp).items() if v <= t_last}
    if not show_disturbance:
        ev.pop("disturbance", None)
    fm = log.get("F_m")
    has_fm = (fm is not None and fm.size and np.all(np.isfinite(fm))
              and float(np.max(np.abs(fm))) > 0.0)
    n_left = 4 if (has_fm or "disturbance" in ev) else 3
    fig, gs, left = run_layout(n_left)
    ax_y, ax_u, ax_e = left[:3]
    ax_y.plot(t, r * 1e6, "k-", lw=1, label="reference r")
    ax_y.plot(t, y * 1e6, "C0--", lw=1.2, label="tip y")
    ax_y.set_ylabel("displacement [µm]")
    ax_y.legend(loc="best", fontsize=8)
    ax_u.plot(t, u, "C1-", lw=0.9, label="u")
    voltage_axis(ax_u, t, u, u_limit)
    ax_u.set_ylabel("voltage u [V]")
    ax_e.plot(t, e * 1e6, "C3-", lw=1)
    ax_e.set_ylabel("error r − y [µm]")
    if n_left == 4:
        ax_f = left[3]
        ax_f.set_gid("F_m")
        if has_fm:
            ax_f.plot(t, fm, "C4-", lw=0.9)
        else:
            ax_f.text(0.5, 0.5, "F_m applied by the bench (not measured by the host)",
                      ha="center", va="center", transform=ax_f.transAxes, fontsize=8)
        ax_f.set_ylabel("disturbance F_m [N]")
    left[-1].set_xlabel("time [s]")
    mark_onsets(left, ev, ax_y)
    if gaps and Ts:
        mark_gaps(left, gaps, Ts, ax_y)
    for a in left:
        a.grid(True, alpha=0.3)

    # zooms: the step (or the first transient) and the disturbance response
    t_end = float(t[-1]) if t.size else 0.0
    t_ref = ev.get("reference", float(t[0]) if t.size else 0.0)
    t_dist = ev.get("disturbance")
    zooms = [("step", t_ref, t_dist if t_dist is not None and t_dist > t_ref else t_end)]
    if t_dist is not None:
        nxt = [v for v in (t_ref,) if v > t_dist]
        zooms.append(("disturbance", t_dist, min(nxt) if nxt else t_end))
    n_zoom_rows = max(1, n_left - 1)
    per = n_zoom_rows // 2 if len(zooms) == 2 else n_zoom_rows
    for j, (kind, t_on, t_stop) in enumerate(zooms):
        rows = slice(j * per, (j + 1) * per) if len(zooms) == 2 else slice(0, n_zoom_rows)
        az = fig.add_subplot(gs[rows, 2])
        az.set_gid(f"zoom_{kind}")
        a, b = zoom_window(t, e, t_on, t_stop)
        sel = (t >= a) & (t <= b)
        if kind == "step":
            az.plot(t[sel], r[sel] * 1e6, "k-", lw=1, label="r")
            az.plot(t[sel], y[sel] * 1e6, "C0--", lw=1.2, label="y")
            az.set_ylabel("displacement [µm]")
            az.set_title(f"zoom: reference at {t_on:g} s", fontsize=9)
        else:
            az.plot(t[sel], e[sel] * 1e6, "C3-", lw=1, label="r − y")
            az.set_ylabel("error [µm]")
            az.set_title(f"zoom: disturbance at {t_on:g} s", fontsize=9)
            az.axvline(t_on, color="C4", ls=":", lw=1, gid="onset")
        av = az.twinx()
        av.plot(t[sel], u[sel], "C1-", lw=0.8, alpha=0.8, label="u")
        voltage_axis(av, t[sel], u[sel], u_limit, mark_peak=False)
        av.set_ylabel("u [V]", color="C1", fontsize=8)
        av.tick_params(axis="y", labelsize=7, colors="C1")
        az.set_xlim(a, b)
        az.tick_params(labelsize=7)
        az.grid(True, alpha=0.3)
        az.legend(loc="best", fontsize=7)
    am = fig.add_subplot(gs[n_left - 1, 2])
    am.set_gid("metrics")
    am.axis("off")
    am.text(0.0, 1.0, _metrics_text(metrics or {}), va="top", ha="left", family="monospace",
            fontsize=7.5, transform=am.transAxes)
    fig.suptitle(title + ("\n" + subtitle if subtitle else ""), fontsize=11)
    fig.tight_layout()
    return fig


def plot_run(log: Mapping[str, np.ndarray], path: str | Path, title: str = "",
             u_limit: float | None = None, *, exp: Any = None, subtitle: str = "",
             metrics: Mapping[str, Any] | None = None, show_disturbance: bool = True,
             gaps: Sequence[tuple[int, int]] = (), Ts: float | None = None) -> Path:
    """Draw :func:`run_figure` to ``path`` (PNG) and close it.

    Parameters
    ----------
    log : mapping of str to ndarray
        The log's columns in SI units (``t, r, y, u``, ...; :func:`piezoctl.logs.recorder.read_log`).
    path : str or Path
        The PNG to write.
    title : str, optional
        First title line (e.g. :func:`run_title`).
    u_limit : float, optional
        The controller's output limit [V], drawn on the voltage axis.
    exp : Experiment, optional
        The experiment (its onsets are marked, :func:`onsets`; F_m on a bench).
    subtitle : str, optional
        Second title line (e.g. :func:`wire_subtitle`).
    metrics : mapping, optional
        Metrics to print beside the plots (``metrics.json``'s numbers).
    show_disturbance : bool, optional
        False: the experiment's disturbance is not marked (a run over a wire: the bench
        applies its own, which the host does not know).
    gaps : sequence of (int, int), optional
        Missed samples (first sample, length) to shade
        (:func:`piezoctl.logs.verdict.sample_loss`).
    Ts : float, optional
        Control period [s] (needed with ``gaps``).
    """
    fig = run_figure(log, title, u_limit, exp=exp, subtitle=subtitle, metrics=metrics,
                     show_disturbance=show_disturbance, gaps=gaps, Ts=Ts)
    path = Path(path)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def run_title(exp: Any) -> str:
    """``name: controller on plant`` (+ observer) of an experiment."""
    obs = f", observer {exp.observer}" if getattr(exp, "observer", None) else ""
    return f"{exp.name}: {exp.controller} on plant {exp.plant}{obs}"


def wire_subtitle(transport: str, bench: str | None, observer: str | None, clock: str,
                  remote: str | None = None) -> str:
    """The second title line of a wire run: transport, bench preset, observer, clock.

    Parameters
    ----------
    transport : str
        The transport spec (``inproc``, ``serial:...``, ``can:...``).
    bench : str or None
        The bench preset (``--bench``), None when not known.
    observer : str or None
        The observer preset.
    clock : str
        ``"lockstep"`` or ``"realtime"``.
    remote : str, optional
        The remote stepper's spec (``--remote``), when the law ran there.
    """
    parts = [f"via {transport}", f"bench {bench or 'unknown'}",
             f"observer {observer or 'none'}" if remote is None else f"controller on {remote}",
             f"clock {clock}"]
    return " · ".join(parts)
