"""Excitation waveforms for identification: chirp, Schroeder multisine, PRBS, triangles of
growing amplitude and a CSV waveform.

One :class:`Waveform` serves as a tip reference (``[reference] kind = "chirp"``, metres) and
as the open-loop voltage drive of the ``open_loop`` controller (``[controller.drive]``,
volts).  It is a pure function of time, so the C batch engine (which receives
``ref(k*Ts)`` as an array) and the Python loop see the same sequence.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from piezoctl_core.config import ConfigError, Table

__all__ = ["WAVE_KINDS", "WAVE_FIELDS", "Waveform"]

#: The excitation kinds and the fields each accepts.
WAVE_FIELDS: dict[str, list[str]] = {
    "chirp": ["kind", "amplitude", "offset", "t0", "f0", "f1", "sweep_time", "sweep"],
    "multisine": ["kind", "amplitude", "offset", "t0", "f_min", "f_max", "period"],
    "prbs": ["kind", "amplitude", "offset", "t0", "clock_hz", "order", "seed"],
    "triangle": ["kind", "amplitude", "offset", "t0", "frequency", "levels"],
    "csv": ["kind", "file", "offset", "t0"],
}
WAVE_KINDS = tuple(WAVE_FIELDS)
#: Largest number of harmonics of a multisine, and LFSR orders of a PRBS.
MULTISINE_MAX = 5000
PRBS_ORDERS = range(2, 21)


def _schroeder(n: int) -> np.ndarray:
    """Schroeder phases -pi k (k - 1) / n of n harmonics (low crest factor)."""
    k = np.arange(1, n + 1)
    return -np.pi * k * (k - 1) / n


def _msequence(order: int, seed: int) -> np.ndarray:
    """±1 maximum-length sequence of a Fibonacci LFSR (x^order + x^tap + 1)."""
    taps = {2: 1, 3: 2, 4: 3, 5: 3, 6: 5, 7: 6, 8: 4, 9: 5, 10: 7, 11: 9, 12: 6, 13: 4,
            14: 5, 15: 14, 16: 5, 17: 14, 18: 11, 19: 6, 20: 17}
    if order in (8, 12, 13, 14, 16, 19):  # need 4 taps: use known primitive polynomials
        poly = {8: (8, 6, 5, 4), 12: (12, 11, 10, 4), 13: (13, 12, 11, 8),
                14: (14, 13, 12, 2), 16: (16, 15, 13, 4), 19: (19, 18, 17, 14)}[order]
    else:
        poly = (order, taps[order])
    state = (seed % ((1 << order) - 1)) + 1
    n = (1 << order) - 1
    out = np.empty(n)
    for i in range(n):
        out[i] = 1.0 if state & 1 else -1.0
        bit = 0
        for p in poly:
            bit ^= (state >> (order - p)) & 1
        state = (state >> 1) | (bit << (order - 1))
    return out


@dataclass(frozen=True, eq=False)
class Waveform:
    """An excitation w(t): ``offset`` before ``t0``, then ``offset + shape(t - t0)``.

    ``chirp``: ``amplitude sin(phase)``, frequency from ``f0`` to ``f1`` over
    ``sweep_time`` (``sweep`` = "linear" or "log"), repeated.
    ``multisine``: all harmonics ``k / period`` in [``f_min``, ``f_max``] with Schroeder
    phases, scaled so that its peak is ``amplitude``; periodic in ``period``.
    ``prbs``: ±``amplitude`` maximum-length sequence of ``order`` bits at ``clock_hz``.
    ``triangle``: triangles at ``frequency`` whose peak grows by ``amplitude / levels``
    every period up to ``amplitude`` (then stays), starting at 0 upwards.
    ``csv``: the file's ``(time, value)`` rows, linearly interpolated at t - t0 (the last
    value held after the end).
    """

    kind: str
    amplitude: float = 0.0
    offset: float = 0.0
    t0: float = 0.0
    f0: float = 1.0
    f1: float = 100.0
    sweep_time: float = 1.0
    sweep: str = "linear"
    period: float = 1.0
    clock_hz: float = 100.0
    levels: int = 1
    frequency: float = 1.0
    samples: tuple[np.ndarray, ...] = ()

    @property
    def max_frequency(self) -> float:
        """Highest frequency the waveform is meant to carry [Hz] (for a Nyquist check)."""
        return {"chirp": max(self.f0, self.f1), "multisine": self.f1,
                "prbs": self.clock_hz / 2, "triangle": self.frequency}.get(self.kind, 0.0)

    def __call__(self, t: float) -> float:
        if t < self.t0:
            return self.offset
        tau = t - self.t0
        a = self.amplitude
        if self.kind == "chirp":
            tau %= self.sweep_time
            T, f0, f1 = self.sweep_time, self.f0, self.f1
            if self.sweep == "log" and f1 != f0:
                lr = math.log(f1 / f0)
                ph = 2 * math.pi * f0 * T / lr * math.expm1(tau * lr / T)
            else:
                ph = 2 * math.pi * (f0 * tau + 0.5 * (f1 - f0) * tau * tau / T)
            return self.offset + a * math.sin(ph)
        if self.kind == "multisine":
            harm, phases, scale = self.samples
            tau %= self.period
            return self.offset + a * scale * float(
                np.cos(2 * np.pi * harm * (tau / self.period) + phases).sum())
        if self.kind == "prbs":
            seq = self.samples[0]
            return self.offset + a * float(seq[int(tau * self.clock_hz) % seq.size])
        if self.kind == "triangle":
            cycles = tau * self.frequency
            j = int(cycles)
            p = cycles - j
            peak = a * min(j + 1, self.levels) / self.levels
            tri = 4 * p if p < 0.25 else (2 - 4 * p if p < 0.75 else 4 * p - 4)
            return self.offset + peak * tri
        ts, vs = self.samples
        return self.offset + float(np.interp(tau, ts, vs))

    def peak(self) -> float:
        """Largest |w(t)| the waveform can reach."""
        if self.kind == "csv":
            return abs(self.offset) + float(np.max(np.abs(self.samples[1])))
        return abs(self.offset) + abs(self.amplitude)

    @classmethod
    def from_table(cls, t: Table, limit: float, unit: str) -> Waveform:
        """Read a waveform table; ``limit`` bounds its peak (``unit`` for the message).

        Parameters
        ----------
        t : Table
            The ``[reference]`` or ``[controller.drive]`` table.
        limit : float
            Largest allowed peak |offset| + |amplitude| (or of the CSV values).
        unit : str
            Unit of the values, for messages ("m" or "V").

        Returns
        -------
        Waveform
            The waveform.

        Raises
        ------
        ConfigError
            A missing, unknown or invalid field, or a bad CSV file (one line naming it).
        """
        kind = t.choice("kind", WAVE_KINDS)
        t.reject_unknown(WAVE_FIELDS[kind])
        kw: dict = {"kind": kind, "offset": t.number("offset", 0.0),
                    "t0": t.number("t0", 0.0, nonnegative=True)}
        if kind != "csv":
            kw["amplitude"] = t.number("amplitude")
        if kind == "chirp":
            kw.update(f0=t.number("f0", positive=True), f1=t.number("f1", positive=True),
                      sweep_time=t.number("sweep_time", positive=True),
                      sweep=t.choice("sweep", ["linear", "log"], "linear"))
        elif kind == "multisine":
            fmin, fmax = t.number("f_min", positive=True), t.number("f_max", positive=True)
            period = t.number("period", positive=True)
            if fmax < fmin:
                raise t.error("f_max", "must be >= f_min")
            harm = np.arange(max(1, math.ceil(fmin * period - 1e-9)),
                             math.floor(fmax * period + 1e-9) + 1, dtype=float)
            if harm.size == 0:
                raise t.error("period", f"no harmonic k/period in [{fmin:g}, {fmax:g}] Hz")
            if harm.size > MULTISINE_MAX:
                raise t.error("period", f"{harm.size} harmonics (at most {MULTISINE_MAX})")
            ph = _schroeder(harm.size)
            grid = np.linspace(0.0, 1.0, 20000, endpoint=False)
            peak = np.max(np.abs(np.cos(2 * np.pi * np.outer(grid, harm) + ph).sum(axis=1)))
            kw.update(f0=float(harm[0] / period), f1=float(harm[-1] / period), period=period,
                      samples=(harm, ph, 1.0 / float(peak)))
        elif kind == "prbs":
            order = t.integer("order", 10, minimum=2)
            if order not in PRBS_ORDERS:
                raise t.error("order", f"must be in 2..20, got {order}")
            kw.update(clock_hz=t.number("clock_hz", positive=True),
                      samples=(_msequence(order, t.integer("seed", 1, minimum=0)),))
        elif kind == "triangle":
            kw.update(frequency=t.number("frequency", positive=True),
                      levels=t.integer("levels", 1, minimum=1))
        else:
            kw["samples"] = _read_csv(t, Path(t.string("file")))
        w = cls(**kw)
        if w.peak() > limit:
            raise t.error("amplitude" if kind != "csv" else "file",
                          f"peak {w.peak():g} {unit} exceeds the limit ±{limit:g} {unit}")
        return w


def _read_csv(t: Table, file: Path) -> tuple[np.ndarray, np.ndarray]:
    """Rows ``time,value`` (a header line allowed) of a CSV waveform file."""
    if not file.is_absolute():
        file = Path(t.path).parent / file
    try:
        with open(file, newline="") as fh:
            rows = [r for r in csv.reader(fh) if r and any(c.strip() for c in r)]
    except (OSError, UnicodeDecodeError) as exc:
        raise t.error("file", f"cannot read {file}: {exc.__class__.__name__}") from None
    if rows and not _numeric(rows[0]):
        rows = rows[1:]
    ts, vs = [], []
    for i, r in enumerate(rows, 1):
        if len(r) != 2 or not _numeric(r):
            raise t.error("file", f"{file}: data row {i} is not 'time,value' numbers: {r!r}")
        ts.append(float(r[0]))
        vs.append(float(r[1]))
    if len(ts) < 2:
        raise t.error("file", f"{file}: needs at least 2 rows, got {len(ts)}")
    ta, va = np.array(ts), np.array(vs)
    if not (np.all(np.isfinite(ta)) and np.all(np.isfinite(va))):
        raise ConfigError(t.path, f"{t._field('file')}", f"{file}: non-finite value")
    if np.any(np.diff(ta) <= 0):
        raise t.error("file", f"{file}: times must increase strictly")
    return ta - ta[0], va


def _numeric(row: list[str]) -> bool:
    try:
        [float(c) for c in row]
    except ValueError:
        return False
    return True
