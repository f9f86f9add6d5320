"""Whether the data can identify: the checks ``piezoctl identify`` prints as warnings (and
refuses under ``--strict``), docs/identification.md "When the data cannot identify".

Three checks, each a one-line message:

* **standard errors**: a combination whose standard error is above
  :data:`REL_SE_MAX` of its magnitude is not determined by the data;
* **closed loop**: a run whose ``log.meta.json`` names a controller of a feedback kind
  (anything but ``open_loop``) was recorded in closed loop: u follows y through the law,
  so u is correlated with the equation errors (the least squares is biased) and a loop that
  holds y on its reference leaves the modes barely excited;
* **narrowband**: the excitation band of u over all runs (the frequencies where the
  Welch power spectrum of u, mean removed, 1 Hz resolution, is within :data:`BAND_DB` of
  its peak) must span at least :data:`BAND_MIN_RATIO` (a decade) and reach
  :data:`BAND_OVER_MODE` times the fitted modes (mechanical sqrt(k/m), electrical
  sqrt(k2/L)); a u with no variation at all is no excitation.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["BAND_DB", "BAND_MIN_RATIO", "BAND_OVER_MODE", "REL_SE_MAX", "closed_loop_kind",
           "data_warnings", "excitation_band"]

#: Largest standard error, as a fraction of the value's magnitude, of a determined
#: combination (noise-free open-loop chirps give < 0.01 %, the realistic bench < 1 %).
REL_SE_MAX = 0.05
#: The excitation band: where u's power spectrum is within this many dB of its peak.
BAND_DB = 30.0
#: The band must span at least this ratio f_high / f_low (a decade).
BAND_MIN_RATIO = 10.0
#: ... and reach this multiple of the highest fitted mode.
BAND_OVER_MODE = 1.5


def closed_loop_kind(run: dict[str, Any]) -> tuple[str, str] | None:
    """``(controller, kind)`` of a run recorded with a feedback controller, from the
    ``log.meta.json`` beside its log; None for an open loop, or when the log has no
    metadata or names a controller that cannot be found (nothing is claimed then)."""
    meta = Path(str(run.get("source", ""))).with_name("log.meta.json")
    try:
        name = json.loads(meta.read_text()).get("controller")
    except (OSError, ValueError, AttributeError):
        return None
    if not isinstance(name, str) or not name:
        return None
    from piezoctl_core.config import ConfigError

    from piezoctl.laws.controller import controller_kind

    try:
        _, kind = controller_kind(name)
    except (FileNotFoundError, ConfigError):
        return None
    return None if kind == "open_loop" else (name, kind)


def excitation_band(u: np.ndarray, Ts: float) -> tuple[float, float] | None:
    """(lowest, highest) frequency [Hz] > 0 where the Welch power spectrum of ``u`` (mean
    removed, Hann segments of 1 s or the whole run) is within :data:`BAND_DB` of its peak;
    None when u does not vary.

    Parameters
    ----------
    u : numpy.ndarray
        The command [V] per sample.
    Ts : float
        Sample period [s].
    """
    from scipy import signal

    x = np.asarray(u, dtype=float) - float(np.mean(u))
    if not np.any(np.abs(x) > 1e-12 * max(1.0, float(np.max(np.abs(u))))):
        return None
    f, p = signal.welch(x, fs=1.0 / Ts, nperseg=min(x.size, max(8, round(1.0 / Ts))))
    keep = (f > 0) & (p >= float(np.max(p)) * 10.0 ** (-BAND_DB / 10.0))
    if not np.any(keep):
        return None
    return float(f[keep].min()), float(f[keep].max())


def _modes_hz(combos: dict[str, tuple[float, float]]) -> float | None:
    """The highest of the fitted modes sqrt(k/m), sqrt(k2/L) [Hz] (None if not positive)."""
    c = {k: v for k, (v, _) in combos.items()}
    w = [math.sqrt(a / b) for a, b in ((c["k/m"], 1.0), (c["k2"], c["L"]))
         if a > 0 and b > 0 and math.isfinite(a / b)]
    return max(w) / (2 * math.pi) if w else None


def data_warnings(combos: dict[str, tuple[float, float]],
                  runs: Sequence[dict[str, Any]]) -> list[str]:
    """One line per reason the data cannot identify eq. (8) (empty: none found).

    Parameters
    ----------
    combos : dict
        The fitted combinations, ``{name: (value, standard error)}``.
    runs : sequence of dict
        The fitting runs (:func:`piezoctl.analysis.identify.load_run`: ``t``, ``u``, ``source``).
    """
    out = []
    for k, (v, se) in combos.items():
        rel = abs(se) / abs(v) if v != 0 else math.inf
        if not rel <= REL_SE_MAX:
            out.append(f"{k}: standard error {100 * rel:.3g} % of the value (above "
                       f"{100 * REL_SE_MAX:g} %): the data do not determine it")
    for run in runs:
        cl = closed_loop_kind(run)
        if cl is not None:
            out.append(f"{run['source']}: recorded in closed loop (controller {cl[0]!r}, kind "
                       f"{cl[1]}): u follows y through the law, which biases the fit and "
                       "leaves the modes unexcited; identify from an open-loop drive "
                       "(identify_chirp)")
    Ts = float(runs[0]["t"][1] - runs[0]["t"][0])
    bands = [b for b in (excitation_band(r["u"], Ts) for r in runs) if b is not None]
    if not bands:
        out.append("no excitation: u does not vary in any run")
        return out
    lo, hi = min(b[0] for b in bands), max(b[1] for b in bands)
    mode = _modes_hz(combos)
    need = BAND_OVER_MODE * mode if mode is not None else 0.0
    if hi < BAND_MIN_RATIO * lo or hi < need:
        want = f"at least a decade reaching {need:.3g} Hz ({BAND_OVER_MODE:g} x the fitted " \
               f"mode {mode:.3g} Hz)" if mode is not None else "at least a decade"
        out.append(f"narrowband excitation: u is within {BAND_DB:g} dB of its spectral peak "
                   f"over {lo:.3g}-{hi:.3g} Hz only (all runs); needs {want}: use a "
                   "broadband drive (identify_chirp, drive_multisine)")
    return out
