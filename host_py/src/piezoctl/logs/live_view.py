"""The figure of the ``--live`` viewer (window and FILE.png modes), made cheap to redraw.

A frame costs little because almost nothing is drawn again:

* **blitting**: the axes, ticks, labels, grid and limit lines are the *background*, drawn
  once and kept as a pixel copy (``canvas.copy_from_bbox``); a frame restores it
  (``restore_region``), draws the three traces and the status text (``draw_artist``) and
  puts the pixels on screen (``blit``) -- no tick or text layout per frame;
* **limits with hysteresis** (:func:`axis_limits`, :func:`time_limits`): the axes change
  only when the data leave them or shrink to a small part of them, with room to grow; only
  then is the background drawn again;
* **decimation for display** (:func:`minmax_decimate`): each trace is drawn with at most
  :data:`DISPLAY_POINTS` points, the minimum and maximum of each bin, so a one-sample
  spike stays visible;
* FILE.png: the Agg buffer of the blitted frame is written as a PNG with fast compression
  (Pillow, ``compress_level=1``) at a low resolution (:data:`FILE_DPI`), instead of a full
  ``savefig``.

``LiveView(..., blit=False)`` draws every frame in full (the way the viewer worked before,
and the fallback for a canvas that cannot blit); ``benchmarks/bench_live.py`` compares the
two on the same data.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

import numpy as np

from piezoctl.logs.plots import LIMIT_NEAR

#: At most this many points per trace are drawn (min and max of DISPLAY_POINTS/2 bins).
DISPLAY_POINTS = 1200
#: Resolution of FILE.png [dpi] (the figure is 8 x 5.5 in: 480 x 330 pixels).
FILE_DPI = 60
#: The time axis spans at least this much [s] (so a young run moves it rarely).
MIN_TIME_SPAN = 1.0
#: Resolution of the window [dpi].
WINDOW_DPI = 90


def minmax_decimate(t: np.ndarray, x: np.ndarray, m: int = DISPLAY_POINTS
                    ) -> tuple[np.ndarray, np.ndarray]:
    """At most ``m`` points of the trace (t, x) that look the same when drawn.

    The samples are split into ``m // 2`` bins of equal count; each bin gives its minimum
    and its maximum, in time order, so peaks (a one-sample spike) are kept.

    Parameters
    ----------
    t, x : the trace (same length, ``t`` increasing)
    m : the largest number of points returned (>= 4)

    Returns
    -------
    tuple of numpy.ndarray
        The decimated ``t`` and ``x`` (the input itself when it has at most ``m`` points).
    """
    n = x.size
    if n <= m:
        return t, x
    nb = max(2, m // 2)
    k = n // nb
    used = nb * k
    xb = x[:used].reshape(nb, k)
    base = np.arange(nb) * k
    i_lo = base + np.argmin(xb, axis=1)
    i_hi = base + np.argmax(xb, axis=1)
    idx = np.sort(np.concatenate([i_lo, i_hi]))
    if used < n:  # the tail that does not fill a bin: its last sample (the newest point)
        idx = np.append(idx, n - 1)
    return t[idx], x[idx]


def axis_limits(cur: tuple[float, float] | None, lo: float, hi: float, floor: float,
                grow: float = 0.25, shrink: float = 0.2) -> tuple[float, float]:
    """Axis limits for data in [lo, hi] that change rarely (hysteresis).

    The current limits ``cur`` are kept while they hold the data and the data span at least
    ``shrink`` of them; otherwise the new limits hold the data with ``grow`` of its span
    (at least ``floor``) free on each side.

    Parameters
    ----------
    cur : the current limits, or None
    lo, hi : the data range
    floor : the smallest span of the limits (data units)
    grow : free room on each side, as a fraction of the data span
    shrink : the limits are renewed when the data span less than this fraction of them

    Returns
    -------
    tuple of float
        ``cur`` unchanged, or the new limits.
    """
    if not (math.isfinite(lo) and math.isfinite(hi)):
        return cur if cur is not None else (-1.0, 1.0)
    span = max(hi - lo, 0.0)
    if cur is not None:
        a, b = cur
        if a <= lo and hi <= b and span >= shrink * (b - a) - floor:
            return cur
    pad = max(grow * span, 0.5 * max(floor - span, 0.0))
    return lo - pad, hi + pad


def nice_ceil(x: float) -> float:
    """The smallest of 1, 2, 5 x 10^k that is >= ``x`` (> 0)."""
    if not x > 0:
        return 1.0
    e = 10.0 ** math.floor(math.log10(x))
    for f in (1.0, 2.0, 5.0, 10.0):
        if f * e >= x * (1 - 1e-12):
            return f * e
    return 10.0 * e


def time_limits(cur: tuple[float, float] | None, t0: float, t1: float, min_span: float
                ) -> tuple[float, float]:
    """Time-axis limits for kept samples in [t0, t1] that change rarely.

    Kept while the newest sample ``t1`` is inside; else the axis starts at the oldest kept
    sample and its width is a 1-2-5 value at least 1.5 x the kept span (and
    ``min_span``), so it moves again only after a third of the kept span or more.

    Parameters
    ----------
    cur : the current limits, or None
    t0, t1 : the oldest and the newest kept sample time [s]
    min_span : the smallest width [s]

    Returns
    -------
    tuple of float
        ``cur`` unchanged, or the new limits.
    """
    if cur is not None and cur[0] <= t1 <= cur[1]:
        return cur
    w = nice_ceil(max(1.5 * (t1 - t0), min_span))
    return t0, t0 + w


class LiveView:
    """The live figure: tip and reference, voltage, a status line (see the module docstring).

    Parameters
    ----------
    mode : ``window`` (TkAgg) or a ``.png`` path (Agg)
    title : the figure title
    u_limit : the output limit [V]: drawn when the voltage comes within
        :data:`~piezoctl.logs.plots.LIMIT_NEAR` of it
    blit : redraw only the traces (True) or the whole figure (False) at every frame
    display_points : at most this many points per trace (None: all)
    t_span : the run's duration [s], when known: the time axis starts as [0, t_span]
        (no redraw of the static parts for the time axis during a run that fits)
    """

    def __init__(self, mode: str, title: str, u_limit: float = 80.0, *, blit: bool = True,
                 display_points: int | None = DISPLAY_POINTS,
                 t_span: float | None = None) -> None:
        import matplotlib

        self.file = Path(mode) if mode.endswith(".png") else None
        if self.file is None:
            try:
                matplotlib.use("TkAgg", force=True)
                import matplotlib.pyplot as plt  # noqa: F401 - fails without Tk
            except Exception:  # noqa: BLE001 - no GUI toolkit: the status line instead
                raise RuntimeError("no GUI backend") from None
        else:
            matplotlib.use("Agg", force=True)
        import matplotlib.pyplot as plt

        self.plt = plt
        self.display_points = display_points
        self.u_limit = u_limit
        dpi = WINDOW_DPI if self.file is None else FILE_DPI
        self.fig, (self.ay, self.au) = plt.subplots(2, 1, figsize=(8, 5.5), sharex=True, dpi=dpi)
        anim = dict(animated=blit)
        (self.lr,) = self.ay.plot([], [], "k-", lw=1, label="reference r", **anim)
        (self.ly,) = self.ay.plot([], [], "C0-", lw=1, label="tip y", **anim)
        (self.lu,) = self.au.plot([], [], "C1-", lw=1, label="u", **anim)
        self.lim_lines = [self.au.axhline(s * u_limit, color="0.35", ls="--", lw=0.9,
                                          visible=False, gid="u_limit") for s in (1, -1)]
        self.ay.set_ylabel("displacement [µm]")
        self.au.set_ylabel("voltage u [V]")
        self.au.set_xlabel("time [s]")
        # drawn over the traces (so animated with them when blitting)
        self.legend = self.ay.legend(loc="upper left", fontsize=8)
        self.legend.set_animated(blit)
        for a in (self.ay, self.au):
            a.grid(True, alpha=0.3)
            a.set_axisbelow(True)  # the grid under the traces, as in the blitted frame
        self.fig.suptitle(title, fontsize=10)
        self.status = self.fig.text(0.5, 0.925, "waiting for samples", ha="center", va="top",
                                    fontsize=9, family="monospace", **anim)
        self.fig.tight_layout(rect=(0, 0, 1, 0.92))
        self.lims: dict[str, tuple[float, float] | None] = {"t": None, "y": None, "u": None}
        if t_span is not None and t_span > 0:
            self.lims["t"] = (0.0, float(t_span))
            self.au.set_xlim(0.0, float(t_span))
        self.limit_shown = False
        self.blit = blit and bool(getattr(self.fig.canvas, "supports_blit", False))
        self.background: Any = None
        self.static_draws = 0
        self.frames = 0
        self.closed = False
        # no automatic redraw of a changed ("stale") figure: this view decides what is drawn
        self.fig.stale_callback = None
        if self.file is None:
            self.fig.canvas.mpl_connect("draw_event", self._on_draw)
            self.fig.canvas.mpl_connect("close_event", self._on_close)
            plt.show(block=False)
            self.fig.canvas.flush_events()

    # --- background --------------------------------------------------------------------
    def _on_draw(self, _event: Any = None) -> None:
        """After any full draw (ours, or the window resized): keep the new background."""
        if self.blit:
            self.background = self.fig.canvas.copy_from_bbox(self.fig.bbox)
            self.static_draws += 1

    def _on_close(self, _event: Any = None) -> None:
        self.closed = True

    def _full_draw(self) -> None:
        self.fig.canvas.draw()
        if self.file is not None:
            self._on_draw()  # Agg has no draw_event loop of its own to rely on

    # --- a frame -------------------------------------------------------------------------
    def _update_limits(self, t: np.ndarray, r: np.ndarray, y: np.ndarray, u: np.ndarray
                       ) -> bool:
        """New limits when the data need them; True when the background changed."""
        Ts = float(t[1] - t[0]) if t.size > 1 else 1e-4
        old = dict(self.lims)
        self.lims["t"] = time_limits(self.lims["t"], float(t[0]), float(t[-1]),
                                     max(MIN_TIME_SPAN, 100 * Ts))
        d = np.concatenate([r, y])
        self.lims["y"] = axis_limits(self.lims["y"], float(np.min(d)), float(np.max(d)),
                                     floor=1e-3)
        lo, hi = float(np.min(u)), float(np.max(u))
        near = max(hi, -lo) >= LIMIT_NEAR * self.u_limit
        if near:
            lo, hi = min(lo, -self.u_limit), max(hi, self.u_limit)
        self.lims["u"] = axis_limits(self.lims["u"], lo, hi, floor=0.2, grow=0.05 if near else 0.25)
        changed = self.lims != old or near != self.limit_shown
        if changed:
            self.limit_shown = near
            for ln in self.lim_lines:
                ln.set_visible(near)
            self.au.set_xlim(*self.lims["t"])
            self.ay.set_ylim(*self.lims["y"])
            self.au.set_ylim(*self.lims["u"])
        return changed

    def draw(self, pts: np.ndarray, status: str) -> None:
        """Draw one frame of the kept rows ``pts`` (columns t, r, y, u) with ``status``.

        Parameters
        ----------
        pts : the kept (t, r [m], y [m], u [V]) rows, oldest first
        status : the status line
        """
        self.status.set_text(status)
        if pts.shape[0]:
            t, r, y, u = pts[:, 0], pts[:, 1] * 1e6, pts[:, 2] * 1e6, pts[:, 3]
            m = self.display_points
            for line, x in ((self.lr, r), (self.ly, y), (self.lu, u)):
                line.set_data(*(minmax_decimate(t, x, m) if m else (t, x)))
            changed = self._update_limits(t, r, y, u)
        else:
            changed = False
        if not self.blit:
            self._full_draw()
        else:
            if changed or self.background is None:
                self._full_draw()  # the static parts, without the animated artists
            canvas = self.fig.canvas
            canvas.restore_region(self.background)
            for art in (self.lr, self.ly, self.lu, self.legend, self.status):
                self.fig.draw_artist(art)
            if self.file is None:
                canvas.blit(self.fig.bbox)
        if self.file is None:
            self.fig.canvas.flush_events()
        else:
            self._write_png()
        self.frames += 1

    def _write_png(self) -> None:
        """The Agg buffer into FILE.png (atomically: a temporary file, then rename)."""
        from PIL import Image

        assert self.file is not None
        canvas = self.fig.canvas
        w, h = canvas.get_width_height(physical=True)
        img = Image.frombuffer("RGBA", (w, h), canvas.buffer_rgba(), "raw", "RGBA", 0, 1)
        tmp = self.file.with_name(self.file.name + ".tmp.png")
        img.convert("RGB").save(tmp, format="PNG", compress_level=1)
        os.replace(tmp, self.file)

    def close(self) -> None:
        """Close the figure."""
        self.plt.close(self.fig)
