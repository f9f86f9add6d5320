"""Sliding manifolds by pole placement: ICSMC/IVSC (eqs. 12, 29-33) and CSMC (eq. B.4).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from piezoctl_core.plant import PlantParams

#: Manifold poles of Tables 4 and 5 (IVSC and ICSMC share c1..c5), rad/s.
PAPER_ICSMC_POLES: tuple[float, ...] = (-4.0, -80.0, -1500.0, -2000.0)


#: Manifold poles that reproduce Table 3 (CSMC), rad/s.
PAPER_CSMC_POLES: tuple[float, ...] = (-1000.0, -1000.0, -1500.0)


def fmt_pole(w: complex) -> str:
    """A pole as written in messages and file descriptions: ``-4`` or ``-3+4j`` (plain
    numbers, never a NumPy scalar's repr)."""
    w = complex(w)
    return f"{w.real:g}" if w.imag == 0 else f"{w.real:g}{w.imag:+g}j"


def _fmt_poles(w: np.ndarray) -> str:
    return "{" + ", ".join(fmt_pole(x) for x in w) + "} rad/s"


def _poly_from_poles(poles: Sequence[complex], n: int) -> np.ndarray:
    """sigma_1..sigma_n of prod (s - w_i) = s^n + sigma_1 s^(n-1) + ... (eq. 32)."""
    w = np.asarray(poles, dtype=complex).ravel()
    if w.size != n:
        raise ValueError(f"need {n} poles, got {w.size}")
    if not np.all(np.isfinite(w)):
        raise ValueError(f"poles must be finite, got {_fmt_poles(w)}")
    if np.any(w.real >= 0):
        raise ValueError(f"poles must have negative real parts, got {_fmt_poles(w)}")
    if not np.allclose(np.sort_complex(w), np.sort_complex(w.conj()), rtol=1e-12, atol=0):
        raise ValueError(f"complex poles must come in conjugate pairs, got {_fmt_poles(w)}")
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

    Parameters
    ----------
    plant : PlantParams
        Nominal plant.
    poles : sequence of complex
        The three sliding-mode poles [rad/s].
    c4 : float, optional
        The scale of the manifold (c4, the Qdot coefficient).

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
    """A_sm of eq. (29): the dynamics of ``[x1, x2, x3, z]`` on ``s = 0`` (c = c1..c5).

    Parameters
    ----------
    plant : PlantParams
        Nominal plant.
    c : sequence of float
        Manifold c1..c5.
    """
    c1, c2, c3, c4, c5 = (float(v) for v in c)
    m = plant.m
    return np.array([
        [0.0, 1.0, 0.0, 0.0],
        [-plant.k / m, -plant.g / m, -plant.k1 / m, 0.0],
        [-c1 / c4, -c2 / c4, -c3 / c4, -c5 / c4],
        [-plant.phi_l, 0.0, 0.0, 0.0],
    ])


def csmc_sliding_matrix(plant: PlantParams, c: Sequence[float]) -> np.ndarray:
    """Dynamics of ``[phi x1, x2, x3]`` on the CSMC manifold ``s = 0`` (r_d = 0).

    Parameters
    ----------
    plant : PlantParams
        Nominal plant.
    c : sequence of float
        Manifold c1..c4.
    """
    c1, c2, c3, c4 = (float(v) for v in c)
    m, phi = plant.m, plant.phi_l
    return np.array([
        [0.0, phi, 0.0],
        [-plant.k / (m * phi), -plant.g / m, -plant.k1 / m],
        [-c1 / c4, -c2 / c4, -c3 / c4],
    ])
