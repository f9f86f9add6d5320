"""Generic signal metrics of a logged run (windows, du, oscillation, settling, overshoot,
rail switches) and the plant's f(Q) along a logged charge.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np
from piezoctl_core.plant import PlantParams


def window(log: Mapping[str, np.ndarray], t0: float, t1: float) -> np.ndarray:
    """Boolean mask of the samples with ``t0 <= t < t1``.

    Parameters
    ----------
    log : mapping of str to numpy.ndarray
        The run's log (``t`` [s]).
    t0 : float
        Window start [s].
    t1 : float
        Window end [s] (excluded).
    """
    t = log["t"]
    return (t >= t0 - 1e-9) & (t < t1 - 1e-9)


def du_metrics(log: Mapping[str, np.ndarray], t0: float, t1: float) -> tuple[float, float]:
    """max |Delta u| and total variation of u over samples in [t0, t1).

    Parameters
    ----------
    log : mapping of str to numpy.ndarray
        The run's log (``t`` [s], ``u`` [V]).
    t0 : float
        Window start [s].
    t1 : float
        Window end [s] (excluded).
    """
    u = log["u"][window(log, t0, t1)]
    d = np.abs(np.diff(u))
    return float(d.max()), float(d.sum())


def hysteresis_voltage(plant: str, charge: np.ndarray) -> np.ndarray:
    """The plant's f(Q) [V] along a logged charge trajectory (fresh slider memory).

    Parameters
    ----------
    plant : str
        Plant preset (its hysteresis preset is used).
    charge : numpy.ndarray
        Charge [C] per sample.
    """
    from piezoctl_emulator.presets import load_plant

    _, hyst = load_plant(plant)
    if hyst is None:
        return np.zeros_like(charge)
    h = hyst.copy()
    h.reset()
    return np.array([h.update(float(q)) for q in charge])


def loop_width_at_zero(Q: np.ndarray, f: np.ndarray) -> float:
    """Largest opening of the f(Q) loop at Q = 0: |f(up-crossing) - f(next down-crossing)|
    over the trajectory (linear interpolation at the sign changes of Q).

    Parameters
    ----------
    Q : numpy.ndarray
        Charge [C] per sample.
    f : numpy.ndarray
        f(Q) [V] per sample.
    """
    s = np.sign(Q)
    idx = np.nonzero(s[:-1] * s[1:] < 0)[0]
    if idx.size < 2:
        return 0.0
    fz = f[idx] + (f[idx + 1] - f[idx]) * (-Q[idx]) / (Q[idx + 1] - Q[idx])
    return float(np.max(np.abs(np.diff(fz))))


def quasi_static_loop(plant: str, amplitude_C: float, n: int = 2001) -> dict[str, float]:
    """f(Q) on a quasi-static cycle 0 -> A -> 0 (second cycle), plant's MRC preset.

    Returns the largest vertical width between the branches [V], and A, V for the stroke.

    Parameters
    ----------
    plant : str
        Plant preset.
    amplitude_C : float
        Charge amplitude A [C] of the cycle.
    n : int, optional
        Points per cycle.
    """
    from piezoctl_emulator.presets import load_plant

    params, hyst = load_plant(plant)
    up = np.linspace(0.0, amplitude_C, n)
    if hyst is None:
        return {"width_V": 0.0}
    h = hyst.copy()
    h.reset()
    for _ in range(2):
        fu = np.array([h.update(q) for q in up])
        fd = np.array([h.update(q) for q in up[::-1]])[::-1]
    return {"width_V": float(np.max(np.abs(fu - fd))), "f_max_V": float(np.max(np.abs(fu)))}


def stroke_charge_voltage(plant: str, tip_m: float = 1e-5) -> tuple[float, float]:
    """Static charge [C] and voltage [V] (linear part) for a tip stroke ``tip_m``.

    Parameters
    ----------
    plant : str
        Plant preset.
    tip_m : float, optional
        Tip stroke [m].
    """
    p = PlantParams.from_preset(plant)
    q = tip_m / p.phi_l
    Q = -p.k * q / p.k1
    return Q, p.k2 * Q + p.k3 * q


def oscillation(t: np.ndarray, y: np.ndarray, t_max: float | None = None) -> dict[str, float]:
    """Frequency from zero crossings and decay rate from successive |peaks| of y(t).

    Parameters
    ----------
    t : numpy.ndarray
        Time [s].
    y : numpy.ndarray
        The signal (e.g. the tip [m]).
    t_max : float, optional
        Only the samples before this time [s].
    """
    sel = np.ones_like(t, bool) if t_max is None else t < t_max
    t, y = t[sel], y[sel]
    s = np.sign(y)
    idx = np.nonzero(s[:-1] * s[1:] < 0)[0]
    tz = t[idx] - y[idx] * (t[idx + 1] - t[idx]) / (y[idx + 1] - y[idx])
    freq = 0.5 / float(np.mean(np.diff(tz))) if tz.size > 2 else math.nan
    peaks_t, peaks = [], []
    for a, b in zip(idx[:-1], idx[1:], strict=False):
        k = a + 1 + int(np.argmax(np.abs(y[a + 1:b + 1])))
        peaks_t.append(t[k])
        peaks.append(abs(y[k]))
    decay = math.nan
    if len(peaks) > 3:
        decay = float(-np.polyfit(peaks_t, np.log(peaks), 1)[0])
    return {"freq_hz": freq, "decay_rate_1_s": decay,
            "first_peak_m": float(peaks[0]) if peaks else math.nan,
            "n_zero_crossings": int(idx.size)}


def settling(t: np.ndarray, y: np.ndarray, band: float) -> float:
    """Last time |y| > band (s from the start); inf if still outside at the end.

    Parameters
    ----------
    t : numpy.ndarray
        Time [s].
    y : numpy.ndarray
        The signal (e.g. the tip error [m]).
    band : float
        Half-width of the band, in the unit of ``y``.
    """
    out = np.nonzero(np.abs(y) > band)[0]
    if out.size == 0:
        return 0.0
    if out[-1] >= y.size - 1:
        return math.inf
    return float(t[out[-1] + 1] - t[0])


def overshoot(y: np.ndarray) -> tuple[float, float]:
    """(first excursion |y| [m], largest excursion of the opposite sign [m])."""
    k = int(np.argmax(np.abs(y)))
    first = float(abs(y[k]))
    sgn = np.sign(y[k])
    after = y[k:] * -sgn
    return first, float(max(0.0, np.max(after)))


def rail_switches(u: np.ndarray, lim: float) -> int:
    """Number of transitions between the +lim and -lim rails (chattering at the rails).

    Parameters
    ----------
    u : numpy.ndarray
        Command [V] per sample.
    lim : float
        The rail [V].
    """
    state, n = 0, 0
    for v in u:
        s = 1 if v >= lim * (1 - 1e-6) else (-1 if v <= -lim * (1 - 1e-6) else 0)
        if s and state and s != state:
            n += 1
        if s:
            state = s
    return n


def du_sign_changes(u: np.ndarray) -> int:
    """How often the control increment changes sign (a chattering count)."""
    d = np.diff(u)
    d = d[np.abs(d) > 1e-9]
    return int(np.count_nonzero(d[:-1] * d[1:] < 0))
