"""Closed-loop figures of merit computed from a log (``metrics.json``)."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np


def compute_metrics(log: Mapping[str, np.ndarray], u_limit: float, Ts: float) -> dict[str, float]:
    """Voltage and tracking metrics.

    Parameters
    ----------
    log : mapping of column name to array (``t, r, y, u`` at least)
    u_limit : float
        The output limit [V]; samples with ``|u| >= u_limit`` count as time at the limit.
    Ts : float
        Control period [s].

    Returns
    -------
    dict
        ``peak_abs_u_V``, ``max_abs_du_V`` (largest sample-to-sample change),
        ``total_variation_u_V``, ``rms_error_m``, ``peak_abs_error_m``, ``final_error_m``
        (mean of the last 5 % of the run), ``time_at_limit_s``, plus ``n_samples`` and
        ``n_faults``.
    """
    u, r, y = log["u"], log["r"], log["y"]
    e = r - y
    du = np.abs(np.diff(u)) if u.size > 1 else np.zeros(1)
    tail = max(1, int(0.05 * e.size))
    status = log.get("status", np.zeros_like(u)).astype(np.int64)
    return {
        "n_samples": int(u.size),
        "peak_abs_u_V": float(np.max(np.abs(u))),
        "max_abs_du_V": float(np.max(du)),
        "total_variation_u_V": float(np.sum(du)),
        "rms_error_m": float(np.sqrt(np.mean(e**2))),
        "peak_abs_error_m": float(np.max(np.abs(e))),
        "final_error_m": float(np.mean(e[-tail:])),
        "time_at_limit_s": float(np.count_nonzero(np.abs(u) >= u_limit * (1 - 1e-6)) * Ts),
        "n_faults": int(np.count_nonzero(status & 0xFF)),
    }


def window_mean_abs_error(log: Mapping[str, np.ndarray], t_start: float, t_end: float) -> float:
    """Mean |r - y| over ``t_start <= t < t_end``.

    Parameters
    ----------
    log : mapping of str to ndarray
        The log (``t`` [s], ``r``, ``y`` [m]).
    t_start : float
        Window start [s].
    t_end : float
        Window end [s] (excluded).
    """
    t = log["t"]
    sel = (t >= t_start) & (t < t_end)
    if not np.any(sel):
        raise ValueError(f"no samples in [{t_start}, {t_end})")
    return float(np.mean(np.abs(log["r"][sel] - log["y"][sel])))
