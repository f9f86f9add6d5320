"""An independent Python implementation of the period-wise learning update stated in
controller_c/include/pz/pz_ilc.h (written from the formula and the freeze rules there, not
from the C code): the oracle for tests/controller/test_ilc.py.

The C spreads the update over the samples of the next period; this reference does it the
batch way, once per period, with whole-array circular shifts (``np.roll``)::

    v       = c_j + gain * roll(e_j, -lead)              (e_j(k + lead))
    c_{j+1} = clip(sum_t q_|t| roll(v, -t), limit),  t = -m..m

Plain float64, the same summation order as the formula (t from -m to m).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

FROZEN_DONE, FROZEN_GROWTH, FROZEN_CALLER = 1, 2, 4


def q_weights(m: int) -> np.ndarray:
    """The triangle q_0..q_m = (m + 1 - i) / (m + 1)^2."""
    return np.array([(m + 1 - i) / float((m + 1) * (m + 1)) for i in range(m + 1)])


def period_update(c: np.ndarray, e: np.ndarray, gain: float, lead: int, m: int,
                  limit: float) -> np.ndarray:
    """c_{j+1} from the table c_j and the error e_j of one whole period."""
    q = q_weights(m)
    v = c + gain * np.roll(e, -lead)
    acc = np.zeros_like(c)
    for t in range(-m, m + 1):
        acc = acc + q[abs(t)] * np.roll(v, -t)
    return np.clip(acc, -limit, limit)


@dataclass
class ReferenceIlc:
    """Sample-by-sample driver of :func:`period_update` with the freeze rules of the
    header: ``step(e, hold)`` returns this sample's correction."""

    n: int
    gain: float
    lead: int
    half: int
    limit: float
    grow: float = 0.0
    periods: int = 0
    table: np.ndarray = field(init=False)
    k: int = 0
    frozen: int = 0
    updates: int = 0
    best: float = 0.0
    last_peak: float = 0.0

    def __post_init__(self) -> None:
        self.table = np.zeros(self.n)  # the table this period applies
        self._e = np.zeros(self.n)
        self._peak = 0.0
        self._learning = False  # period 0 replays

    def step(self, e: float, hold: bool = False) -> float:
        c = float(self.table[self.k])
        if np.isfinite(e):
            self._peak = max(self._peak, abs(e))
        self._e[self.k] = 0.0 if (hold or not np.isfinite(e)) else e
        self.k += 1
        if self.k == self.n:
            self._end_period()
        return c

    def _end_period(self) -> None:
        if self._learning:
            self.updates += 1
            if self.periods and self.updates >= self.periods:
                self.frozen |= FROZEN_DONE
        if self.grow > 0 and self.best > 0 and self._learning \
                and self._peak > self.grow * self.best:
            self.frozen |= FROZEN_GROWTH
        if self.best == 0 or self._peak < self.best:
            self.best = self._peak
        self.last_peak = self._peak
        self._learning = self.frozen == 0
        if self._learning:
            self.table = period_update(self.table, self._e, self.gain, self.lead, self.half,
                                       self.limit)
        self._peak = 0.0
        self.k = 0
