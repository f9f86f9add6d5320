"""The viewers' stream: the loop's flushed blocks of log rows, decimated with min/max.

The loop side is :meth:`ScopeFeed.push`, the ``live`` hook of
:class:`~piezoctl.logs.logfiles.LogOptions` (called by the recorder with each flushed
block of full rows, every 50 ms of wall time). It only counts the rows and appends the
block to a bounded deque: no decimation, no JSON, no lock held by anyone else, so the
loop never waits on the server. The server side (:meth:`ScopeFeed.pump`, 20 times a second
in the server's event loop) takes the blocks and turns each into a *frame*: per bin of
rows the smallest and the largest value of every signal, in the order they happened, so a
one-sample spike of any signal stays in the frame.

Signals of a frame (SI units): ``t`` [s], ``r`` reference [m], ``y`` tip [m], ``e`` error
r - y [m], ``u`` command [V], ``Q`` charge [C], ``Qdot`` current dQ/dt [A], ``status``
(the controller status word, OR over the bin); and per frame ``samples`` (rows recorded
so far) and ``missed`` (samples of the run up to the newest row without a row: the
definition of :func:`piezoctl.logs.verdict.sample_loss`).
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from typing import Any

import numpy as np

from piezoctl.logs.recorder import COLUMNS

__all__ = ["BINS", "SIGNALS", "ScopeFeed", "decimate"]

#: A frame has at most this many bins (two points each).
BINS = 64
#: The signals of a frame and their log column (``e`` is r - y).
SIGNALS: dict[str, int | None] = {"r": COLUMNS.index("r"), "y": COLUMNS.index("y"),
                                  "e": None, "u": COLUMNS.index("u"),
                                  "Q": COLUMNS.index("Q"), "Qdot": COLUMNS.index("Qdot")}
_T, _STATUS = COLUMNS.index("t"), COLUMNS.index("status")


def _clean(a: np.ndarray) -> list[float | None]:
    """A JSON-safe list: NaN and infinities become None (JSON has no NaN)."""
    out = a.astype(float).tolist()
    if not np.isfinite(a).all():
        out = [v if math.isfinite(v) else None for v in out]
    return out


def decimate(block: np.ndarray, bins: int = BINS) -> dict[str, list]:
    """The min/max frame of a block of log rows (see the module docstring).

    Parameters
    ----------
    block : ndarray, shape (n, len(COLUMNS))
        Full log rows, in :data:`~piezoctl.logs.recorder.COLUMNS` order.
    bins : int, optional
        At most this many bins; a block of at most ``2 * bins`` rows is sent whole.

    Returns
    -------
    dict
        ``t`` and every signal of :data:`SIGNALS`, and ``status``, as lists of equal
        length (at most ``2 * bins``).
    """
    n = block.shape[0]
    cols = {k: (block[:, c] if c is not None else block[:, SIGNALS["r"]] - block[:, SIGNALS["y"]])
            for k, c in SIGNALS.items()}
    t = block[:, _T]
    status = block[:, _STATUS]
    status = np.where(np.isfinite(status), status, 0).astype(np.int64)
    if n <= 2 * bins:
        out: dict[str, list] = {"t": _clean(t)}
        out.update({k: _clean(v) for k, v in cols.items()})
        out["status"] = status.tolist()
        return out
    b = -(-n // bins)  # rows per bin; the last bin is padded with its last row
    nb = -(-n // b)
    idx = np.minimum(np.arange(nb * b).reshape(nb, b), n - 1)
    first, last = idx[:, 0], np.minimum(idx[:, 0] + b - 1, n - 1)
    tt = np.empty(2 * nb)
    tt[0::2], tt[1::2] = t[first], t[last]
    out = {"t": _clean(tt)}
    for k, v in cols.items():
        w = v[idx]
        # a NaN column (not logged) stays NaN; a NaN in one bin does not hide the others
        wf = np.where(np.isfinite(w), w, np.nan)
        allnan = ~np.isfinite(wf).any(axis=1)
        wf[allnan] = 0.0
        lo_i, hi_i = np.nanargmin(wf, axis=1), np.nanargmax(wf, axis=1)
        rows = np.arange(nb)
        lo, hi = wf[rows, lo_i], wf[rows, hi_i]
        lo[allnan] = hi[allnan] = np.nan
        early = lo_i <= hi_i
        pts = np.empty(2 * nb)
        pts[0::2] = np.where(early, lo, hi)
        pts[1::2] = np.where(early, hi, lo)
        out[k] = _clean(pts)
    st = np.bitwise_or.reduce(status[idx], axis=1)
    out["status"] = np.repeat(st, 2).tolist()
    return out


class ScopeFeed:
    """The loop's blocks to the viewers (see the module docstring).

    Parameters
    ----------
    Ts : float
        Control period [s] (for the missed-sample count).
    backlog : int, optional
        Blocks kept for the server when it is behind (older ones leave the view, never
        the record).
    """

    def __init__(self, Ts: float, backlog: int = 400) -> None:
        self.Ts = Ts
        self._blocks: deque[tuple[float, np.ndarray]] = deque(maxlen=backlog)
        self.rows = 0
        self.t_last = math.nan
        self.pushed = 0
        self.saturated = 0
        self.taken = 0
        self.longest_gap = 0
        self._t_prev = math.nan
        self._sat_bit = 0
        self._lock = threading.Lock()  # pump vs reset only: push never takes it
        #: called (loop thread) after a block is queued: wakes the server's pump; it must
        #: not block (the server sets ``loop.call_soon_threadsafe(event.set)``)
        self.on_push: Any = None
        try:
            from piezoctl.laws.controller import STATUS_BITS

            self._sat_bit = STATUS_BITS["STATUS_SATURATED"]
        except (ImportError, KeyError):  # pragma: no cover - the binding is always built
            pass

    def push(self, block: np.ndarray) -> None:
        """The recorder's live hook (loop thread): count and queue; never blocks.

        Parameters
        ----------
        block : ndarray
            Rows x :data:`~piezoctl.logs.recorder.COLUMNS`.
        """
        if block.size == 0:
            return
        self.rows += block.shape[0]
        self.t_last = float(block[-1, _T])
        # deque.append is atomic; maxlen drops the oldest (from the view, not the record)
        self._blocks.append((time.time(), block))
        self.pushed += 1
        wake = self.on_push
        if wake is not None:
            try:
                wake()
            except RuntimeError:  # the server's event loop is closed: nobody to wake
                self.on_push = None

    @property
    def missed(self) -> int:
        """Samples of the run up to the newest row that have no row."""
        if self.rows == 0 or not math.isfinite(self.t_last):
            return 0
        return max(0, int(round(self.t_last / self.Ts)) + 1 - self.rows)

    def pump(self) -> list[dict[str, Any]]:
        """Server side: the frames of the blocks queued since the last call.

        Returns
        -------
        list of dict
            One frame per block (:func:`decimate` plus ``samples`` and ``missed``).
        """
        frames = []
        with self._lock:
            while True:
                try:
                    flushed, block = self._blocks.popleft()
                except IndexError:
                    break
                self.taken += 1
                t = block[:, _T]
                steps = np.diff(np.concatenate(([self._t_prev], t)) / self.Ts)
                steps = steps[np.isfinite(steps)]
                if steps.size:
                    self.longest_gap = max(self.longest_gap, int(round(steps.max())) - 1)
                self._t_prev = float(t[-1])
                f: dict[str, Any] = decimate(block)
                f["flushed_at"] = flushed  # epoch [s] the recorder handed the block over
                if self._sat_bit:
                    st = block[:, _STATUS]
                    st = np.where(np.isfinite(st), st, 0).astype(np.int64)
                    self.saturated += int(np.count_nonzero(st & self._sat_bit))
                frames.append(f)
        if frames:
            frames[-1]["samples"] = self.rows
            frames[-1]["missed"] = self.missed
        return frames

    def reset(self, Ts: float) -> None:
        """A new run: forget the old one's counts and blocks.

        Parameters
        ----------
        Ts : float
            The new run's control period [s].
        """
        with self._lock:
            self._blocks.clear()
            self.Ts, self.rows, self.t_last = Ts, 0, math.nan
            self.pushed = self.taken = self.saturated = self.longest_gap = 0
            self._t_prev = math.nan
