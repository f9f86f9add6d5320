"""``--live``: a view of a running experiment that never slows the loop.

The loop side (:class:`LiveFeed`) is called by the recorder with each flushed block of
rows (every 50 ms of wall time): it keeps only t, r, y, u (thinned to at most
:data:`MAX_POINTS` rows per message), counts samples and deadline misses (cumulative),
and hands that to a ``multiprocessing`` queue with ``put_nowait`` -- when the viewer is
behind, the points wait and go with the next block; the loop never waits. The viewer
is its own process:

It runs at a lower scheduling priority (``nice`` +10) than the loop.

* ``window``: a matplotlib window (tip and reference, voltage), redrawn at up to 20 Hz;
* ``status``: one terminal status line on stderr (loop rate, deadline misses, latest
  error), rewritten at up to 10 Hz -- what ``--live`` does when there is no display;
* ``FILE.png``: the window's figure rendered with Agg into FILE.png at every update (no
  display needed); ``FILE.png.json`` then says how many frames were drawn, the last
  sample time seen and the update rate achieved.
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

#: At most this many (t, r, y, u) rows go to the viewer per block.
MAX_POINTS = 400
#: The viewer keeps this many points per trace.
KEEP_POINTS = 20_000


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
    Ts : control period [s] (a deadline miss: latency > Ts)
    title : window title
    u_limit : output limit [V] (drawn when the voltage comes near it)
    ready_timeout : how long to wait, before the run, for the viewer to be ready [s]
    """

    def __init__(self, mode: str, Ts: float, title: str = "", u_limit: float = 80.0,
                 ready_timeout: float = 20.0) -> None:
        import multiprocessing as mp

        ctx = mp.get_context("spawn")  # no fork of a process with threads and open links
        self.mode, self.Ts = mode, Ts
        self._q: Any = ctx.Queue(maxsize=16)
        ready = ctx.Event()
        self._proc = ctx.Process(target=viewer_main,
                                 args=(self._q, mode, Ts, title, u_limit, ready),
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
        self.misses += int(np.count_nonzero(block[:, 15] > self.Ts))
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
    """At most ``m`` of ``rows``, evenly spaced, always with the last one."""
    n = rows.shape[0]
    if n <= m:
        return np.ascontiguousarray(rows)
    idx = np.unique(np.append(np.linspace(0, n - 1, m - 1).astype(int), n - 1))
    return np.ascontiguousarray(rows[idx])


class _View:
    """The figure of the window and FILE.png modes."""

    def __init__(self, mode: str, title: str, u_limit: float) -> None:
        import matplotlib

        self.file = Path(mode) if mode.endswith(".png") else None
        if self.file is None:
            try:
                matplotlib.use("TkAgg")
                import matplotlib.pyplot as plt

                plt.ion()
            except Exception:  # noqa: BLE001 - no GUI toolkit: the status line instead
                raise RuntimeError("no GUI backend") from None
        else:
            matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        self.plt = plt
        self.fig, (self.ay, self.au) = plt.subplots(2, 1, figsize=(8, 5.5), sharex=True)
        (self.lr,) = self.ay.plot([], [], "k-", lw=1, label="reference r")
        (self.ly,) = self.ay.plot([], [], "C0-", lw=1, label="tip y")
        (self.lu,) = self.au.plot([], [], "C1-", lw=1, label="u")
        self.ay.set_ylabel("displacement [µm]")
        self.au.set_ylabel("voltage u [V]")
        self.au.set_xlabel("time [s]")
        self.ay.legend(loc="upper right", fontsize=8)
        for a in (self.ay, self.au):
            a.grid(True, alpha=0.3)
        self.u_limit = u_limit
        self.title = title
        self.fig.suptitle(title)
        self.fig.tight_layout()
        if self.file is None:
            plt.show(block=False)

    def draw(self, pts: np.ndarray, status: str) -> None:
        t, r, y, u = pts[:, 0], pts[:, 1] * 1e6, pts[:, 2] * 1e6, pts[:, 3]
        self.lr.set_data(t, r)
        self.ly.set_data(t, y)
        self.lu.set_data(t, u)
        for a in (self.ay, self.au):
            a.relim()
            a.autoscale_view()
        peak = float(np.max(np.abs(u))) if u.size else 0.0
        if peak >= 0.5 * self.u_limit:
            self.au.set_ylim(min(-self.u_limit, np.min(u)) * 1.05, max(self.u_limit, np.max(u)) * 1.05)
        self.fig.suptitle(f"{self.title}\n{status}", fontsize=10)
        if self.file is not None:
            tmp = self.file.with_name(self.file.name + ".tmp.png")
            self.fig.savefig(tmp, dpi=60)
            os.replace(tmp, self.file)
        else:
            self.fig.canvas.draw_idle()
            self.fig.canvas.flush_events()


def viewer_main(q: Any, mode: str, Ts: float, title: str, u_limit: float,
                ready: Any = None) -> None:
    """The viewer process: read blocks from ``q`` until None, draw or print the status."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the loop's (ramp to 0 V)
    try:
        os.nice(10)  # the loop has the CPU first; the view takes what is left
    except OSError:
        pass
    view = None
    if mode != "status":
        try:
            view = _View(mode, title, u_limit)
        except Exception:  # noqa: BLE001
            mode = "status"
    if ready is not None:
        ready.set()
    period = 0.05 if view is not None and view.file is None else 0.1
    pts = np.zeros((0, 4))
    samples = misses = frames = 0
    rate = math.nan
    t_first_draw = t_last_draw = 0.0
    dirty = False
    last_line = 0.0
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
        for msg in msgs:
            if msg is None:
                done = True
                continue
            block, samples, misses, tw0, tw1 = msg
            pts = np.vstack([pts, block])[-KEEP_POINTS:]
            if samples > 1 and tw1 > tw0:
                rate = (samples - 1) / (tw1 - tw0)
            dirty = True
        now = time.monotonic()
        if not dirty or (now - t_last_draw < period and not done):
            continue
        err = (pts[-1, 1] - pts[-1, 2]) * 1e6 if pts.size else math.nan
        status = (f"t {pts[-1, 0]:.2f} s · loop {rate:,.0f} Hz · deadline misses {misses} · "
                  f"error {err:+.4f} µm" if pts.size else "waiting for samples")
        if view is not None:
            view.draw(pts, status)
        elif now - last_line >= 0.1 or done:
            sys.stderr.write(("\r" if tty else "") + "live: " + status + ("" if tty else "\n"))
            sys.stderr.flush()
            last_line = now
        frames += 1
        if frames == 1:
            t_first_draw = now
        t_last_draw = now
        dirty = False
    if view is None and tty:
        sys.stderr.write("\n")
    if view is not None and view.file is not None:
        span = t_last_draw - t_first_draw
        info = {"frames": frames, "samples": samples, "deadline_misses": misses,
                "last_t": float(pts[-1, 0]) if pts.size else None,
                "update_rate_hz": (frames - 1) / span if frames > 1 and span > 0 else None}
        Path(str(view.file) + ".json").write_text(json.dumps(info, indent=2) + "\n")
