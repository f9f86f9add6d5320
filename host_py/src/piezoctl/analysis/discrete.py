"""Zero-order-hold discretisation, cached: the one both the design's noise loop
(:mod:`piezoctl.analysis.design.noise`) and the robust check's modal loop
(:mod:`piezoctl.analysis.robust`) call, kept below both so that neither imports the other
for it."""

from __future__ import annotations

from typing import Any

import numpy as np
import scipy.linalg as sla

#: ZOH discretisations already computed, by (A, B, Ts) bytes: ``design --auto`` closes the
#: same corner plants with every candidate (and with each operating point), and the expm
#: was most of its time on a beam with higher modes. Same input, same bits.
_ZOH_CACHE: dict[tuple[Any, ...], tuple[np.ndarray, np.ndarray]] = {}


def zoh(A: np.ndarray, B: np.ndarray, Ts: float) -> tuple[np.ndarray, np.ndarray]:
    """``(Ad, Bd)`` of ``dx/dt = A x + B u`` held over ``Ts`` (the block exponential).

    Parameters
    ----------
    A, B : ndarray
        The continuous system.
    Ts : float
        The sample period [s].
    """
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float)
    key = (A.shape, B.shape, A.tobytes(), B.tobytes(), float(Ts))
    hit = _ZOH_CACHE.get(key)
    if hit is not None:
        return hit[0].copy(), hit[1].copy()
    n = A.shape[0]
    M = np.zeros((n + B.shape[1], n + B.shape[1]))
    M[:n, :n], M[:n, n:] = A, B
    E = sla.expm(M * Ts)
    if len(_ZOH_CACHE) >= 4096:
        _ZOH_CACHE.clear()
    _ZOH_CACHE[key] = (E[:n, :n].copy(), E[:n, n:].copy())
    return E[:n, :n], E[:n, n:]
