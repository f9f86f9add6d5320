"""The linearized chain of :mod:`piezoctl.analysis.robust_chain`: the discrete closed loop with the
observer and the amplifier (:func:`chain_matrix`), the C observer's Jacobian
(:func:`observer_jacobian`) and the operating points it is taken at.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from scipy.linalg import expm

__all__ = ["chain_matrix", "observer_jacobian"]


def observer_jacobian(obs_factory: Callable[[], Any], x_op: Sequence[float],
                      y_op: Sequence[float], u_op: float
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """One correct + predict of the C observer, linearized by central differences at the
    prior ``x_op``, the readings ``y_op`` and the command ``u_op``.

    Parameters
    ----------
    obs_factory : callable
        ``obs_factory() -> observer``, a fresh C observer per evaluation.
    x_op : sequence of float
        The prior estimate [q, qdot, Q, Qdot] of the operating point.
    y_op : sequence of float
        The readings [tip m, charge C, current A].
    u_op : float
        The command [V].

    Returns
    -------
    (Px, Py, Mx, My, Mu)
        ``x+ = Px xm + Py y`` (the corrected estimate the controller gets) and
        ``xm' = Mx xm + My y + Mu u`` (the next prior), as (4,4), (4,3), (4,4), (4,3), (4,).
    """
    x_op, y_op = [float(v) for v in x_op], [float(v) for v in y_op]
    obs = obs_factory()

    def step(xm: list[float], y: list[float], u: float) -> tuple[np.ndarray, np.ndarray]:
        obs.reset(xm)
        xp = np.array(obs.correct(y).x)
        obs.predict(u)
        return xp, np.array(obs.state)

    hx = [1e-9, 1e-7, 1e-12, 1e-10]
    hy = [1e-10, 1e-12, 1e-10]
    Px, Mx = np.zeros((4, 4)), np.zeros((4, 4))
    Py, My = np.zeros((4, 3)), np.zeros((4, 3))
    for i, h in enumerate(hx):
        a, b = list(x_op), list(x_op)
        a[i] += h
        b[i] -= h
        (pa, ma), (pb, mb) = step(a, y_op, u_op), step(b, y_op, u_op)
        Px[:, i], Mx[:, i] = (pa - pb) / (2 * h), (ma - mb) / (2 * h)
    for i, h in enumerate(hy):
        a, b = list(y_op), list(y_op)
        a[i] += h
        b[i] -= h
        (pa, ma), (pb, mb) = step(x_op, a, u_op), step(x_op, b, u_op)
        Py[:, i], My[:, i] = (pa - pb) / (2 * h), (ma - mb) / (2 * h)
    hu = 1e-6
    Mu = (step(x_op, y_op, u_op + hu)[1] - step(x_op, y_op, u_op - hu)[1]) / (2 * hu)
    return Px, Py, Mx, My, Mu


def chain_matrix(A: np.ndarray, B: np.ndarray, Ts: float, phi_l: float, Cm: np.ndarray,
                 Jx: np.ndarray, Jz: float, obs_jac: tuple[np.ndarray, ...],
                 amp_a: float = 0.0, amp_gain: float = 1.0, delay: int = 0,
                 sections: Sequence[Sequence[float]] | None = None) -> np.ndarray:
    """The linearized discrete chain, square in ``[x_k, z_{k-1}, xm_k, v_{k-1}, u_{k-1} ..
    u_{k-d}, w_k]`` (``w``: the filter stage's states, with ``sections``).

    Per period: ``y = Cm x``; ``x+ = Px xm + Py y``; ``u = Jx x+ + Jz z_{k-1}``; ``z_k =
    z_{k-1} - Ts phi_l x+_0``; ``xm' = Mx xm + My y + Mu u``; the amplifier gets ``u_a =
    u_{k-d}`` and applies ``v_k = a v_{k-1} + (1 - a) g u_a`` (ZOH over the period);
    ``x' = Ad x + Bd v_k``.

    Parameters
    ----------
    A, B : ndarray
        The plant's continuous linear model (n x n, n x 1: 4 states, or a beam with higher
        modes, :func:`piezoctl_core.plant_model.modal_linear_model`).
    Ts, phi_l : float
    Cm : ndarray, shape (3, n)
        The readings per state (tip, charge with its gain error, current).
    Jx, Jz
        The controller's Jacobian (:func:`piezoctl.analysis.robust.controller_jacobian`).
    obs_jac : tuple
        :func:`observer_jacobian`.
    amp_a, amp_gain : float
        The amplifier's pole ``exp(-2 pi f_bw Ts)`` (0: no bandwidth limit) and gain.
    delay : int
        Whole periods of command delay.
    sections : sequence of Section, optional
        The law's filter stage on the command (``Jx, Jz`` then the law's without it):
        the observer, the queue and the amplifier get its output.

    Returns
    -------
    ndarray
    """
    from piezoctl.analysis.robust import filter_state_space

    Px, Py, Mx, My, Mu = obs_jac
    n, d = A.shape[0], int(delay)
    M = np.zeros((n + 1, n + 1))
    M[:n, :n], M[:n, n:] = A, B
    E = expm(M * Ts)
    Ad, Bd = E[:n, :n], E[:n, n]
    Af, Bf, Cf, Df = filter_state_space(sections or [])
    nf = Af.shape[0]
    N = n + 1 + 4 + 1 + d + nf
    ix, iz, im, iv, iq = slice(0, n), n, slice(n + 1, n + 5), n + 5, n + 6
    iw = slice(n + 6 + d, N)
    # u_k as a row over the state: Jx (Px xm + Py Cm x) + Jz z
    urow = np.zeros(N)
    urow[ix] = Jx @ Py @ Cm
    urow[im] = Jx @ Px
    urow[iz] = Jz
    xp0 = np.zeros(N)  # x+_0 as a row
    xp0[ix] = (Py @ Cm)[0]
    xp0[im] = Px[0]
    law = urow
    if nf:  # the stage: u = Cf w + Df u_law
        urow = Df * law
        urow[iw] += Cf
    ua = urow if d == 0 else np.eye(N)[iq + d - 1]
    vrow = amp_a * np.eye(N)[iv] + (1.0 - amp_a) * amp_gain * ua
    cl = np.zeros((N, N))
    cl[ix] = Ad @ np.eye(N)[ix] + np.outer(Bd, vrow)
    cl[iz] = np.eye(N)[iz] - Ts * phi_l * xp0
    cl[im] = Mx @ np.eye(N)[im] + (My @ Cm) @ np.eye(N)[ix] + np.outer(Mu, urow)
    cl[iv] = vrow
    if d:
        cl[iq] = urow
        for i in range(1, d):
            cl[iq + i, iq + i - 1] = 1.0
    if nf:
        cl[iw] = np.outer(Bf, law)
        cl[iw, iw] += Af
    return cl


def _operating_points(ctrl_factory: Callable[[], Any], obs_factory: Callable[[], Any],
                      params: Any, Cm: np.ndarray, levels: Sequence[float]
                      ) -> list[tuple[float, np.ndarray, float, tuple[np.ndarray, ...]]]:
    """``(r, Jx, Jz, observer Jacobian)`` at the origin and at the rest state of each level."""
    from piezoctl.analysis.robust import controller_jacobian, equilibrium_state

    out = []
    for r in (0.0, *(float(v) for v in levels if v)):
        x_op = equilibrium_state(params, r) if r else [0.0] * 4
        Jx, Jz = controller_jacobian(ctrl_factory, x_op=x_op if r else None, r_op=r)
        c = ctrl_factory()
        u_op = float(c.step(x_op, r).u) if r else 0.0
        out.append((r, Jx, Jz, observer_jacobian(obs_factory, x_op, Cm @ np.array(x_op),
                                                 u_op)))
    return out
