"""The hysteresis fits of ``piezoctl identify`` (docs/identification.md): the stop / play
operators with their width derivative, the Prandtl-Ishlinskii comparison fit with signed
weights, the refinement of the MRC slip widths, and the loop voltages compared in the
report.

Both model classes act on D = Q / (w_p l_p) through stop operators ``s_r`` of width r
(``play_r = D - s_r``):

* MRC: ``f = h_p sum_j beta_j s_{r_j}(D)``, ``beta_j >= 0`` (``e_rc,j = beta_j r_j``);
* Prandtl-Ishlinskii, as the emulated actuator is defined
  (:mod:`piezoctl_emulator.prandtl_ishlinskii`): ``k2 Q + f = h_p (w0 D + sum_j w_j
  play_{r_j}(D))`` with weights of either sign and every partial sum ``w0 + w_1 + ... +
  w_k >= 0`` (the loading curve never falls).  ``w0`` cannot be told from the plant's k2
  (both multiply Q), so the constraint is on the total slope.  In the partial sums
  ``c_k = w0 + ... + w_k`` the model is linear with box bounds ``c >= 0``:
  ``h_p (w0 D + sum_j w_j play_j) = sum_k c_k C_k`` with ``C_k = h_p (s_{k+1} - s_k)``
  (``s_0 = 0``, ``s_{n+1} = D``), a bounded least squares (:func:`scipy.optimize.lsq_linear`).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from scipy import optimize

__all__ = ["MrcRefinement", "mrc_loop", "pi_columns", "pi_loop", "pi_weights", "refine_mrc",
           "stops"]


def _play_scan(D: np.ndarray, r: np.ndarray, derivative: bool
               ) -> tuple[np.ndarray, np.ndarray | None]:
    """Play outputs (and d/dr) of the clamp chain ``p_k = clamp(p_{k-1}, D_k - r, D_k + r)``,
    ``p_-1 = 0``, by a parallel prefix scan of the clamps (they compose into clamps)."""
    A, B = D[:, None] - r, D[:, None] + r  # bounds of each step, then of each prefix
    dA = np.full(A.shape, -1, dtype=np.int8) if derivative else None
    dB = np.full(A.shape, 1, dtype=np.int8) if derivative else None
    off = 1
    while off < D.size:
        # prefix i := (the steps since i - off) after (prefix i - off): the earlier
        # prefix's bounds clamped into the later steps' bounds
        Af, Bf, Ag, Bg = A[:-off], B[:-off], A[off:], B[off:]
        A_new = np.minimum(np.maximum(Af, Ag), Bg)
        B_new = np.minimum(np.maximum(Bf, Ag), Bg)
        if dA is not None and dB is not None:
            # which bound each new bound is (Ag <= Bg: the two cases exclude each other)
            dA_new, dB_new = dA[:-off].copy(), dB[:-off].copy()
            dAg, dBg = dA[off:], dB[off:]
            np.copyto(dA_new, dAg, where=Af < Ag)
            np.copyto(dA_new, dBg, where=Af > Bg)
            np.copyto(dB_new, dAg, where=Bf < Ag)
            np.copyto(dB_new, dBg, where=Bf > Bg)
            dA[off:], dB[off:] = dA_new, dB_new
        A[off:], B[off:] = A_new, B_new
        off *= 2
    p = np.minimum(np.maximum(0.0, A), B)
    if dA is None or dB is None:
        return p, None
    dp = np.zeros(A.shape)
    np.copyto(dp, dA, where=A > 0.0)
    np.copyto(dp, dB, where=B < 0.0)
    return p, dp


def stops(D: np.ndarray, widths: Sequence[float], derivative: bool = False
          ) -> tuple[np.ndarray, np.ndarray | None]:
    """Stop operators of several widths on one sequence, from the virgin state.

    The play ``p_k = min(max(p_{k-1}, D_k - r), D_k + r)`` (``p_-1 = 0``; the stop is
    ``D - p``) is rate independent: at the last sample of each monotone run of D it equals
    the play of the subsequence of those turning points, computed by a parallel prefix
    scan (clamps compose into clamps: ``clamp(clamp(x, a1, b1), a2, b2) = clamp(x,
    clamp(a1, a2, b2), clamp(b1, a2, b2))``); inside a rising run it is
    ``max(p_turn, D_k - r)`` (falling: ``min(p_turn, D_k + r)``) from the previous turning
    point's ``p_turn``.  No Python loop over samples; min and max only select, so each play
    value is exactly one of the ``D_j +- r`` (or 0).

    Parameters
    ----------
    D : ndarray, shape (n,)
        Input sequence.
    widths : sequence of float
        Widths r_j >= 0.
    derivative : bool, optional
        Also return ``d s_{r_j} / d r_j``: +-1 while the element last slipped at +-r,
        0 from the virgin state until it first slips.

    Returns
    -------
    S : ndarray, shape (n, m)
        ``S[:, j] = s_{r_j}(D)``.
    dS : ndarray, shape (n, m) or None
    """
    D = np.asarray(D, dtype=float)
    r = np.asarray(widths, dtype=float)
    n = D.size
    step = np.sign(np.diff(D, prepend=0.0))
    nz = np.flatnonzero(step)
    if nz.size == 0:  # D = 0 throughout
        S = np.zeros((n, r.size))
        return S, (np.zeros_like(S) if derivative else None)
    # a flat step continues the run before it (leading flat steps: the first run's sign)
    step = step[nz[np.maximum(np.searchsorted(nz, np.arange(n), side="right") - 1, 0)]]
    turn = np.flatnonzero(np.r_[step[1:] != step[:-1], True])  # last sample of each run
    P, dP = _play_scan(D[turn], r, derivative)
    # each sample's previous turning point (-1: the virgin state p = 0)
    prev = np.searchsorted(turn, np.arange(n), side="left") - 1
    first = prev < 0
    Pp = P[np.maximum(prev, 0)]
    Pp[first] = 0.0
    up = (step > 0)[:, None]
    lo, hi = D[:, None] - r, D[:, None] + r
    p = np.where(up, np.maximum(Pp, lo), np.minimum(Pp, hi))
    S = D[:, None] - p
    if dP is None:
        return S, None
    dPp = dP[np.maximum(prev, 0)]
    dPp[first] = 0.0
    dp = np.where(up, np.where(lo > Pp, -1.0, dPp), np.where(hi < Pp, 1.0, dPp))
    return S, -dp


def pi_columns(D: np.ndarray, S: np.ndarray, h_p: float) -> np.ndarray:
    """Columns of the partial sums c_0..c_n: ``h_p (s_{k+1} - s_k)`` with ``s_0 = 0``,
    ``s_{n+1} = D`` (``S`` from :func:`stops` on increasing widths).

    Parameters
    ----------
    D : numpy.ndarray
        Electric displacement [C/m^2] per sample.
    S : numpy.ndarray
        The stop operators of ``D`` (:func:`stops`), one column per width.
    h_p : float
        Patch thickness [m].
    """
    full = np.column_stack([np.zeros(D.size), S, D])
    return h_p * np.diff(full, axis=1)


def pi_weights(c: np.ndarray) -> tuple[float, np.ndarray]:
    """``w0`` and the play weights ``w_j = c_j - c_{j-1}`` from the partial sums c."""
    c = np.asarray(c, dtype=float)
    return float(c[0]), np.diff(c)


def pi_loop(Q: np.ndarray, area: float, h_p: float, k2: float, widths: Sequence[float],
            weights: Sequence[float]) -> np.ndarray:
    """``k2 Q + h_p sum_j w_j play_{r_j}(D)`` along Q, from the virgin state [V].

    Parameters
    ----------
    Q : numpy.ndarray
        Charge [C] per sample.
    area : float
        Patch electrode area [m^2] (D = Q / area).
    h_p : float
        Patch thickness [m].
    k2 : float
        The linear slope [V/C].
    widths : sequence of float
        The play operators' widths [C/m^2].
    weights : sequence of float
        Their weights.
    """
    D = np.asarray(Q, dtype=float) / area
    S, _ = stops(D, widths)
    return k2 * Q + h_p * ((D[:, None] - S) @ np.asarray(weights, dtype=float))


def mrc_loop(Q: np.ndarray, area: float, h_p: float, k2: float, beta: Sequence[float],
             e_rc: Sequence[float]) -> np.ndarray:
    """``k2 Q + h_p sum_j beta_j s_{e_rc,j / beta_j}(D)`` along Q, from the virgin state [V].

    Parameters
    ----------
    Q : numpy.ndarray
        Charge [C] per sample.
    area : float
        Patch electrode area [m^2] (D = Q / area).
    h_p : float
        Patch thickness [m].
    k2 : float
        The linear slope [V/C].
    beta : sequence of float
        The MRC elements' weights.
    e_rc : sequence of float
        Their coercive fields [V/m].
    """
    b = np.asarray(beta, dtype=float)
    if b.size == 0:
        return k2 * np.asarray(Q, dtype=float)
    D = np.asarray(Q, dtype=float) / area
    S, _ = stops(D, np.asarray(e_rc, dtype=float) / b)
    return k2 * Q + h_p * (S @ b)


@dataclass
class MrcRefinement:
    """The refined electrical fit: linear terms (L, R, k2, k3/phi), beta, slip widths r
    (ordered), the residual RMS before and after, and the solver's evaluation count."""

    lin: np.ndarray
    beta: np.ndarray
    widths: np.ndarray
    rms_start: float
    rms: float
    nfev: int


def refine_mrc(X_lin: np.ndarray, b: np.ndarray, D_runs: Sequence[np.ndarray],
               process: Callable[[np.ndarray], np.ndarray], h_p: float,
               lin0: np.ndarray, beta0: np.ndarray, widths0: np.ndarray,
               max_nfev: int = 40, max_rows: int = 12000) -> MrcRefinement:
    """Refine the MRC elements of the grid fit: nonlinear least squares over the linear
    terms, ``beta >= 0`` and the slip widths jointly (:func:`scipy.optimize.least_squares`,
    bounded trust region, analytic Jacobian).

    The widths are kept ordered by fitting their increments ``delta_j >= 0``
    (``r_j = delta_1 + ... + delta_j``).  The residual is the electrical equation's
    (``X_lin lin + sum_j beta_j h_p process(s_{r_j}(D)) - b``), the stop columns built
    exactly as the grid fit builds them (at full rate, then decimated).

    Parameters
    ----------
    X_lin : ndarray, shape (N, 4)
        Columns Q'', Q', Q, y of all runs (processed, stacked).
    b : ndarray, shape (N,)
        V of all runs (processed, stacked).
    D_runs : sequence of ndarray
        D = Q / area of each run, raw (the stop operators run on it).
    process : callable
        One run's raw columns (n, m) -> their processed rows (the filter and the slice of
        the central differences); stacked in run order they align with ``X_lin``.
    h_p : float
        Patch thickness [m].
    lin0, beta0, widths0 : ndarray
        Start: the grid fit's linear terms, its kept beta and their widths (increasing).
    max_nfev : int, optional
        Most residual evaluations.
    max_rows : int, optional
        The rows are decimated (every k-th, k the smallest giving at most this many) for
        the refinement only: the widths are 2n unknowns, a few ten thousand equations pin
        them, and the trust-region step's SVD is linear in the rows.

    Returns
    -------
    MrcRefinement
    """
    n = beta0.size
    widths0 = np.asarray(widths0, dtype=float)
    delta0 = np.diff(np.r_[0.0, widths0])
    tiny = 1e-6 * float(widths0[-1])
    dec = max(1, int(np.ceil(b.size / max_rows)))
    X_lin, b = X_lin[::dec], b[::dec]
    cache: dict[bytes, tuple[np.ndarray, np.ndarray]] = {}

    def cols(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        key = p.tobytes()
        if key not in cache:
            r = np.cumsum(p[4 + n:])
            S_parts, dS_parts = [], []
            for D in D_runs:
                S, dS = stops(D, r, derivative=True)
                S_parts.append(process(S))
                dS_parts.append(process(dS))
            cache.clear()
            cache[key] = (h_p * np.vstack(S_parts)[::dec], h_p * np.vstack(dS_parts)[::dec])
        return cache[key]

    def resid(p: np.ndarray) -> np.ndarray:
        S, _ = cols(p)
        return X_lin @ p[:4] + S @ p[4:4 + n] - b

    def jac(p: np.ndarray) -> np.ndarray:
        S, dS = cols(p)
        J_r = dS * p[4:4 + n]  # d resid / d r_j
        J_delta = np.cumsum(J_r[:, ::-1], axis=1)[:, ::-1]  # r_j = sum_{i<=j} delta_i
        return np.hstack([X_lin, S, J_delta])

    p0 = np.r_[lin0, np.maximum(beta0, 0.0), np.maximum(delta0, tiny)]
    lo = np.r_[np.full(4, -np.inf), np.zeros(n), np.full(n, tiny)]
    r0 = resid(p0)
    sol = optimize.least_squares(resid, p0, jac=jac, bounds=(lo, np.full(p0.size, np.inf)),
                                 method="trf", x_scale="jac", max_nfev=max_nfev)
    rms0 = float(np.sqrt(np.mean(r0**2)))
    rms = float(np.sqrt(np.mean(sol.fun**2)))
    if not rms < rms0:  # never worse than the start
        sol.x, rms = p0, rms0
    return MrcRefinement(sol.x[:4], sol.x[4:4 + n], np.cumsum(sol.x[4 + n:]), rms0, rms,
                         int(sol.nfev))
