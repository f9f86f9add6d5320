"""Identification in the frequency domain: the linear model fitted to a measured ``frf.csv``.

``piezoctl identify --frf DIR/frf.csv --geometry PLANT --out FILE`` fits, by
``scipy.optimize.least_squares``, the couplings of the linear model (eq. 10 with every
bending mode of the ``--geometry`` plant) to the measured tip/command and charge/command
responses: mode i's stiffness ``k_i`` (its frequency, ``m_i`` held), damping ``g_i``,
couplings ``k1_i`` (its gain) and ``k3_i``, and the electrical ``k2, L, R``. The residual of
each line with coherence >= ``min_coherence`` is ``log(H_model / H_measured)`` (real part:
the log-magnitude error, imaginary: the phase error), both responses, the model being the
one ``piezoctl frf`` overlays (:func:`piezoctl.analysis.frf.model_response`: zero-order hold,
the path's command delay, the bench amplifier). The modal mass and phi(l) are not
identifiable from V, y, Q (the time-domain fit's rule): they come from the geometry. Each
mode's start frequency is moved to the measured peak nearest it before the fit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["FrfFit", "fit_frf", "fit_frf_file", "plant_document", "read_frf_csv"]

#: Fitted fields of [plant] (mode 1 and the electrical part) and of each higher mode.
PLANT_FIT = ("k", "g", "k1", "k2", "k3", "L", "R")
MODE_FIT = ("k", "g", "k1", "k3")


def read_frf_csv(path: str | Path) -> dict[str, np.ndarray]:
    """The columns of a ``piezoctl frf`` ``frf.csv``, with complex ``tip`` and ``q``.

    Parameters
    ----------
    path : str or Path
        The file.

    Returns
    -------
    dict
        ``f_hz``, ``tip``, ``coherence``, ``q``, ``q_coherence`` (numpy arrays).

    Raises
    ------
    ValueError
        Missing columns or no rows (the message names the file).
    """
    path = Path(path)
    try:
        d = np.genfromtxt(path, delimiter=",", names=True)
    except (OSError, ValueError) as exc:
        raise ValueError(f"{path}: not a readable frf.csv ({exc})") from None
    need = ("f_hz", "mag_m_per_v", "phase_deg", "coherence", "q_mag_c_per_v", "q_phase_deg",
            "q_coherence")
    names = d.dtype.names or ()
    missing = [n for n in need if n not in names]
    if missing or d.size < 2:
        raise ValueError(f"{path}: an frf.csv needs the columns {', '.join(need)} and rows; "
                         f"missing {', '.join(missing) or 'rows'}")
    return {"f_hz": np.atleast_1d(d["f_hz"]),
            "tip": d["mag_m_per_v"] * np.exp(1j * np.radians(d["phase_deg"])),
            "coherence": np.atleast_1d(d["coherence"]),
            "q": d["q_mag_c_per_v"] * np.exp(1j * np.radians(d["q_phase_deg"])),
            "q_coherence": np.atleast_1d(d["q_coherence"])}


@dataclass
class FrfFit:
    """The result of :func:`fit_frf`."""

    #: The fitted plant (the geometry's m, phi(l), patch, hysteresis; fitted couplings).
    params: Any
    #: Per mode: frequency sqrt(k/m) [Hz], damping ratio g / (2 sqrt(k m)), static tip per
    #: charge phi k1 / k [m/C], of the fit.
    modes: list[dict[str, float]]
    #: Lines used (tip, charge), rms log-magnitude error [dB] and phase error [deg] after.
    lines: tuple[int, int]
    rms_db: float
    rms_deg: float
    #: scipy's status and the number of function evaluations.
    status: int
    nfev: int
    #: What :func:`fit_frf_file` read beside the csv: the path's command delay [samples],
    #: its bench amplifier (``amp_gain``, ``amp_bandwidth_hz``; empty: ideal), the rate [Hz].
    delay: int = 0
    amp: dict[str, float] = field(default_factory=dict)
    rate_hz: float = 0.0


def _mode_table(p: Any) -> list[dict[str, float]]:
    rows = [(p.m, p.g, p.k, p.k1, p.phi_l)]
    rows += [(md.m, md.g, md.k, md.k1, md.phi_l) for md in p.modes]
    return [{"f_hz": math.sqrt(k / m) / (2 * math.pi), "zeta": g / (2 * math.sqrt(k * m)),
             "tip_per_charge_m_per_c": phi * k1 / k} for m, g, k, k1, phi in rows]


def _with(p: Any, x: np.ndarray) -> Any:
    from piezoctl_core.plant import Mode

    s = np.exp(x)
    top = {f: getattr(p, f) * s[i] for i, f in enumerate(PLANT_FIT)}
    modes = []
    j = len(PLANT_FIT)
    for md in p.modes:
        vals = {f: getattr(md, f) for f in ("m", "g", "k", "k1", "k3", "phi_l")}
        for f in MODE_FIT:
            vals[f] = vals[f] * s[j]
            j += 1
        modes.append(Mode(**vals))
    return replace(p, **top, modes=tuple(modes))


def fit_frf(frf: dict[str, np.ndarray], start: Any, hysteresis: Any, Ts: float, *,
            delay: int = 0, amp_gain: float = 1.0, amp_bandwidth_hz: float = math.inf,
            min_coherence: float = 0.99) -> FrfFit:
    """Fit the linear model's couplings to a measured frequency response.

    Parameters
    ----------
    frf : dict
        :func:`read_frf_csv`'s columns.
    start : PlantParams
        The start and the geometry (m, phi(l), patch and the number of modes are kept).
    hysteresis : object or None
        Its slope at the origin is folded into k2, as ``piezoctl frf``'s model does.
    Ts : float
        Sample period of the measurement [s].
    delay : int, optional
        Command delay of the path [samples].
    amp_gain, amp_bandwidth_hz : float, optional
        The bench amplifier of the path (default ideal).
    min_coherence : float, optional
        Lines below it (per response) are left out.

    Returns
    -------
    FrfFit

    Raises
    ------
    ValueError
        Fewer coherent lines than parameters.
    """
    from scipy.optimize import least_squares

    from piezoctl.analysis.frf import _peaks, model_response

    f = frf["f_hz"]
    ut = frf["coherence"] >= min_coherence
    uq = frf["q_coherence"] >= min_coherence
    npar = len(PLANT_FIT) + len(MODE_FIT) * len(start.modes)
    if ut.sum() + uq.sum() < npar:
        raise ValueError(f"{int(ut.sum() + uq.sum())} lines with coherence >= "
                         f"{min_coherence}: fewer than the {npar} parameters")
    p0 = start
    # each mode's frequency to the measured peak nearest its own (k_i scaled by the ratio^2)
    mag_db = 20 * np.log10(np.maximum(np.abs(frf["tip"]), 1e-300))
    peaks = np.array(_peaks(f[ut], mag_db[ut], 6.0)) if ut.sum() > 2 else np.array([])
    if peaks.size:
        fine = np.linspace(f[0], f[-1], 50 * f.size)
        model_db = 20 * np.log10(np.abs(model_response(
            p0, hysteresis, fine, Ts, delay=delay, amp_gain=amp_gain,
            amp_bandwidth_hz=amp_bandwidth_hz)[0]))
        x0 = np.zeros(npar)
        for i, fm in enumerate(_peaks(fine, model_db, 6.0)[:start.n_modes]):
            fp = float(peaks[np.argmin(np.abs(peaks - fm))])
            if abs(fp / fm - 1) < 0.3:
                x0[0 if i == 0 else len(PLANT_FIT) + len(MODE_FIT) * (i - 1)] = 2 * math.log(fp / fm)
        p0 = _with(start, x0)
    ht, hq = frf["tip"][ut], frf["q"][uq]

    def resid(x: np.ndarray) -> np.ndarray:
        p = _with(p0, x)
        mt, mq = model_response(p, hysteresis, f, Ts, delay=delay, amp_gain=amp_gain,
                                amp_bandwidth_hz=amp_bandwidth_hz)
        r = np.concatenate([np.log(mt[ut] / ht), np.log(mq[uq] / hq)])
        return np.concatenate([r.real, np.angle(np.exp(1j * r.imag))])

    sol = least_squares(resid, np.zeros(npar), method="lm", x_scale=1.0, xtol=1e-12,
                        ftol=1e-12, max_nfev=200 * npar)
    p = _with(p0, sol.x)
    r = resid(sol.x)
    nl = r.size // 2
    return FrfFit(params=p, modes=_mode_table(p), lines=(int(ut.sum()), int(uq.sum())),
                  rms_db=float(np.sqrt(np.mean((r[:nl] * 20 / math.log(10)) ** 2))),
                  rms_deg=float(np.degrees(np.sqrt(np.mean(r[nl:] ** 2)))),
                  status=int(sol.status), nfev=int(sol.nfev))


#: The [plant] fields of a plant TOML, in the file's order.
PLANT_ORDER = ("m", "g", "k", "k1", "k2", "k3", "L", "R")


def fit_frf_file(src: str | Path, geometry: str, rate_hz: float | None = None, *,
                 mass: float | None = None, phi_l: float | None = None) -> tuple[FrfFit, Any]:
    """:func:`fit_frf` of a ``piezoctl frf`` measurement on disk, as ``identify --frf`` and
    ``design --frf`` run it: ``frf.csv``, the path's command delay and bench amplifier from
    the ``frf.json`` beside it, the start and geometry from the plant ``geometry``.

    Parameters
    ----------
    src : str or Path
        The ``frf.csv``.
    geometry : str
        Plant preset or file: the start, m, phi(l), patch, modes kept, its hysteresis.
    rate_hz : float, optional
        The measurement's sample rate [Hz] (default: ``frf.json``'s ``rate_hz``, else
        10000).
    mass, phi_l : float, optional
        Override the geometry's modal mass and phi(l).

    Returns
    -------
    (FrfFit, PlantParams)
        The fit and the geometry it started from.

    Raises
    ------
    ValueError
        An unreadable file, a rate outside 100..100000 Hz, too few coherent lines (the
        message names the file).
    """
    import json

    from piezoctl_core.plant import load_plant_params
    from piezoctl_emulator.presets import load_plant

    src = Path(src)
    data = read_frf_csv(src)
    meta_path = src.with_name("frf.json")
    meta = json.loads(meta_path.read_text()) if meta_path.is_file() else {}
    delay = int(meta.get("command_delay", 0) or 0)
    amp: dict[str, float] = {}
    bench = meta.get("bench")
    if bench not in (None, "ideal"):
        from piezoctl_emulator.options import device_config

        dev = device_config(str(bench), None)
        amp = {"amp_gain": dev.amp_gain, "amp_bandwidth_hz": dev.amp_bandwidth_hz}
    rate = float(rate_hz if rate_hz is not None else meta.get("rate_hz", 10000.0))
    if not 100.0 <= rate <= 100000.0:
        raise ValueError(f"the sample rate must be in 100..100000 Hz, got {rate!r}")
    geom = load_plant_params(geometry)
    _, hyst = load_plant(geometry)
    start = geom
    if mass is not None or phi_l is not None:
        start = replace(geom, m=mass or geom.m, phi_l=phi_l or geom.phi_l)
    try:
        fit = fit_frf(data, start, hyst, 1.0 / rate, delay=delay, **amp)
    except ValueError as exc:
        raise ValueError(f"{src}: {exc}") from None
    fit.delay, fit.amp, fit.rate_hz = delay, amp, rate
    return fit, geom


def plant_document(fit: FrfFit, geom: Any, name: str, description: str) -> dict[str, Any]:
    """The plant TOML (as a dict for ``tomli_w``) of a fit: [plant], [patch], the
    geometry's [hysteresis], and [modes] when it has them.

    Parameters
    ----------
    fit : FrfFit
        The frequency-domain fit (its ``params`` are written).
    geom : Any
        The geometry preset's plant: its hysteresis preset is kept.
    name, description : str
        The [plant] table's name and description.
    """
    p = fit.params
    doc: dict[str, Any] = {
        "plant": {"name": name, "description": description,
                  **{k: float(getattr(p, k)) for k in PLANT_ORDER}, "phi_l": float(p.phi_l)},
        "patch": {"h_p": p.h_p, "w_p": p.w_p, "l_p": p.l_p},
        "hysteresis": {"preset": geom.hysteresis_preset or "none"},
    }
    if p.modes:
        doc["modes"] = {f: [float(getattr(md, f)) for md in p.modes]
                        for f in ("m", "g", "k", "k1", "k3", "phi_l")}
    return doc
