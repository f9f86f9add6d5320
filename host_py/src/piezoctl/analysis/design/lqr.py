"""LQR with integral action for the augmented nominal plant (continuous or sampled Riccati).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from piezoctl_core.plant import PlantParams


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
        raise ValueError(f"q must be 5 finite weights >= 0, got {[float(x) for x in qd]}")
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
