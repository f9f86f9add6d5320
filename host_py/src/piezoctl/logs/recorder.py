"""The run log: one CSV format for ``sim`` and ``run``, written incrementally.

Rows are flushed to the OS at least every ``flush_interval`` seconds of wall time, so a
crash (even ``kill -9``) loses at most that much; ``os.fsync`` is left to ``close``.
"""

from __future__ import annotations

import csv
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

#: Columns of log.csv, SI units: s, m, m, V, ..., states [m, m/s, C, A] (the state the
#: controller used: true in ``sim`` without an observer, estimated otherwise), force [N]
#: (NaN when unknown, i.e. on a bench), status word, then loop timing: ``t_wall`` [s since
#: start] and ``latency`` [s from measurement to command].
COLUMNS = (
    "t", "r", "y", "u", "u_unsat", "q", "qdot", "Q", "Qdot",
    "s", "z", "fhat", "F_m", "status", "t_wall", "latency",
)


class Recorder:
    """Append rows of :data:`COLUMNS`; keeps them in memory as well for metrics.

    Parameters
    ----------
    path : str or Path
        The CSV file (created).
    columns : sequence of str, optional
        Its columns.
    flush_interval : float, optional
        Rows are flushed to the OS at least this often [s of wall time].
    """

    def __init__(self, path: str | Path, columns: Sequence[str] = COLUMNS,
                 flush_interval: float = 0.1) -> None:
        self.path = Path(path)
        self.columns = tuple(columns)
        self._f = open(self.path, "w", newline="")
        self._w = csv.writer(self._f)
        self._w.writerow(self.columns)
        self._f.flush()
        self._pending: list[Sequence[float]] = []
        self._rows: list[Sequence[float]] = []
        self._blocks: list[np.ndarray] = []  # append_block's rows (kept apart: no per-row lists)
        self._interval = flush_interval
        self._last = time.monotonic()

    def append(self, row: Sequence[float]) -> None:
        """Record one row (flushed to the file at least every flush interval)."""
        self._pending.append(row)
        now = time.monotonic()
        if now - self._last >= self._interval:
            self.flush(now)

    def append_block(self, block: np.ndarray, int_columns: Sequence[str] = ("status",)) -> None:
        """Append many rows at once (the C loop's record, one chunk at a time).

        Parameters
        ----------
        block : ndarray, shape (m, len(columns))
            Rows in column order; ``int_columns`` are written as integers, the rest as
            ``repr(float)``, exactly as :meth:`append` writes them.
        int_columns : sequence of str
            Columns holding integers.
        """
        block = np.asarray(block, dtype=float)
        if block.ndim != 2 or block.shape[1] != len(self.columns):
            raise ValueError(f"block: need shape (m, {len(self.columns)}), got {block.shape}")
        self.flush()
        cols = []
        for i, c in enumerate(self.columns):
            col = block[:, i]
            cols.append(list(map(str, col.astype(np.int64).tolist())) if c in int_columns
                        else list(map(repr, col.tolist())))
        if block.shape[0]:
            self._f.write("\r\n".join(map(",".join, zip(*cols, strict=True))) + "\r\n")
        self._blocks.append(block)
        self._f.flush()
        self._last = time.monotonic()

    def flush(self, now: float | None = None) -> None:
        """Write the buffered rows to the file."""
        if self._pending:
            self._w.writerows([_fmt(r) for r in self._pending])
            self._rows.extend(self._pending)
            self._pending = []
        self._f.flush()
        self._last = time.monotonic() if now is None else now

    def close(self) -> None:
        """Flush and close the file."""
        if not self._f.closed:
            self.flush()
            self._f.close()

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def array(self) -> dict[str, np.ndarray]:
        """Everything recorded so far, by column."""
        data = np.array(self._rows + self._pending, dtype=float).reshape(-1, len(self.columns))
        if self._blocks:
            if len(data):
                raise RuntimeError("array(): rows from append and append_block are not ordered")
            data = np.vstack(self._blocks)
        return {c: data[:, i] for i, c in enumerate(self.columns)}


def _fmt(row: Sequence[float]) -> list[str]:
    return [repr(float(v)) if not isinstance(v, int) else str(v) for v in row]


def read_log(path: str | Path) -> dict[str, np.ndarray]:
    """Read a log.csv back, tolerating a torn last line from a crash."""
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    header, body = rows[0], rows[1:]
    if body and len(body[-1]) != len(header):
        body = body[:-1]
    data = np.array(body, dtype=float).reshape(-1, len(header))
    return {c: data[:, i] for i, c in enumerate(header)}
