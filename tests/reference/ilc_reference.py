"""An independent Python implementation of the learning stated in
controller_c/include/pz/pz_ilc.h (written from the formulas and the freeze rules there, not
from the C code): the oracle for tests/controller/test_ilc.py.

The C sums the error's Fourier series sample by sample; this reference takes the whole
period's error through ``numpy.fft.rfft`` once per period and keeps the table as complex
harmonics C_h = a_h - j b_h; the new table takes effect whole at sample H + 1 of the next
period (the C computes it one harmonic a sample over samples 0..H), bumpless: its step
J = c_new(H + 1) - c_old(H + 1) (unclipped) is blended out over m = n // 8 samples,
c(k) = clip(c_new(k) - J (m - i) / m) at the i-th sample after the switch::

    E_h = 2 X_h / n (h >= 1), X_0 / n,      X = rfft(e)
    C_h <- Q_h (C_h + L_h E_h)              (real and imaginary parts clipped to the limit)
    c(k) = clip(Re sum_h C_h e^{j 2 pi h k / n}, limit)

Plain float64.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

FROZEN_DONE, FROZEN_GROWTH, FROZEN_CALLER = 1, 2, 4


@dataclass
class ReferenceIlc:
    """Sample-by-sample driver of the period update: ``step(e, hold)`` returns this
    sample's correction."""

    n: int
    L: np.ndarray
    Q: np.ndarray
    limit: float
    grow: float = 0.0
    periods: int = 0
    C: np.ndarray = field(init=False)
    k: int = 0
    frozen: int = 0
    updates: int = 0
    best: float = 0.0
    last_peak: float = 0.0

    def __post_init__(self) -> None:
        self.L = np.asarray(self.L, dtype=complex)
        self.Q = np.asarray(self.Q, dtype=float)
        self.C = np.zeros(len(self.L), dtype=complex)
        self._e = np.zeros(self.n)
        self._peak = 0.0
        self._new: np.ndarray | None = None  # the update being switched in
        self._m = max(self.n // 8, 1)
        self._blend = 0
        self._jump = 0.0
        self._c_sw = 0.0

    def raw(self, k: int, C: np.ndarray | None = None) -> float:
        C = self.C if C is None else C
        h = np.arange(len(C))
        return float(np.real(np.sum(C * np.exp(1j * 2 * np.pi * h * k / self.n))))

    def value(self, k: int, C: np.ndarray | None = None) -> float:
        return float(np.clip(self.raw(k, C), -self.limit, self.limit))

    def table(self) -> np.ndarray:
        """What the next whole period applies (a pending update included)."""
        C = self.C if self._new is None else self._new
        return np.array([self.value(k, C) for k in range(self.n)])

    def step(self, e: float, hold: bool = False) -> float:
        s = len(self.C)  # the switch sample H + 1
        switched = self.k == s and self._new is not None
        if switched:
            self.C, self._new = self._new, None
        v = self.raw(self.k)
        if self.k == s:
            if switched:
                self._jump, self._blend = v - self._c_sw, self._m
            self._c_sw = v
        if self._blend:
            v -= self._jump * (self._blend / self._m)
            self._blend -= 1
        c = float(np.clip(v, -self.limit, self.limit))
        if np.isfinite(e):
            self._peak = max(self._peak, abs(e))
        self._e[self.k] = 0.0 if (hold or not np.isfinite(e)) else e
        self.k += 1
        if self.k == self.n:
            self._end_period()
        return c

    def _end_period(self) -> None:
        if self.grow > 0 and self.best > 0 and self.updates > 0 \
                and self._peak > self.grow * self.best:
            self.frozen |= FROZEN_GROWTH
        if self.frozen == 0:
            X = np.fft.rfft(self._e)[:len(self.C)]
            E = 2 * X / self.n
            E[0] = X[0] / self.n
            C = self.Q * (self.C + self.L * E)
            self._new = (np.clip(C.real, -self.limit, self.limit)
                         + 1j * np.clip(C.imag, -self.limit, self.limit))
            self.updates += 1
            if self.periods and self.updates >= self.periods:
                self.frozen |= FROZEN_DONE
        if self.best == 0 or self._peak < self.best:
            self.best = self._peak
        self.last_peak = self._peak
        self._e[:] = 0.0
        self._peak = 0.0
        self.k = 0
