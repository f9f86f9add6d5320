"""Prandtl-Ishlinskii hysteresis of the patch voltage, a second non-MRC emulated actuator.

A weighted superposition of play (backlash) operators on the electric displacement
D = Q / (w_p l_p) [C/m^2]:

    p_i(t) = max(D - r_i, min(D + r_i, p_i(t-)))          (play of half-width r_i >= 0)
    f(Q)   = h_p * (w0 * D + sum_i w_i * p_i)              [V]

with thresholds ``0 < r_1 < ... < r_n`` and weights ``w_i`` of either sign (the inverse of a
positive-weight PI model has negative weights, Kuhnen 2003).  The loading curve from the
virgin state has slope ``h_p (w0 + sum_{r_j < D} w_j) / area``; the preset is rejected
unless every such partial sum is >= 0 (a passive, monotone capacitor).  With
``w0 + sum w_i = 0`` f is bounded (``h_p sum |w_i| r_i``); otherwise it grows linearly.

Written independently of the MRC code (no import of :mod:`.hysteresis`, its own play
recursion), so it can test an MRC estimate and the identify fits without sharing their
arithmetic.  Same interface as :class:`piezoctl_emulator.hysteresis.MRCModel` (voltage,
update, reset, copy, slope_at_origin, saturation_voltage); the C plant kernel has only
the MRC model, so a plant with this hysteresis runs on the Python plant.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

__all__ = ["MAX_OPERATORS", "PIModel"]

#: Upper bound on the number of play operators (bounded time per call).
MAX_OPERATORS = 64


class PIModel:
    """Prandtl-Ishlinskii operator f(Q) in volts (play operators on D).

    Parameters
    ----------
    w0 : float
        Weight of the linear (r = 0) term [V m/C], >= 0.
    r : sequence of float
        Play half-widths [C/m^2], strictly increasing, > 0 (1..MAX_OPERATORS of them).
    w : sequence of float
        Their weights [V m/C], any sign, with every partial sum ``w0 + w_1 + ... + w_k``
        >= 0 (monotone loading curve).
    h_p, w_p, l_p : float
        Patch thickness, width, length [m].

    Raises
    ------
    ValueError
        An invalid parameter; the message names it and its value.
    """

    kind = "prandtl_ishlinskii"

    def __init__(self, w0: float, r: Sequence[float], w: Sequence[float], h_p: float,
                 w_p: float, l_p: float) -> None:
        for name, v in (("h_p", h_p), ("w_p", w_p), ("l_p", l_p)):
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name}: must be a positive finite number, got {v!r}")
        if not (math.isfinite(w0) and w0 >= 0):
            raise ValueError(f"w0: must be a finite number >= 0, got {w0!r}")
        r, w = [float(x) for x in r], [float(x) for x in w]
        if not 1 <= len(r) <= MAX_OPERATORS:
            raise ValueError(f"r: must have 1..{MAX_OPERATORS} thresholds, got {len(r)}")
        if len(w) != len(r):
            raise ValueError(f"w: must have as many weights as r ({len(r)}), got {len(w)}")
        prev = 0.0
        for i, x in enumerate(r):
            if not (math.isfinite(x) and x > prev):
                raise ValueError(f"r[{i}]: thresholds must be finite, > 0 and strictly "
                                 f"increasing, got {x!r}")
            prev = x
        acc = w0
        for i, x in enumerate(w):
            if not math.isfinite(x):
                raise ValueError(f"w[{i}]: must be a finite number, got {x!r}")
            acc += x
            if acc < -1e-12 * max(w0, 1.0):
                raise ValueError(f"w[{i}]: w0 + w[0..{i}] = {acc:.6g} < 0: the loading "
                                 "curve would fall (not a passive capacitor)")
        self._w0, self._r, self._w = float(w0), tuple(r), tuple(w)
        self._h_p, self._inv_area = float(h_p), 1.0 / (w_p * l_p)
        self._p = [0.0] * len(r)

    @classmethod
    def from_preset(cls, t: Mapping[str, Any], patch: Mapping[str, float]) -> PIModel:
        """From a ``[hysteresis]`` table with ``kind = "prandtl_ishlinskii"`` and the patch.

        Parameters
        ----------
        t : mapping
            Fields ``w0`` (default 0), ``r`` and ``w`` (lists).
        patch : mapping
            ``h_p``, ``w_p``, ``l_p`` [m].

        Returns
        -------
        PIModel
        """
        return cls(float(t.get("w0", 0.0)), t["r"], t["w"], patch["h_p"], patch["w_p"],
                   patch["l_p"])

    def _sum(self, D: float, commit: bool) -> float:
        s = self._w0 * D
        p = self._p
        for i, (ri, wi) in enumerate(zip(self._r, self._w)):
            pi = p[i]
            if pi < D - ri:
                pi = D - ri
            elif pi > D + ri:
                pi = D + ri
            if commit:
                p[i] = pi
            s += wi * pi
        return self._h_p * s

    def voltage(self, Q: float) -> float:
        """f(Q) [V] for the patch charge ``Q`` [C] from the committed play states, without
        committing."""
        return self._sum(Q * self._inv_area, False)

    def update(self, Q: float) -> float:
        """f(Q) [V] for the patch charge ``Q`` [C], committing the play states (a NaN leaves
        them untouched and gives NaN)."""
        D = Q * self._inv_area
        if not math.isfinite(D):
            return math.nan
        return self._sum(D, True)

    def reset(self) -> None:
        """Back to the virgin state (every play output 0)."""
        self._p = [0.0] * len(self._r)

    def copy(self) -> PIModel:
        """An independent copy (same parameters and play states)."""
        new = object.__new__(PIModel)
        new.__dict__.update(self.__dict__)
        new._p = list(self._p)
        return new

    @property
    def n_elements(self) -> int:
        """0: not an MRC model (the C kernel cannot run it)."""
        return 0

    @property
    def play_states(self) -> tuple[float, ...]:
        """Current play outputs p_i [C/m^2]."""
        return tuple(self._p)

    def slope_at_origin(self) -> float:
        """df/dQ at the virgin state [V/C]: ``h_p w0 / area`` (every play is stuck)."""
        return self._h_p * self._w0 * self._inv_area

    def final_slope(self) -> float:
        """df/dQ once every play moves [V/C]: ``h_p (w0 + sum w) / area``."""
        return self._h_p * (self._w0 + sum(self._w)) * self._inv_area

    def saturation_voltage(self) -> float:
        """Largest |f| [V] when bounded (``w0 + sum w = 0``): ``h_p sum |w_i| r_i``; else inf."""
        if abs(self._w0 + sum(self._w)) > 1e-9 * max(self._w0, 1.0):
            return math.inf
        return self._h_p * sum(abs(wi) * ri for ri, wi in zip(self._r, self._w))

    def __repr__(self) -> str:
        return f"PIModel(w0={self._w0:g}, n={len(self._r)}, r=[{self._r[0]:g}..{self._r[-1]:g}])"
