"""``--live``: a view of a running experiment that never slows the loop.

The loop side (:class:`LiveFeed`) is called by the recorder with each flushed block of
rows (every 50 ms of wall time): it keeps only t, r, y, u (thinned to at most
:data:`MAX_POINTS` rows per message), counts samples and deadline misses (cumulative; the one definition,
:func:`piezoctl.logs.verdict.deadline_misses`: none in lockstep),
and hands that to a ``multiprocessing`` queue with ``put_nowait`` -- when the viewer is
behind, the points wait and go with the next block; the loop never waits. The viewer
is its own process, at a lower scheduling priority (``nice`` +10) than the loop:

* ``window``: a matplotlib window (tip and reference, voltage), redrawn at up to 20 Hz;
* ``status``: one terminal status line on stderr (loop rate, deadline misses, latest
  error), rewritten at up to 10 Hz -- what ``--live`` does when there is no display;
* ``FILE.png``: the window's figure rendered with Agg into FILE.png at every update (no
  display needed), at up to 20 Hz.

A frame redraws only the traces (blitting, axis limits with hysteresis, at most
:data:`~piezoctl.logs.live_view.DISPLAY_POINTS` points per trace: :mod:`piezoctl.logs.live_view`).
At the end the window and FILE.png modes write their statistics (frames drawn, of them
full redraws, samples, the last sample time seen, the update rate achieved) as JSON to
``stats`` (FILE.png: ``FILE.png.json``; ``sim`` / ``run``: ``live.json`` in the output
directory for the window) and, unless quiet, one summary line to stderr.
"""

from __future__ import annotations

import json
import math
import os
import queue
import signal
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from piezoctl.logs.verdict import deadline_misses

#: At most this many (t, r, y, u) rows go to the viewer per block.
MAX_POINTS = 400
#: The viewer keeps this many points per trace (drawn decimated).
KEEP_POINTS = 50_000
#: Frames are drawn about this often at most [s] (20 Hz; the gap may be 0.8 of it).
FRAME_PERIOD = 0.05


def has_display() -> bool:
    """Whether a window can be opened (X11 or Wayland)."""
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def resolve_mode(spec: str | None) -> str:
    """``--live`` / ``--live=auto`` -> ``window`` with a display else ``status``;
    ``status``, ``window`` or a ``.png`` path as given."""
    if spec in (None, "", "auto"):
        return "window" if has_display() else "status"
    if spec in ("status", "window") or spec.endswith(".png"):
        return spec
    raise ValueError(f"--live: {spec!r} is not auto, window, status or FILE.png")


class LiveFeed:
    """The loop's end of the live view (see the module docstring).

    Parameters
    ----------
    mode : ``window``, ``status`` or a ``.png`` path (:func:`resolve_mode`)
    Ts : control period [s] (a deadline miss: latency > Ts in real time)
    title : window title
    u_limit : output limit [V] (drawn when the voltage comes near it)
    ready_timeout : how long to wait, before the run, for the viewer to be ready [s]
    stats : where the window mode writes its statistics (JSON; FILE.png: FILE.png.json)
    quiet : no summary line on stderr at the end
    duration : the run's duration [s], when known (the time axis is laid out for it)
    clock : ``realtime`` (deadlines: :func:`piezoctl.logs.verdict.deadline_misses`) or anything
        else (lockstep, sim: no deadlines, 0 misses)
    """

    def __init__(self, mode: str, Ts: float, title: str = "", u_limit: float = 80.0,
                 ready_timeout: float = 20.0, stats: str | Path | None = None,
                 quiet: bool = False, duration: float | None = None,
                 clock: str = "lockstep") -> None:
        import multiprocessing as mp

        ctx = mp.get_context("spawn")  # no fork of a process with threads and open links
        self.mode, self.Ts, self.clock = mode, Ts, clock
        self._q: Any = ctx.Queue(maxsize=16)
        ready = ctx.Event()
        self._proc = ctx.Process(target=viewer_main,
                                 args=(self._q, mode, Ts, title, u_limit, ready,
                                       None if stats is None else str(stats), quiet,
                                       duration),
                                 name="piezoctl-live", daemon=True)
        self._proc.start()
        # before the loop starts (never during it): let the viewer import and open its figure
        self.ready = ready.wait(ready_timeout)
        self.sent = self.deferred = 0
        self.samples = self.misses = 0
        self._pending: list[np.ndarray] = []
        self._deferred: tuple | None = None
        self._tw0 = math.nan

    def __call__(self, block: np.ndarray) -> None:
        """Hand a block of full log rows to the viewer; never blocks. When the viewer is
        behind, the points wait here and go with the next block (thinned to at most
        :data:`MAX_POINTS` per message); the sample and miss counts are cumulative, so
        nothing is lost from them."""
        if block.size == 0:
            return
        n = block.shape[0]
        self.samples += n
        self.misses += deadline_misses(block[:, 15], self.Ts, self.clock)
        if math.isnan(self._tw0):
            self._tw0 = float(block[0, 14])
        self._pending.append(_thin(block[:, :4], MAX_POINTS))
        pts = _thin(np.vstack(self._pending), MAX_POINTS)
        msg = (pts, self.samples, self.misses, self._tw0, float(block[-1, 14]))
        try:
            self._q.put_nowait(msg)
            self.sent += 1
            self._pending, self._deferred = [], None
        except queue.Full:
            self.deferred += 1
            self._pending, self._deferred = [pts], msg

    def close(self, timeout: float = 10.0) -> None:
        """Hand over what is still waiting, tell the viewer the run ended and wait (at most
        ``timeout``) for it to draw the last frame; a viewer that does not finish is
        terminated. Called after the loop."""
        try:
            if self._deferred is not None:
                self._q.put(self._deferred, timeout=timeout)
                self.sent += 1
                self._pending, self._deferred = [], None
            self._q.put(None, timeout=timeout)
        except queue.Full:
            pass
        self._proc.join(timeout)
        if self._proc.is_alive():
            self._proc.terminate()
            self._proc.join(1.0)
        self._q.close()


def _thin(rows: np.ndarray, m: int) -> np.ndarray:
    """At most ``m`` of the (t, r, y, u) ``rows``, always with the first and the last: the
    rows are split into ``m // 4`` bins and each bin gives the rows of its smallest and
    largest tip y and voltage u, so a one-sample spike of either is kept."""
    n = rows.shape[0]
    if n <= m:
        return np.ascontiguousarray(rows)
    nb = max(1, (m - 2) // 4)
    k = -(-n // nb)  # rows per bin (the last bin may be short: padded with its last row)
    pad = nb * k - n
    idx = np.arange(nb * k).reshape(nb, k)
    idx = np.minimum(idx, n - 1) if pad else idx
    base = idx[:, 0]
    pick = [0, n - 1]
    for col in (2, 3):
        x = rows[idx, col]
        pick += [base + np.argmin(x, axis=1), base + np.argmax(x, axis=1)]
    sel = np.unique(np.concatenate([np.atleast_1d(p) for p in pick]))
    return np.ascontiguousarray(rows[np.minimum(sel, n - 1)])


def viewer_main(q: Any, mode: str, Ts: float, title: str, u_limit: float,
                ready: Any = None, stats: str | None = None, quiet: bool = False,
                duration: float | None = None) -> None:
    """The viewer process: read blocks from ``q`` until None, draw or print the status.

    Parameters
    ----------
    q : the queue fed by :class:`LiveFeed` (None: the run ended)
    mode : ``window``, ``status`` or a ``.png`` path
    Ts : control period [s]
    title : figure title
    u_limit : output limit [V]
    ready : event set once the figure is open
    stats : JSON statistics path of the window mode (FILE.png: FILE.png.json)
    quiet : no summary line on stderr
    duration : the run's duration [s], when known
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the loop's (ramp to 0 V)
    try:
        os.nice(10)  # the loop has the CPU first; the view takes what is left
    except OSError:
        pass
    view = None
    if mode != "status":
        try:
            from piezoctl.logs.live_view import LiveView

            view = LiveView(mode, title, u_limit, t_span=duration)
        except Exception:  # noqa: BLE001 - no GUI: the status line instead
            mode = "status"
    if ready is not None:
        ready.set()
    period = FRAME_PERIOD if view is not None else 0.1
    pts = np.zeros((0, 4))
    samples = misses = frames = 0
    rate = math.nan
    draw_cpu = 0.0  # CPU time spent drawing [s]
    t_first_draw = t_last_draw = 0.0
    dirty = False
    tty = sys.stderr.isatty()
    done = False
    while not done:
        msgs: list[Any] = []
        try:
            msgs.append(q.get(timeout=period))
            while msgs[-1] is not None:  # take everything waiting: draw once for all of it
                msgs.append(q.get_nowait())
        except queue.Empty:
            pass
        blocks = [pts]
        for msg in msgs:
            if msg is None:
                done = True
                continue
            block, samples, misses, tw0, tw1 = msg
            blocks.append(block)
            if samples > 1 and tw1 > tw0:
                rate = (samples - 1) / (tw1 - tw0)
            dirty = True
        if len(blocks) > 1:
            pts = np.vstack(blocks)[-KEEP_POINTS:]
        now = time.monotonic()
        # a frame when something new came and at least 0.8 period after the last one: the
        # recorder's 50 ms blocks arrive with jitter, and a strict 50 ms gap would skip
        # every block that comes a little early (13 Hz instead of 20 Hz, measured)
        if not dirty or (now - t_last_draw < 0.8 * period and not done):
            if view is not None and view.file is None and not view.closed:
                view.fig.canvas.flush_events()  # keep the window responsive
            continue
        err = (pts[-1, 1] - pts[-1, 2]) * 1e6 if pts.size else math.nan
        status = (f"t {pts[-1, 0]:.2f} s · loop {rate:,.0f} Hz · deadline misses {misses} · "
                  f"error {err:+.4f} µm" if pts.size else "waiting for samples")
        if view is not None and not view.closed:
            c0 = time.process_time()
            try:
                view.draw(pts, status)
            except Exception:  # noqa: BLE001 - the window went away: keep draining the queue
                view.closed = True
            draw_cpu += time.process_time() - c0
        elif view is None:
            sys.stderr.write(("\r" if tty else "") + "live: " + status + ("" if tty else "\n"))
            sys.stderr.flush()
        frames += 1
        if frames == 1:
            t_first_draw = now
        t_last_draw = now
        dirty = False
    if view is None and tty:
        sys.stderr.write("\n")
    if view is not None:
        _finish(view, stats, quiet, frames, t_last_draw - t_first_draw, samples, misses, pts,
                draw_cpu)


def _finish(view: Any, stats: str | None, quiet: bool, frames: int, span: float,
            samples: int, misses: int, pts: np.ndarray, draw_cpu: float) -> None:
    """Write the window / FILE.png statistics and the summary line; close the figure.

    ``update_rate_hz`` is what the viewer achieved; ``draw_cpu_ms`` the CPU time a frame
    took, so ``1000 / draw_cpu_ms`` is the rate a viewer with a whole core would reach (on
    a loaded machine the viewer, at nice +10, gets a small share of one)."""
    info = {"mode": "file" if view.file is not None else "window",
            "frames": frames, "frames_drawn": view.frames, "full_redraws": view.static_draws,
            "blit": view.blit, "samples": samples, "deadline_misses": misses,
            "last_t": float(pts[-1, 0]) if pts.size else None,
            "update_rate_hz": (frames - 1) / span if frames > 1 and span > 0 else None,
            "draw_cpu_ms": 1e3 * draw_cpu / view.frames if view.frames else None,
            "viewer_cpu_s": time.process_time(),
            "window_closed": bool(view.closed)}
    path = str(view.file) + ".json" if view.file is not None else stats
    if path:
        try:
            Path(path).write_text(json.dumps(info, indent=2) + "\n")
        except OSError as exc:  # e.g. a run that stopped before its directory was made
            sys.stderr.write(f"live: cannot write {path}: {exc}\n")
    if not quiet:
        hz = info["update_rate_hz"]
        sys.stderr.write(f"live: {info['mode']}: {frames} frames"
                         f"{f' at {hz:.1f} Hz' if hz else ''} ({view.static_draws} full "
                         f"redraws, {info['draw_cpu_ms'] or 0:.0f} ms CPU a frame), last "
                         f"sample t {info['last_t']} s of {samples} samples\n")
    view.close()
