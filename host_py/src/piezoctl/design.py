"""Controller design: sliding manifolds by pole placement and the robustness bounds.

This module turns a plant preset (``config/plants/*.toml``) and a set of desired
sliding-mode poles into the numbers of the paper's Table 5 (ICSMC, Section 3) and
Table 3 (CSMC, Appendix B), and writes an ICSMC controller preset in the schema of
``config/controllers/icsmc_paper.toml``.

Functions
---------
manifold_coefficients
    c1..c5 of eq. (12) from four poles of the ICSMC/IVSC sliding dynamics.
csmc_manifold_coefficients
    c1..c4 of eq. (B.4) from three poles of the CSMC sliding dynamics.
sliding_matrix, csmc_sliding_matrix
    The sliding-mode dynamics matrices (for checking the placed poles).
icsmc_bounds, csmc_bounds
    alpha, beta, gamma (and tau for CSMC): nominal, sup, inf, and the "bar" values
    with the conventions that reproduce the printed tables.
design_icsmc, write_controller_toml
    A whole ICSMC design as the tables of a controller TOML, and the file itself.

Conventions (see ``docs/decisions/004-design-bounds.md``)
---------------------------------------------------------
* sup/inf are computed *term by term*: each of alpha_i, beta, gamma, tau is expanded
  into a sum of monomials in the uncertain parameters (m, g, k, k1, k2, k3, L, R); each
  monomial gets its exact range over the box (every parameter appears once in it) and
  the ranges are added. Parameters shared by two monomials are *not* tracked, so the
  result is wider than the true range over the box -- that is what the tables did.
* ``alpha_bar`` is the nominal alpha (not the midpoint of eq. 17).
* ``beta_bar`` is the midpoint of eq. (18) with the disturbance one-sided,
  ``F_m in [0, F_m_max]``, so ``inf beta = 0`` and ``beta_bar = sup beta / 2``.
* ICSMC ``gamma_bar = L/c4`` (nominal, equal to the midpoint since gamma is linear in L).
  CSMC ``gamma_bar`` and ``tau_bar`` are midpoints (eq. B.15; for tau also nominal).
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np
from piezoctl_core.plant import PlantParams

__all__ = [
    "PAPER_CSMC_POLES",
    "PAPER_ICSMC_POLES",
    "CsmcBounds",
    "IcsmcBounds",
    "Interval",
    "Uncertainty",
    "augmented_plant",
    "csmc_bounds",
    "csmc_manifold_coefficients",
    "csmc_sliding_matrix",
    "design_icsmc",
    "icsmc_bounds",
    "lqr_design",
    "manifold_coefficients",
    "sliding_matrix",
    "write_controller_toml",
]

#: Manifold poles of Tables 4 and 5 (IVSC and ICSMC share c1..c5), rad/s.
PAPER_ICSMC_POLES: tuple[float, ...] = (-4.0, -80.0, -1500.0, -2000.0)
#: Manifold poles that reproduce Table 3 (CSMC), rad/s.
PAPER_CSMC_POLES: tuple[float, ...] = (-1000.0, -1000.0, -1500.0)

_UNCERTAIN = ("m", "g", "k", "k1", "k2", "k3", "L", "R")


# ------------------------------------------------------------------ uncertainty


@dataclass(frozen=True)
class Uncertainty:
    """Relative bounds of the parameter box (Section 4.2: +-10 %, hysteresis +-20 %).

    Each plant parameter ``p`` ranges over ``[p (1 - r), p (1 + r)]`` (for the negative
    k1, k3 the magnitude varies, the sign is kept). ``hysteresis`` is the relative
    bound on the Table 1 MRC parameters; it does not enter the tables' bounds (sup beta
    follows from the disturbance alone), but it is carried for a ``delta_f_max``
    estimate by the caller.
    """

    m: float = 0.10
    g: float = 0.10
    k: float = 0.10
    k1: float = 0.10
    k2: float = 0.10
    k3: float = 0.10
    L: float = 0.10
    R: float = 0.10
    hysteresis: float = 0.20

    def __post_init__(self) -> None:
        for f in fields(self):
            r = getattr(self, f.name)
            if not (0.0 <= r < 1.0):
                raise ValueError(f"Uncertainty.{f.name} must be in [0, 1), got {r!r}")

    @classmethod
    def uniform(cls, rel: float, hysteresis: float = 0.20) -> Uncertainty:
        """The same relative bound on all eight plant parameters."""
        return cls(**{name: rel for name in _UNCERTAIN}, hysteresis=hysteresis)


# ------------------------------------------------------------------ interval arithmetic


@dataclass(frozen=True)
class Interval:
    """A closed real interval ``[lo, hi]`` with the arithmetic of interval analysis."""

    lo: float
    hi: float

    def __post_init__(self) -> None:
        if not self.lo <= self.hi:
            raise ValueError(f"empty interval [{self.lo}, {self.hi}]")

    @staticmethod
    def around(nominal: float, rel: float) -> Interval:
        """``nominal * (1 -+ rel)`` as an interval (ordered for negative values)."""
        a, b = nominal * (1.0 - rel), nominal * (1.0 + rel)
        return Interval(min(a, b), max(a, b))

    @property
    def mid(self) -> float:
        """The midpoint."""
        return 0.5 * (self.lo + self.hi)

    @staticmethod
    def _of(x: Interval | float) -> Interval:
        return x if isinstance(x, Interval) else Interval(float(x), float(x))

    def __add__(self, o: Interval | float) -> Interval:
        o = self._of(o)
        return Interval(self.lo + o.lo, self.hi + o.hi)

    __radd__ = __add__

    def __neg__(self) -> Interval:
        return Interval(-self.hi, -self.lo)

    def __sub__(self, o: Interval | float) -> Interval:
        return self + (-self._of(o))

    def __rsub__(self, o: Interval | float) -> Interval:
        return self._of(o) - self

    def __mul__(self, o: Interval | float) -> Interval:
        o = self._of(o)
        p = (self.lo * o.lo, self.lo * o.hi, self.hi * o.lo, self.hi * o.hi)
        return Interval(min(p), max(p))

    __rmul__ = __mul__

    def __truediv__(self, o: Interval | float) -> Interval:
        o = self._of(o)
        if o.lo <= 0.0 <= o.hi:
            raise ZeroDivisionError(f"interval division by {o} containing 0")
        return self * Interval(1.0 / o.hi, 1.0 / o.lo)

    def __rtruediv__(self, o: Interval | float) -> Interval:
        return self._of(o) / self


class _Box:
    """Plant parameters as Intervals (attribute access like :class:`PlantParams`)."""

    def __init__(self, plant: PlantParams, unc: Uncertainty) -> None:
        for name in _UNCERTAIN:
            setattr(self, name, Interval.around(getattr(plant, name), getattr(unc, name)))
        self.phi_l = plant.phi_l  # geometry: not uncertain in Section 4.2


# ------------------------------------------------------------------ manifold design


def _poly_from_poles(poles: Sequence[complex], n: int) -> np.ndarray:
    """sigma_1..sigma_n of prod (s - w_i) = s^n + sigma_1 s^(n-1) + ... (eq. 32)."""
    w = np.asarray(poles, dtype=complex).ravel()
    if w.size != n:
        raise ValueError(f"need {n} poles, got {w.size}")
    if not np.all(np.isfinite(w)):
        raise ValueError(f"poles must be finite, got {list(w)}")
    if np.any(w.real >= 0):
        raise ValueError(f"poles must have negative real parts, got {list(w)}")
    if not np.allclose(np.sort_complex(w), np.sort_complex(w.conj()), rtol=1e-12, atol=0):
        raise ValueError(f"complex poles must come in conjugate pairs, got {list(w)}")
    return np.real(np.poly(w))[1:]


def _check_coupling(plant: PlantParams) -> None:
    if plant.k1 == 0:
        raise ValueError("the manifold design needs k1 != 0 (the charge must act on the beam)")


def manifold_coefficients(plant: PlantParams, poles: Sequence[complex],
                          c4: float = 1.0) -> np.ndarray:
    """ICSMC / IVSC manifold ``s = C^T x + c5 z`` (eq. 12) placing four sliding poles.

    Eq. (31) -- the characteristic polynomial of the sliding dynamics (29) -- is affine
    in ``theta = (c1, c2, c3, c5) / c4``::

        s^4 + (b + t3) s^3 + (a + b t3 - e t2) s^2 + (a t3 - e t1) s + e phi t5,

    with ``a = k/m, b = g/m, e = k1/m, phi = phi(l)``. Equating it to eq. (32) gives a
    4x4 linear system, solved here (the printed eq. 33 has a typo: 33b is c2/c4).

    Parameters
    ----------
    plant : PlantParams
        Nominal plant.
    poles : sequence of 4 complex
        Desired eigenvalues of the sliding dynamics [rad/s]; negative real parts,
        conjugate pairs.
    c4 : float, optional
        Scale of the manifold (``C^T B = c4 / L``); non-zero.

    Returns
    -------
    numpy.ndarray
        ``[c1, c2, c3, c4, c5]``.
    """
    if c4 == 0 or not math.isfinite(c4):
        raise ValueError(f"c4 must be finite and non-zero, got {c4!r}")
    _check_coupling(plant)
    sigma = _poly_from_poles(poles, 4)
    a, b, e, phi = plant.k / plant.m, plant.g / plant.m, plant.k1 / plant.m, plant.phi_l
    # coefficients of s^3, s^2, s^1, s^0  =  p0 + M @ [t1, t2, t3, t5]
    p0 = np.array([b, a, 0.0, 0.0])
    M = np.array([
        [0.0, 0.0, 1.0, 0.0],
        [0.0, -e, b, 0.0],
        [-e, 0.0, a, 0.0],
        [0.0, 0.0, 0.0, e * phi],
    ])
    t1, t2, t3, t5 = np.linalg.solve(M, sigma - p0)
    return c4 * np.array([t1, t2, t3, 1.0, t5])


def csmc_manifold_coefficients(plant: PlantParams, poles: Sequence[complex],
                               c4: float = 1.0) -> np.ndarray:
    """CSMC manifold ``s = C^T zbar - c1 r_d`` (eq. B.4), ``zbar = [phi x1, x2, x3, x4]``.

    The sliding dynamics in ``(zbar1, x2, x3)`` have the characteristic polynomial
    ``s^3 + (b + t3) s^2 + (a + b t3 - e t2) s + (a t3 - e phi t1)``,
    ``theta = (c1, c2, c3) / c4``. Note that c1 multiplies ``phi(l) x1`` (the tip
    displacement), not x1.

    Returns
    -------
    numpy.ndarray
        ``[c1, c2, c3, c4]``.
    """
    if c4 == 0 or not math.isfinite(c4):
        raise ValueError(f"c4 must be finite and non-zero, got {c4!r}")
    _check_coupling(plant)
    sigma = _poly_from_poles(poles, 3)
    a, b, e, phi = plant.k / plant.m, plant.g / plant.m, plant.k1 / plant.m, plant.phi_l
    p0 = np.array([b, a, 0.0])
    M = np.array([
        [0.0, 0.0, 1.0],
        [0.0, -e, b],
        [-e * phi, 0.0, a],
    ])
    t1, t2, t3 = np.linalg.solve(M, sigma - p0)
    return c4 * np.array([t1, t2, t3, 1.0])


def sliding_matrix(plant: PlantParams, c: Sequence[float]) -> np.ndarray:
    """A_sm of eq. (29): the dynamics of ``[x1, x2, x3, z]`` on ``s = 0`` (c = c1..c5)."""
    c1, c2, c3, c4, c5 = (float(v) for v in c)
    m = plant.m
    return np.array([
        [0.0, 1.0, 0.0, 0.0],
        [-plant.k / m, -plant.g / m, -plant.k1 / m, 0.0],
        [-c1 / c4, -c2 / c4, -c3 / c4, -c5 / c4],
        [-plant.phi_l, 0.0, 0.0, 0.0],
    ])


def csmc_sliding_matrix(plant: PlantParams, c: Sequence[float]) -> np.ndarray:
    """Dynamics of ``[phi x1, x2, x3]`` on the CSMC manifold ``s = 0`` (r_d = 0)."""
    c1, c2, c3, c4 = (float(v) for v in c)
    m, phi = plant.m, plant.phi_l
    return np.array([
        [0.0, phi, 0.0],
        [-plant.k / (m * phi), -plant.g / m, -plant.k1 / m],
        [-c1 / c4, -c2 / c4, -c3 / c4],
    ])


# ------------------------------------------------------------------------ bounds


def _tuple4(xs) -> tuple[float, float, float, float]:
    return tuple(float(x) for x in xs)  # type: ignore[return-value]


@dataclass(frozen=True)
class IcsmcBounds:
    """Bounds of eqs. (16a-c) over the uncertainty box (the entries of Table 5).

    Attributes
    ----------
    alpha_bar : tuple of 4 float
        Nominal alpha (what Table 5 prints as alpha-bar).
    alpha_sup, alpha_inf : tuple of 4 float
        Term-by-term interval bounds of alpha.
    alpha_mid : tuple of 4 float
        ``(sup + inf) / 2`` -- eq. (17) literally; not what the table used.
    beta_bar : float
        ``(sup beta + inf beta) / 2`` with ``F_m in [0, F_m_max]`` (= sup beta / 2).
    beta_sup, beta_inf : float
        Bounds of ``L c2 F_m / (c4 m) + Delta f``.
    beta_nominal : float
        Nominal plant at ``F_m = F_m_max`` (for information).
    gamma_bar, gamma_sup, gamma_inf : float
        ``gamma = L / c4``: nominal, sup, inf.
    """

    alpha_bar: tuple[float, float, float, float]
    alpha_sup: tuple[float, float, float, float]
    alpha_inf: tuple[float, float, float, float]
    alpha_mid: tuple[float, float, float, float]
    beta_bar: float
    beta_sup: float
    beta_inf: float
    beta_nominal: float
    gamma_bar: float
    gamma_sup: float
    gamma_inf: float


@dataclass(frozen=True)
class CsmcBounds:
    """Bounds of eqs. (B.9-B.12) over the uncertainty box (the entries of Table 3).

    ``alpha_bar`` is nominal, ``beta_bar`` the one-sided-disturbance midpoint,
    ``gamma_bar`` and ``tau_bar`` midpoints (``gamma_nominal``, ``tau_nominal`` are
    the nominal values).
    """

    alpha_bar: tuple[float, float, float, float]
    alpha_sup: tuple[float, float, float, float]
    alpha_inf: tuple[float, float, float, float]
    alpha_mid: tuple[float, float, float, float]
    beta_bar: float
    beta_sup: float
    beta_inf: float
    beta_nominal: float
    gamma_bar: float
    gamma_sup: float
    gamma_inf: float
    gamma_nominal: float
    tau_bar: float
    tau_sup: float
    tau_inf: float
    tau_nominal: float


# The expressions below are written as sums of monomials on purpose: evaluated with
# Intervals they give the term-by-term bounds of the tables (see the module docstring).

def _icsmc_alpha(p, c: Sequence[float]) -> list:
    """Eq. (16a): alpha = (L/c4) (C^T A - A_phi), expanded."""
    c1, c2, c3, c4, c5 = c
    return [
        -(c2 / c4) * p.L * p.k / p.m - p.k3 - (c5 * p.phi_l / c4) * p.L,
        (c1 / c4) * p.L - (c2 / c4) * p.L * p.g / p.m,
        -(c2 / c4) * p.L * p.k1 / p.m - p.k2,
        (c3 / c4) * p.L - p.R,
    ]


def _csmc_alpha(p, c: Sequence[float]) -> list:
    """Eq. (B.9): alpha = (L/c4) C^T A_z, expanded."""
    c1, c2, c3, c4 = c
    phi = p.phi_l
    return [
        -(c2 / (c4 * phi)) * p.L * p.k / p.m - p.k3 / phi,
        (c1 * phi / c4) * p.L - (c2 / c4) * p.L * p.g / p.m,
        -(c2 / c4) * p.L * p.k1 / p.m - p.k2,
        (c3 / c4) * p.L - p.R,
    ]


def _beta(p, c2: float, c4: float, F_m) -> Any:
    """Eqs. (16b)/(B.10) without Delta f: (C^T B)^-1 C^T D F_m = L c2 F_m / (c4 m)."""
    return (c2 / c4) * p.L * F_m / p.m


def _check_c(c: Sequence[float], n: int) -> list[float]:
    cc = [float(v) for v in c]
    if len(cc) != n:
        raise ValueError(f"need {n} manifold coefficients, got {len(cc)}")
    if cc[3] == 0 or not all(math.isfinite(v) for v in cc):
        raise ValueError(f"manifold coefficients must be finite with c4 != 0, got {cc}")
    return cc


def _beta_bounds(plant: PlantParams, box: _Box, c2: float, c4: float, F_m_max: float,
                 delta_f_max: float) -> tuple[float, float, float, float]:
    if not (F_m_max >= 0 and math.isfinite(F_m_max)):
        raise ValueError(f"F_m_max must be finite and >= 0, got {F_m_max!r}")
    if not (delta_f_max >= 0 and math.isfinite(delta_f_max)):
        raise ValueError(f"delta_f_max must be finite and >= 0, got {delta_f_max!r}")
    iv = _beta(box, c2, c4, Interval(0.0, F_m_max)) + Interval(-delta_f_max, delta_f_max)
    return iv.mid, iv.hi, iv.lo, float(_beta(plant, c2, c4, F_m_max))


def icsmc_bounds(plant: PlantParams, c: Sequence[float],
                 uncertainty: Uncertainty | None = None,
                 F_m_max: float = 1e-5, *, delta_f_max: float = 0.0) -> IcsmcBounds:
    """alpha, beta, gamma of eqs. (16a-c) over the uncertainty box (Table 5).

    Parameters
    ----------
    plant : PlantParams
        Nominal plant.
    c : sequence of 5 float
        Manifold c1..c5.
    uncertainty : Uncertainty, optional
        The box; default Section 4.2 (+-10 %).
    F_m_max : float, optional
        Bound of the generalized disturbance force, ``F_m in [0, F_m_max]``
        (1e-5 reproduces the tables).
    delta_f_max : float, optional
        Bound on the hysteresis estimation error ``|Delta f|`` [V] added to beta.
        The tables use 0 (sup beta from the disturbance alone).

    Returns
    -------
    IcsmcBounds
    """
    cc = _check_c(c, 5)
    unc = uncertainty if uncertainty is not None else Uncertainty()
    box = _Box(plant, unc)
    nom = _icsmc_alpha(plant, cc)
    ivs = _icsmc_alpha(box, cc)
    b_bar, b_sup, b_inf, b_nom = _beta_bounds(plant, box, cc[1], cc[3], F_m_max, delta_f_max)
    g_iv = box.L / cc[3]
    return IcsmcBounds(
        alpha_bar=_tuple4(nom),
        alpha_sup=_tuple4(v.hi for v in ivs),
        alpha_inf=_tuple4(v.lo for v in ivs),
        alpha_mid=_tuple4(v.mid for v in ivs),
        beta_bar=b_bar, beta_sup=b_sup, beta_inf=b_inf, beta_nominal=b_nom,
        gamma_bar=plant.L / cc[3], gamma_sup=g_iv.hi, gamma_inf=g_iv.lo,
    )


def csmc_bounds(plant: PlantParams, c: Sequence[float],
                uncertainty: Uncertainty | None = None,
                F_m_max: float = 1e-5, *, delta_f_max: float = 0.0) -> CsmcBounds:
    """alpha, beta, gamma, tau of eqs. (B.9-B.12) over the uncertainty box (Table 3).

    ``gamma = -(C^T B)^-1 C^T E = -(L c2 k) / (c4 m phi) - k3 / phi`` (identical to
    alpha_1), ``tau = -(C^T B)^-1 c1 = -L c1 / c4``. Parameters as in
    :func:`icsmc_bounds`, with ``c = c1..c4``.
    """
    cc = _check_c(c, 4)
    unc = uncertainty if uncertainty is not None else Uncertainty()
    box = _Box(plant, unc)
    c1, c2, _c3, c4 = cc
    nom = _csmc_alpha(plant, cc)
    ivs = _csmc_alpha(box, cc)
    b_bar, b_sup, b_inf, b_nom = _beta_bounds(plant, box, c2, c4, F_m_max, delta_f_max)

    def gamma(p):
        return -(c2 / (c4 * p.phi_l)) * p.L * p.k / p.m - p.k3 / p.phi_l

    def tau(p):
        return -(c1 / c4) * p.L

    g_iv, t_iv = gamma(box), tau(box)
    return CsmcBounds(
        alpha_bar=_tuple4(nom),
        alpha_sup=_tuple4(v.hi for v in ivs),
        alpha_inf=_tuple4(v.lo for v in ivs),
        alpha_mid=_tuple4(v.mid for v in ivs),
        beta_bar=b_bar, beta_sup=b_sup, beta_inf=b_inf, beta_nominal=b_nom,
        gamma_bar=g_iv.mid, gamma_sup=g_iv.hi, gamma_inf=g_iv.lo,
        gamma_nominal=float(gamma(plant)),
        tau_bar=t_iv.mid, tau_sup=t_iv.hi, tau_inf=t_iv.lo, tau_nominal=float(tau(plant)),
    )


# ------------------------------------------------------------------ whole design


def _plant_of(plant_preset: str | Path | PlantParams) -> PlantParams:
    if isinstance(plant_preset, PlantParams):
        return plant_preset
    return PlantParams.from_preset(plant_preset)


def design_icsmc(
    plant_preset: str | Path | PlantParams,
    poles: Sequence[complex] = PAPER_ICSMC_POLES,
    lam: float = 1e-5,
    delta: float | Sequence[float] = 0.1,
    delta_d: float = 0.1,
    uncertainty: Uncertainty | None = None,
    *,
    c4: float = 1.0,
    F_m_max: float = 1e-5,
    delta_f_max: float = 0.0,
    name: str = "icsmc_design",
    description: str | None = None,
    hysteresis_preset: str | None = None,
    hysteresis_enabled: bool = True,
    u_limit: float = 80.0,
    antiwindup: bool = True,
) -> dict[str, dict[str, Any]]:
    """A complete ICSMC design as the tables of a controller preset.

    Parameters
    ----------
    plant_preset : str, Path or PlantParams
        Plant preset name (``"paper"``), path to a plant TOML, or a :class:`PlantParams`.
    poles : sequence of 4 complex
        Sliding-mode poles [rad/s].
    lam : float
        Boundary layer thickness lambda of eqs. (22)-(23); > 0.
    delta : float or sequence of 4 float
        delta_1..4 of eq. (22); > 0.
    delta_d : float
        delta_d of eq. (23); > 0.
    uncertainty : Uncertainty, optional
        Parameter box for the bounds (default Section 4.2).
    c4, F_m_max, delta_f_max
        See :func:`manifold_coefficients` and :func:`icsmc_bounds`.
    name, description : str
        ``[controller]`` name and description.
    hysteresis_preset : str, optional
        ``[hysteresis_estimate] preset``; default the plant's ``[hysteresis] preset``.
    hysteresis_enabled : bool
        ``[hysteresis_estimate] enabled``.
    u_limit : float
        ``[output] u_limit`` in V, in (0, 80].
    antiwindup : bool
        ``[output] antiwindup``.

    Returns
    -------
    dict
        ``{"controller": ..., "manifold": ..., "bounds": ..., "gains": ...,
        "hysteresis_estimate": ..., "output": ...}`` -- exactly the schema of
        ``config/controllers/icsmc_paper.toml``; pass it to
        :func:`write_controller_toml`.
    """
    plant = _plant_of(plant_preset)
    d = [float(delta)] * 4 if np.isscalar(delta) else [float(x) for x in delta]  # type: ignore[arg-type]
    if len(d) != 4:
        raise ValueError(f"delta needs 4 entries, got {len(d)}")
    checks = [("lam", lam), ("delta_d", delta_d), *((f"delta[{i}]", x) for i, x in enumerate(d))]
    for label, v in checks:
        if not (math.isfinite(v) and v > 0):
            raise ValueError(f"{label} must be finite and > 0, got {v!r}")
    if not (0 < u_limit <= 80.0):
        raise ValueError(f"u_limit must be in (0, 80] V, got {u_limit!r}")
    c = manifold_coefficients(plant, poles, c4=c4)
    b = icsmc_bounds(plant, c, uncertainty, F_m_max, delta_f_max=delta_f_max)
    pole_txt = ", ".join(_fmt_pole(w) for w in poles)
    return {
        "controller": {
            "kind": "icsmc",
            "name": name,
            "description": description
            or f"ICSMC designed by piezoctl design on plant {plant.name!r}, "
            f"poles {{{pole_txt}}} rad/s",
            "nominal_plant": plant.name,
        },
        "manifold": {"c": [float(x) for x in c]},
        "bounds": {
            "alpha_bar": list(b.alpha_bar),
            "alpha_sup": list(b.alpha_sup),
            "beta_bar": b.beta_bar,
            "beta_sup": b.beta_sup,
            "gamma_bar": b.gamma_bar,
            "gamma_sup": b.gamma_sup,
            "gamma_inf": b.gamma_inf,
        },
        "gains": {"lambda": float(lam), "delta": d, "delta_d": float(delta_d)},
        "hysteresis_estimate": {
            "enabled": bool(hysteresis_enabled),
            "preset": hysteresis_preset or plant.hysteresis_preset or "table1",
        },
        "output": {"u_limit": float(u_limit), "antiwindup": bool(antiwindup)},
    }


def _fmt_pole(w: complex) -> str:
    w = complex(w)
    return f"{w.real:g}" if w.imag == 0 else f"{w.real:g}{w.imag:+g}j"


def _toml_ready(v: Any) -> Any:
    """Numbers as 10-significant-figure floats (a TOML float, never NaN/inf), lists and
    tuples element-wise; what :mod:`tomli_w` then writes."""
    if isinstance(v, bool) or isinstance(v, str):
        return v
    if isinstance(v, (int, float, np.floating, np.integer)):
        x = float(v)
        if not math.isfinite(x):
            raise ValueError(f"cannot write non-finite number {x!r}")
        return float(f"{x:.10g}")
    if isinstance(v, (list, tuple)):
        return [_toml_ready(x) for x in v]
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


_HEADER = """\
# ICSMC controller preset written by `piezoctl design` (piezoctl.design).
# Manifold by pole placement on eq. (31) = eq. (32); bounds by term-by-term interval
# arithmetic over the uncertainty box (docs/decisions/004-design-bounds.md):
# alpha_bar nominal, beta_bar = (sup + inf)/2 with F_m in [0, F_m_max], gamma = L/c4.
"""


def write_controller_toml(path: str | Path, design: dict[str, dict[str, Any]],
                          *, overwrite: bool = False, comment: str | None = None) -> Path:
    """Write a design from :func:`design_icsmc` as a controller TOML.

    Parameters
    ----------
    path : str or Path
        Output file (parent directories are created).
    design : dict
        The tables returned by :func:`design_icsmc`.
    overwrite : bool
        Replace an existing file (default: refuse).
    comment : str, optional
        Extra comment lines for the header.

    Returns
    -------
    Path
        The file written. It is read back with :mod:`tomllib` before returning.

    Raises
    ------
    FileExistsError
        ``path`` exists and ``overwrite`` is false.
    """
    path = Path(path)
    if path.exists() and not overwrite:
        raise FileExistsError(f"{path} exists (pass overwrite=True / --force to replace it)")
    order = ["controller", "manifold", "bounds", "gains", "hysteresis_estimate", "output"]
    unknown = set(design) - set(order)
    if unknown:
        raise ValueError(f"unknown controller tables: {sorted(unknown)}")
    import tomli_w

    head = [_HEADER.rstrip("\n")] + ["# " + ln for ln in (comment or "").splitlines()]
    doc = {table: {k: _toml_ready(v) for k, v in design[table].items()}
           for table in order if table in design}
    text = "\n".join(head) + "\n\n" + tomli_w.dumps(doc)
    tomllib.loads(text)  # never write a file that does not parse
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text, encoding="utf-8")
    return path


# --------------------------------------------------------------------------- LQR


def augmented_plant(plant: PlantParams) -> tuple[np.ndarray, np.ndarray]:
    """``(A_a, B_a)`` of the nominal linear plant (eq. 9 without f) augmented with
    ``z' = r - phi_l x1`` (state ``[x1, x2, x3, x4, z]``, r = 0 for the design)."""
    A4, B4, _ = plant.linear_model()
    A = np.zeros((5, 5))
    A[:4, :4] = A4
    A[4, 0] = -plant.phi_l
    B = np.vstack([B4, [[0.0]]])
    return A, B


def lqr_design(plant: PlantParams, q: Sequence[float], r: float, Ts: float | None = None) -> np.ndarray:
    """LQR gains ``K`` (u = -K [x1, x2, x3, x4, z]) for the augmented nominal plant.

    Parameters
    ----------
    plant : piezoctl_core.plant.PlantParams
        Nominal plant.
    q : sequence of 5 float
        Diagonal state weights on ``[x1, x2, x3, x4, z]`` (>= 0, SI units).
    r : float
        Input weight [1/V^2], > 0.
    Ts : float, optional
        None: continuous-time design (``solve_continuous_are``), what the presets use.
        Given: discrete design for the sampled loop -- zero-order hold of the plant and
        the controller's forward-rectangle integral ``z_k = z_{k-1} + Ts e_k``
        (``solve_discrete_are``).

    Returns
    -------
    numpy.ndarray
        ``K`` of shape (5,).
    """
    from scipy.linalg import expm, solve_continuous_are, solve_discrete_are

    qd = np.asarray(q, dtype=float).ravel()
    if qd.size != 5 or not np.all(np.isfinite(qd)) or np.any(qd < 0):
        raise ValueError(f"q must be 5 finite weights >= 0, got {list(qd)}")
    if not (np.isfinite(r) and r > 0):
        raise ValueError(f"r must be finite and > 0, got {r!r}")
    A, B = augmented_plant(plant)
    Q, R = np.diag(qd), np.array([[float(r)]])
    if Ts is None:
        P = solve_continuous_are(A, B, Q, R)
        return (np.linalg.solve(R, B.T @ P)).ravel()
    if not (np.isfinite(Ts) and Ts > 0):
        raise ValueError(f"Ts must be finite and > 0, got {Ts!r}")
    # ZOH of the 4-state plant; z_k = z_{k-1} + Ts (r - phi x1_k) is formed from the
    # *current* x_k, so in the state [x_k, z_{k-1}] the feedback is u_k = -K4 x_k - K5 z_k
    # = -(K4 - K5 Ts phi e1) x_k - K5 z_{k-1}: design on [x_k, z_{k-1}] and map back.
    n = 4
    M = np.zeros((n + 1, n + 1))
    M[:n, :n], M[:n, n:] = A[:n, :n], B[:n]
    E = expm(M * Ts)
    Ad, Bd = E[:n, :n], E[:n, n:]
    phi = plant.phi_l
    Aa = np.zeros((5, 5))
    Aa[:n, :n] = Ad
    Aa[4, 4] = 1.0
    Aa[4, 0] = -Ts * phi  # z_k = z_{k-1} - Ts phi x1_k (r = 0)
    Ba = np.vstack([Bd, [[0.0]]])
    P = solve_discrete_are(Aa, Ba, Q * Ts, R * Ts)
    Kp = np.linalg.solve(R * Ts + Ba.T @ P @ Ba, Ba.T @ P @ Aa).ravel()
    # u_k = -Kp[:4] x_k - Kp[4] z_{k-1} with z_{k-1} = z_k + Ts phi x1_k
    K = Kp.copy()
    K[0] = Kp[0] + Kp[4] * Ts * phi
    return K
