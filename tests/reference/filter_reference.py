"""Independent Python implementation of the biquad chain, written from pz/pz_filter.h (not
from pz_filter.c): the oracle of tests/controller/test_filter.py.

Each section H_i(z) = (b0 + b1 z^-1 + b2 z^-2) / (1 + a1 z^-1 + a2 z^-2), in series,
computed here in direct form I (x and y histories; a different algebraic form from the
C's transposed direct form II, so that the two agree only if both are right), in ``real``
arithmetic: ``float`` (IEEE double) or ``numpy.float32``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any


class ReferenceChain:
    """A chain of direct-form-I sections; :meth:`step` filters one sample."""

    def __init__(self, sections: Sequence[Sequence[float]], real: Any = float) -> None:
        self.real = real
        self.sec = [tuple(real(c) for c in s) for s in sections]
        self.reset()

    def reset(self) -> None:
        """Zero the histories."""
        z = self.real(0.0)
        self.hist = [[z, z, z, z] for _ in self.sec]  # x[k-1], x[k-2], y[k-1], y[k-2]

    def step(self, x: float) -> Any:
        """One sample through every section."""
        v = self.real(x)
        for (b0, b1, b2, a1, a2), h in zip(self.sec, self.hist, strict=True):
            y = b0 * v + b1 * h[0] + b2 * h[1] - a1 * h[2] - a2 * h[3]
            h[1], h[0] = h[0], v
            h[3], h[2] = h[2], y
            v = y
        return v
