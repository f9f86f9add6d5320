"""Plant description shared by the host and the emulator: the coefficients of eq. (8)
of the paper plus the patch geometry, with one validation rule per parameter.

::

    m*q'' + g*q' + k*q + k1*Q           = F_m     (8a)
    L*Q'' + R*Q' + k2*Q + k3*q + f(Q)   = V       (8b)
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

__all__ = ["PARAM_RULES", "PlantParams", "check_param"]

# Allowed ranges of each parameter: "pos" > 0, "nonneg" >= 0, "nonzero" != 0,
# "finite" any finite value.  Used by every loader so file errors match.
PARAM_RULES: dict[str, str] = {
    "m": "pos", "g": "nonneg", "k": "pos", "k1": "finite", "k2": "nonneg",
    "k3": "finite", "L": "pos", "R": "nonneg", "phi_l": "nonzero",
    "h_p": "pos", "w_p": "pos", "l_p": "pos",
}

_RULE_TEXT = {
    "pos": "must be a positive finite number",
    "nonneg": "must be a finite number >= 0",
    "nonzero": "must be a finite nonzero number",
    "finite": "must be a finite number",
}


def check_param(name: str, value: Any, rule: str) -> float:
    """Validate one parameter and return it as float.

    Parameters
    ----------
    name : str
        Name used in the error message.
    value : Any
        Value to check (bool is rejected even though it is an int).
    rule : {"pos", "nonneg", "nonzero", "finite"}
        Allowed range.

    Raises
    ------
    ValueError
        ``"<name>: <rule text>, got <value>"``.
    """
    msg = f"{name}: {_RULE_TEXT[rule]}, got {value!r}"
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise ValueError(msg)  # noqa: TRY004 - one error type for config values
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(msg)
    if (rule == "pos" and v <= 0.0) or (rule == "nonneg" and v < 0.0) or \
            (rule == "nonzero" and v == 0.0):
        raise ValueError(msg)
    return v


@dataclass(frozen=True)
class PlantParams:
    """Coefficients of eq. (8) plus the patch geometry (SI units).

    Parameters
    ----------
    m, g, k : float
        Modal mass (kg), damping (N*s/m) and stiffness (N/m).
    k1 : float
        Coupling of the charge into the mechanical equation (N/C).
    k2 : float
        Inverse patch capacitance (V/C), including any linear MRC element folded in.
    k3 : float
        Coupling of q into the electrical equation (V/m).
    L, R : float
        Shunt inductance (H) and resistance (ohm).
    phi_l : float
        Mode shape at the tip: ``y = phi_l * q``.
    h_p, w_p, l_p : float
        Patch thickness, width and length (m); ``D = Q/(w_p*l_p)``.
    """

    m: float
    g: float
    k: float
    k1: float
    k2: float
    k3: float
    L: float
    R: float
    phi_l: float
    h_p: float
    w_p: float
    l_p: float

    def __post_init__(self) -> None:
        for f in fields(self):
            object.__setattr__(self, f.name,
                               check_param(f.name, getattr(self, f.name), PARAM_RULES[f.name]))

    @property
    def area(self) -> float:
        """Electrode area ``w_p * l_p`` (m^2)."""
        return self.w_p * self.l_p

    @property
    def natural_frequency_hz(self) -> float:
        """Uncoupled mechanical natural frequency ``sqrt(k/m)/(2*pi)`` in Hz."""
        return math.sqrt(self.k / self.m) / (2.0 * math.pi)
