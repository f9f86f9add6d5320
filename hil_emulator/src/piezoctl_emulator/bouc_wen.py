"""Bouc-Wen hysteresis of the patch voltage, a non-MRC actuator for the emulator.

Rate-independent form in the charge (the emulator's hysteresis is a function of the Q
path, as the MRC model): the hysteretic variable h [C/m^2] follows

    dh/dD = A - (beta * sgn(dD * h) + gamma) * |h|^n

with D = Q / (w_p l_p), and f(Q) = h_p * k_bw * h [V].  Its small-signal slope is
``h_p k_bw A / area`` (V/C) and h stays below ``(A / (beta + gamma))^(1/n)`` (for
beta + gamma > 0).  Integrated with explicit Euler sub-steps of at most ``D_STEP`` of the
saturation value per step, deterministic.  Same interface as
:class:`piezoctl_emulator.hysteresis.MRCModel` (voltage, update, reset, copy,
slope_at_origin, saturation_voltage); the C plant kernel has only the MRC model, so a
plant with Bouc-Wen hysteresis runs on the Python plant.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

__all__ = ["BoucWenModel"]

#: Largest Euler sub-step as a fraction of the saturation value of h.
D_STEP = 0.01


class BoucWenModel:
    """Bouc-Wen operator f(Q) in volts.

    Parameters
    ----------
    k_bw : float
        Stiffness of the hysteretic field [V m/C] (> 0).
    A, beta, gamma : float
        Shape parameters (A > 0, beta + gamma > 0, beta >= |gamma|).
    n : float
        Exponent (>= 1).
    h_p, w_p, l_p : float
        Patch thickness, width, length [m].
    """

    kind = "bouc_wen"

    def __init__(self, k_bw: float, A: float, beta: float, gamma: float, n: float,
                 h_p: float, w_p: float, l_p: float) -> None:
        for name, v in (("k_bw", k_bw), ("A", A), ("h_p", h_p), ("w_p", w_p), ("l_p", l_p)):
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name}: must be a positive finite number, got {v!r}")
        if not (math.isfinite(beta) and math.isfinite(gamma) and beta >= abs(gamma)
                and beta + gamma > 0):
            raise ValueError(f"beta: need beta >= |gamma| and beta + gamma > 0, got "
                             f"beta={beta!r}, gamma={gamma!r}")
        if not (math.isfinite(n) and n >= 1):
            raise ValueError(f"n: must be >= 1, got {n!r}")
        self._k, self._A, self._b, self._g, self._n = k_bw, A, beta, gamma, n
        self._h_p, self._inv_area = h_p, 1.0 / (w_p * l_p)
        self._hsat = (A / (beta + gamma)) ** (1.0 / n)
        self._D = 0.0
        self._hv = 0.0

    @classmethod
    def from_preset(cls, t: Mapping[str, Any], patch: Mapping[str, float]) -> BoucWenModel:
        """From a ``[hysteresis]`` table with ``kind = "bouc_wen"`` and the patch.

        Parameters
        ----------
        t : mapping
            The ``[hysteresis]`` table.
        patch : mapping of str to float
            The plant's patch geometry: ``h_p``, ``w_p``, ``l_p`` [m].
        """
        return cls(float(t["k_bw"]), float(t["A"]), float(t["beta"]), float(t["gamma"]),
                   float(t.get("n", 1.0)), patch["h_p"], patch["w_p"], patch["l_p"])

    def _advance(self, D: float) -> float:
        h, d = self._hv, D - self._D
        if not math.isfinite(D):
            return math.nan
        steps = max(1, math.ceil(abs(d) / (D_STEP * self._hsat)))
        dd = d / steps
        A, b, g, n = self._A, self._b, self._g, self._n
        for _ in range(steps):
            s = 1.0 if dd * h > 0 else -1.0
            h += dd * (A - (b * s + g) * abs(h) ** n)
        return h

    def voltage(self, Q: float) -> float:
        """f(Q) [V] from the committed state, without committing."""
        return self._h_p * self._k * self._advance(Q * self._inv_area)

    def update(self, Q: float) -> float:
        """f(Q) [V] and commit the state (a NaN leaves it untouched)."""
        D = Q * self._inv_area
        h = self._advance(D)
        if math.isfinite(h):
            self._D, self._hv = D, h
        return self._h_p * self._k * h

    def reset(self) -> None:
        """Back to the virgin state h = 0 at D = 0."""
        self._D = self._hv = 0.0

    def copy(self) -> BoucWenModel:
        """An independent copy (same parameters and state)."""
        new = object.__new__(BoucWenModel)
        new.__dict__.update(self.__dict__)
        return new

    @property
    def n_elements(self) -> int:
        """0: not an MRC model (the C kernel cannot run it)."""
        return 0

    def slope_at_origin(self) -> float:
        """df/dQ at the virgin state [V/C]: ``h_p k_bw A / area``."""
        return self._h_p * self._k * self._A * self._inv_area

    def saturation_voltage(self) -> float:
        """``h_p k_bw h_sat`` [V], the largest |f|."""
        return self._h_p * self._k * self._hsat

    def __repr__(self) -> str:
        return (f"BoucWenModel(k_bw={self._k:g}, A={self._A:g}, beta={self._b:g}, "
                f"gamma={self._g:g}, n={self._n:g})")
