"""The linear models of a plant (eq. (10)): the design model, mode 1, and the whole beam.

Both take a :class:`piezoctl_core.plant.PlantParams` (or anything with its fields); numpy
is imported here only, where the matrices are built (the loader of
:mod:`piezoctl_core.plant` needs none).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import numpy as np

__all__ = ["linear_model", "modal_linear_model", "residual_design_params"]


def linear_model(p: Any, k2_extra: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """State-space matrices of eq. (10) -- the linear part of eq. (8) -- in SI units.

    State ``x = [q, q', Q, Q']``; ``x' = A x + B V + D F_m``.

    Parameters
    ----------
    p : PlantParams
        Or anything with ``m, g, k, k1, k2, k3, L, R``.
    k2_extra : float, optional
        Added to ``k2`` in the Q column (the emulator folds in the hysteresis slope at
        the origin); default 0: the hysteresis is left out (an input f(Q)).

    Returns
    -------
    A : numpy.ndarray, shape (4, 4)
    B : numpy.ndarray, shape (4, 1)
        Input matrix of V, ``[0, 0, 0, 1/L]^T``.
    D : numpy.ndarray, shape (4, 1)
        Input matrix of F_m, ``[0, 1/m, 0, 0]^T``.
    """
    import numpy as np

    k2 = p.k2 + k2_extra
    A = np.array([
        [0.0, 1.0, 0.0, 0.0],
        [-p.k / p.m, -p.g / p.m, -p.k1 / p.m, 0.0],
        [0.0, 0.0, 0.0, 1.0],
        [-p.k3 / p.L, 0.0, -k2 / p.L, -p.R / p.L],
    ])
    B = np.array([[0.0], [0.0], [0.0], [1.0 / p.L]])
    D = np.array([[0.0], [1.0 / p.m], [0.0], [0.0]])
    return A, B, D


def modal_linear_model(p: Any, k2_extra: float = 0.0
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The linear part of the multi-mode beam (every mode of ``p.modes``), SI units.

    State ``[q_1, q_1', ..., q_N, q_N', Q, Q']`` (mode 1 is ``[plant]``), ``x' = A x + B V +
    D F_m``, outputs ``[tip, Q] = C x`` with ``tip = sum_i phi_l_i q_i``. The disturbance
    ``F_m`` is mode 1's generalized force, a force at the tip: mode i gets
    ``F_m * phi_l_i / phi_l_1``. For a single-mode plant ``A, B, D`` are those of
    :func:`linear_model`.

    Parameters
    ----------
    p : PlantParams
        The plant (its ``modes`` may be empty).
    k2_extra : float, optional
        Added to ``k2`` (a hysteresis slope), as in :func:`linear_model`.

    Returns
    -------
    A : numpy.ndarray, shape (2N+2, 2N+2)
    B : numpy.ndarray, shape (2N+2, 1)
    D : numpy.ndarray, shape (2N+2, 1)
    C : numpy.ndarray, shape (2, 2N+2)
        Rows: tip displacement [m], charge [C].
    """
    import numpy as np

    modes = [(p.m, p.g, p.k, p.k1, p.k3, p.phi_l), *((md.m, md.g, md.k, md.k1, md.k3, md.phi_l)
                                                      for md in getattr(p, "modes", ()))]
    n = len(modes)
    iq, ii = 2 * n, 2 * n + 1
    A = np.zeros((2 * n + 2, 2 * n + 2))
    D = np.zeros((2 * n + 2, 1))
    C = np.zeros((2, 2 * n + 2))
    phi1 = p.phi_l
    for i, (m, g, k, k1, k3, phi) in enumerate(modes):
        A[2 * i, 2 * i + 1] = 1.0
        A[2 * i + 1, 2 * i] = -k / m
        A[2 * i + 1, 2 * i + 1] = -g / m
        A[2 * i + 1, iq] = -k1 / m
        A[ii, 2 * i] = -k3 / p.L
        D[2 * i + 1, 0] = (phi / phi1) / m if i else 1.0 / m
        C[0, 2 * i] = phi
    A[iq, ii] = 1.0
    A[ii, iq] = -(p.k2 + k2_extra) / p.L
    A[ii, ii] = -p.R / p.L
    B = np.zeros((2 * n + 2, 1))
    B[ii, 0] = 1.0 / p.L
    C[1, iq] = 1.0
    return A, B, D, C


def residual_design_params(p: Any) -> Any:
    """Mode 1 with the higher modes' quasi-static (residual) compliance folded in.

    The design model of a multi-mode beam: one mode (the structure every law and observer
    is built on), its frequency ``sqrt(k/m)`` and damping unchanged, its couplings ``k1``
    and ``k3`` rescaled so that the static tip per charge and the static back-coupling
    voltage per charge are the whole beam's::

        phi_l k1' / k = sum_i phi_l_i k1_i / k_i      (static tip per charge, sign -)
        k3' k1' / k   = sum_i k3_i k1_i / k_i          (static back-coupling V per C)

    Below mode 2 the higher modes respond quasi-statically (their static deflection is
    what a one-mode inverse misses), so the rescaled mode is the beam's response up to
    mode 1 with the residual modes' DC share; above mode 2 it is not the beam.

    Parameters
    ----------
    p : PlantParams
        The plant. Without higher modes it is returned unchanged (the same object).

    Returns
    -------
    PlantParams
        A single-mode plant (``modes = ()``) with the corrected ``k1``, ``k3``; every other
        field (name, source, hysteresis) as ``p``'s.
    """
    import dataclasses

    modes = tuple(getattr(p, "modes", ()))
    if not modes:
        return p
    s_tip = p.phi_l * p.k1 / p.k + sum(md.phi_l * md.k1 / md.k for md in modes)
    s_back = p.k3 * p.k1 / p.k + sum(md.k3 * md.k1 / md.k for md in modes)
    k1 = s_tip * p.k / p.phi_l
    k3 = s_back * p.k / k1
    return dataclasses.replace(p, k1=k1, k3=k3, modes=())
