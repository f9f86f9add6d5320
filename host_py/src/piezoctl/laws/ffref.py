"""The reference the feedforward ICSMC (kind ``icsmc_ff``) follows, with its first four
derivatives, from the experiment's reference description.

The C law does not differentiate (``controller_c/include/pz/pz_icsmc.h``): the host gives
it ``r_f, r_f', r_f'', r_f''', r_f''''`` every step. ``r_f`` is the experiment's reference
made four times differentiable and equal to it except for ``smooth_s`` after a jump or
the start of a sine (a raw jump asks the inverse for infinite derivatives, and makes the
error feedback kick: on ``paper_strong`` the unsmoothed 10 um step and the 5 Hz sine
start drive the ``--auto`` design into saturation it does not recover from). It is a
pure function of time, so the Python loop and the C batch engine see the same numbers.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

__all__ = ["N_FF", "SMOOTH_S", "feedforward_reference", "feedforward_series"]

#: Entries of the feedforward reference: r_f and its derivatives 1..4.
N_FF = 5
#: Default time over which a jump or the start of a sine is smoothed [s].
SMOOTH_S = 0.02
# S(u) = u^5 (126 - 420 u + 540 u^2 - 315 u^3 + 70 u^4): 0 -> 1 on [0, 1], its derivatives
# 1..4 zero at both ends, so r_f stays C^4 through a transition.
_S = (0.0, 0.0, 0.0, 0.0, 0.0, 126.0, -420.0, 540.0, -315.0, 70.0)
_BINOM = ((1,), (1, 1), (1, 2, 1), (1, 3, 3, 1), (1, 4, 6, 4, 1))


def _smooth(tau: float, T: float) -> list[float]:
    """S(tau / T) and its first four derivatives with respect to time."""
    c = list(_S)
    out = []
    for j in range(N_FF):
        acc = 0.0
        for a in reversed(c):
            acc = acc * (tau / T) + a
        out.append(acc / T**j)
        c = [i * a for i, a in enumerate(c)][1:]
    return out


def _flat(r: float) -> tuple[float, float, float, float, float]:
    return (r, 0.0, 0.0, 0.0, 0.0)


def _jump(t: float, tj: float, before: float, after: float, T: float
          ) -> tuple[float, float, float, float, float] | None:
    if not (T > 0 and 0.0 <= t - tj < T):
        return None
    s = _smooth(t - tj, T)
    d = after - before
    return (before + d * s[0], d * s[1], d * s[2], d * s[3], d * s[4])


def feedforward_reference(ref: Any, t: float, smooth_s: float = SMOOTH_S
                          ) -> tuple[float, float, float, float, float]:
    """``(r_f, r_f', r_f'', r_f''', r_f'''')`` at time ``t``.

    ``step`` and ``square``: each jump becomes ``before + (after - before) S((t - t_j) / T)``
    for ``T = smooth_s`` (at most half a square period), derivatives of that; elsewhere the
    reference, derivatives 0. ``sine`` from ``t0``: ``offset + S((t - t0) / T) A sin(theta)``
    during the first ``T``, derivatives by Leibniz' rule; then the reference with its
    analytic derivatives (``theta = 2 pi f (t - t0) + phase``, computed as
    :class:`piezoctl_core.experiment.Reference` does). ``zero`` and the identification
    waveforms: the reference, derivatives 0. ``smooth_s = 0``: no smoothing.

    Parameters
    ----------
    ref : Reference
        The experiment's reference.
    t : float
        Time [s].
    smooth_s : float, optional
        Smoothing time [s], >= 0.

    Returns
    -------
    tuple of 5 float
        [m, m/s, m/s^2, m/s^3, m/s^4].
    """
    r = float(ref(t))
    kind = getattr(ref, "kind", None)
    if getattr(ref, "wave", None) is not None or kind not in ("step", "square", "sine"):
        return _flat(r)
    if t < ref.t0:
        return _flat(r)
    T = float(smooth_s)
    if kind == "step":
        return _jump(t, ref.t0, ref.offset, ref.offset + ref.amplitude, T) or _flat(r)
    if kind == "square":
        half = 0.5 / ref.frequency
        j = math.floor((t - ref.t0) / half)
        sign = 1.0 if j % 2 == 0 else -1.0
        before = ref.offset if j == 0 else ref.offset - sign * ref.amplitude
        return (_jump(t, ref.t0 + j * half, before, ref.offset + sign * ref.amplitude,
                      min(T, half)) or _flat(r))
    w = 2 * math.pi * ref.frequency
    th = 2 * math.pi * ref.frequency * (t - ref.t0) + ref.phase
    a_c, a_s = ref.amplitude * math.cos(th), ref.amplitude * math.sin(th)
    g = (a_s, w * a_c, -w * w * a_s, -(w**3) * a_c, w**4 * a_s)
    if not (T > 0 and t - ref.t0 < T):
        return (r, g[1], g[2], g[3], g[4])
    b = _smooth(t - ref.t0, T)
    d = [sum(_BINOM[n][i] * b[i] * g[n - i] for i in range(n + 1)) for n in range(N_FF)]
    return (ref.offset + d[0], d[1], d[2], d[3], d[4])


def feedforward_series(ref: Any, n: int, Ts: float, smooth_s: float = SMOOTH_S
                       ) -> np.ndarray:
    """:func:`feedforward_reference` at ``k Ts``, k = 0..n-1: the same calls the Python
    loop makes, so both engines get the same numbers.

    Parameters
    ----------
    ref : Reference or None
        None: zeros.
    n : int
        Steps.
    Ts : float
        Control period [s].
    smooth_s : float, optional
        As :func:`feedforward_reference`.

    Returns
    -------
    ndarray, shape (n, 5)
    """
    out = np.zeros((n, N_FF))
    if ref is None:
        return out
    for k in range(n):
        out[k] = feedforward_reference(ref, k * Ts, smooth_s)
    return out
