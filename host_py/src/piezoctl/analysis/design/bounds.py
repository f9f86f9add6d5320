"""alpha, beta, gamma (and tau) over the uncertainty box: Tables 5 (ICSMC) and 3 (CSMC),
term by term (see the package docstring for the conventions).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from piezoctl_core.plant import PlantParams

from .uncertainty import Interval, Uncertainty, _Box


def _tuple4(xs) -> tuple[float, float, float, float]:
    return tuple(float(x) for x in xs)  # type: ignore[return-value]


@dataclass(frozen=True)
class SlidingBounds:
    """The alpha, beta and gamma bounds both sliding-mode designs compute (ICSMC's
    Table 5 and CSMC's Table 3 share the names; what ``*_bar`` is differs: see
    :class:`IcsmcBounds`, :class:`CsmcBounds`).

    Attributes
    ----------
    alpha_bar, alpha_sup, alpha_inf, alpha_mid : tuple of 4 float
    beta_bar, beta_sup, beta_inf, beta_nominal : float
    gamma_bar, gamma_sup, gamma_inf : float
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
class IcsmcBounds(SlidingBounds):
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


@dataclass(frozen=True)
class CsmcBounds(SlidingBounds):
    """Bounds of eqs. (B.9-B.12) over the uncertainty box (the entries of Table 3).

    ``alpha_bar`` is nominal, ``beta_bar`` the one-sided-disturbance midpoint,
    ``gamma_bar`` and ``tau_bar`` midpoints (``gamma_nominal``, ``tau_nominal`` are
    the nominal values).
    """

    gamma_nominal: float
    tau_bar: float
    tau_sup: float
    tau_inf: float
    tau_nominal: float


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


def _alpha_beta(nom: Sequence[float], ivs: Sequence[Interval],
                beta: tuple[float, float, float, float]) -> dict[str, Any]:
    """The alpha and beta fields of :class:`SlidingBounds`: nominal alpha, its interval
    bounds and midpoints, and ``beta`` as :func:`_beta_bounds` returns it."""
    b_bar, b_sup, b_inf, b_nom = beta
    return dict(alpha_bar=_tuple4(nom), alpha_sup=_tuple4(v.hi for v in ivs),
                alpha_inf=_tuple4(v.lo for v in ivs), alpha_mid=_tuple4(v.mid for v in ivs),
                beta_bar=b_bar, beta_sup=b_sup, beta_inf=b_inf, beta_nominal=b_nom)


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
    g_iv = box.L / cc[3]
    return IcsmcBounds(
        **_alpha_beta(nom, ivs, _beta_bounds(plant, box, cc[1], cc[3], F_m_max, delta_f_max)),
        gamma_bar=plant.L / cc[3], gamma_sup=g_iv.hi, gamma_inf=g_iv.lo,
    )


def csmc_bounds(plant: PlantParams, c: Sequence[float],
                uncertainty: Uncertainty | None = None,
                F_m_max: float = 1e-5, *, delta_f_max: float = 0.0) -> CsmcBounds:
    """alpha, beta, gamma, tau of eqs. (B.9-B.12) over the uncertainty box (Table 3).

    ``gamma = -(C^T B)^-1 C^T E = -(L c2 k) / (c4 m phi) - k3 / phi`` (identical to
    alpha_1), ``tau = -(C^T B)^-1 c1 = -L c1 / c4``. Parameters as in
    :func:`icsmc_bounds`, with ``c = c1..c4``.

    Parameters
    ----------
    plant : PlantParams
        Nominal plant.
    c : sequence of 4 float
        Manifold c1..c4.
    uncertainty : Uncertainty, optional
        The box; default Section 4.2 (+-10 %).
    F_m_max : float, optional
        Bound of the generalized disturbance force, ``F_m in [0, F_m_max]`` (1e-5
        reproduces the tables).
    delta_f_max : float, optional
        Bound on the hysteresis estimation error ``|Delta f|`` [V] added to beta.
    """
    cc = _check_c(c, 4)
    unc = uncertainty if uncertainty is not None else Uncertainty()
    box = _Box(plant, unc)
    c1, c2, _c3, c4 = cc
    nom = _csmc_alpha(plant, cc)
    ivs = _csmc_alpha(box, cc)
    beta = _beta_bounds(plant, box, c2, c4, F_m_max, delta_f_max)

    def gamma(p):
        return -(c2 / (c4 * p.phi_l)) * p.L * p.k / p.m - p.k3 / p.phi_l

    def tau(p):
        return -(c1 / c4) * p.L

    g_iv, t_iv = gamma(box), tau(box)
    return CsmcBounds(
        **_alpha_beta(nom, ivs, beta),
        gamma_bar=g_iv.mid, gamma_sup=g_iv.hi, gamma_inf=g_iv.lo,
        gamma_nominal=float(gamma(plant)),
        tau_bar=t_iv.mid, tau_sup=t_iv.hi, tau_inf=t_iv.lo, tau_nominal=float(tau(plant)),
    )
