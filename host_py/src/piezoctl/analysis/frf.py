"""Frequency response of the beam from a periodic excitation run (``piezoctl frf``).

The excitation is the open-loop voltage drive of the experiment (``[controller.drive]``):
a Schroeder multisine (every harmonic ``k / period`` in ``[f_min, f_max]``) or a
repeated chirp (periodic in ``sweep_time``, its harmonics in ``[f0, f1]``). The run's
first ``settle`` whole periods are dropped (the transient of the lightly damped modes:
the Table 2 beam's decay at ``g/(2m) = 1.09 1/s``), and each following whole period is
one segment of a Welch average (:func:`scipy.signal.csd`, :func:`scipy.signal.welch`,
:func:`scipy.signal.coherence`, rectangular window: the excitation is periodic in the
segment, so there is no leakage). The estimate is H1 = S_uy / S_uu at the excited lines
only, for the tip (m/V) and the charge (C/V) over the command ``u``.

The model it is compared with (:func:`model_response`) is the linear part of the plant the
experiment names, every bending mode (:func:`piezoctl_core.plant_model.modal_linear_model`),
with the hysteresis slope at the origin folded into ``k2`` (what a small-signal
measurement sees), sampled as the loop samples it: zero-order hold over ``Ts``, the
measurement of sample k before command k acts, the path's command delay, and the
bench's amplifier (gain, first-order bandwidth) when one is in the loop.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "Excitation",
    "FrfResult",
    "compare",
    "estimate",
    "excitation_of",
    "locate_modes",
    "model_response",
    "plot_frf",
]

@dataclass(frozen=True)
class Excitation:
    """A periodic excitation: its period and the frequencies it excites.

    Parameters
    ----------
    kind : str
        ``"multisine"`` or ``"chirp"``.
    period_s : float
        Period [s] (the multisine's ``period``, the chirp's ``sweep_time``).
    f_lo_hz, f_hi_hz : float
        The excited band [Hz].
    lines : numpy.ndarray
        Harmonic numbers k of the excited lines (frequency ``k / period_s``).
    """

    kind: str
    period_s: float
    f_lo_hz: float
    f_hi_hz: float
    lines: np.ndarray = field(repr=False)

    @property
    def f_hz(self) -> np.ndarray:
        """Frequencies of the excited lines [Hz]."""
        return self.lines / self.period_s


def excitation_of(drive: Any) -> Excitation:
    """The :class:`Excitation` of an open-loop drive waveform.

    Parameters
    ----------
    drive : piezoctl_core.waveform.Waveform
        ``kind = "multisine"`` or ``"chirp"`` (repeated: periodic in ``sweep_time``).

    Raises
    ------
    ValueError
        Another kind (not periodic with known lines: prbs, triangle, csv).
    """
    if drive.kind == "multisine":
        harm = np.asarray(drive.samples[0], dtype=int)
        return Excitation("multisine", float(drive.period), float(harm[0] / drive.period),
                          float(harm[-1] / drive.period), harm)
    if drive.kind == "chirp":
        T = float(drive.sweep_time)
        lo, hi = sorted((float(drive.f0), float(drive.f1)))
        k = np.arange(max(1, math.ceil(lo * T - 1e-9)), math.floor(hi * T + 1e-9) + 1)
        if k.size == 0:
            raise ValueError(f"the chirp {lo:g}-{hi:g} Hz over {T:g} s excites no harmonic "
                             "of 1/sweep_time")
        return Excitation("chirp", T, float(k[0] / T), float(k[-1] / T), k)
    raise ValueError(f"the drive is a {drive.kind}: frf needs a periodic multisine or chirp "
                     "(controller.drive.kind = \"multisine\" | \"chirp\")")


@dataclass
class FrfResult:
    """A measured frequency response at the excited lines.

    Attributes
    ----------
    f_hz : numpy.ndarray
        Frequencies [Hz].
    tip, charge : numpy.ndarray
        Complex H1 estimates: tip over command [m/V], charge over command [C/V].
    tip_coherence, charge_coherence : numpy.ndarray
        Magnitude-squared coherence of each.
    n_averages : int
        Periods averaged.
    settle_periods : int
        Periods dropped before them.
    period_s : float
        The excitation's period [s].
    """

    f_hz: np.ndarray
    tip: np.ndarray
    charge: np.ndarray
    tip_coherence: np.ndarray
    charge_coherence: np.ndarray
    n_averages: int
    settle_periods: int
    period_s: float


def estimate(u: np.ndarray, y: np.ndarray, q: np.ndarray, Ts: float, exc: Excitation,
             settle_periods: int = 2) -> FrfResult:
    """H1 estimates of tip/u and charge/u at the excited lines, Welch-averaged over the
    whole periods after ``settle_periods``.

    Parameters
    ----------
    u, y, q : numpy.ndarray
        Command [V], tip [m] and charge [C] of each sample.
    Ts : float
        Sample period [s].
    exc : Excitation
        The excitation.
    settle_periods : int, optional
        Whole periods dropped at the start (default 2).

    Raises
    ------
    ValueError
        The period is not a whole number of samples, or fewer than 2 periods remain.
    """
    from scipy import signal

    npp = round(exc.period_s / Ts)
    if npp < 2 or abs(npp * Ts - exc.period_s) > 1e-6 * exc.period_s:
        raise ValueError(f"the excitation period {exc.period_s:g} s is not a whole number of "
                         f"samples of {Ts:g} s")
    n_avg = len(u) // npp - settle_periods
    if n_avg < 2:
        raise ValueError(f"{len(u) * Ts:g} s of log hold {len(u) // npp} periods of "
                         f"{exc.period_s:g} s: frf needs {settle_periods} to settle and at "
                         "least 2 to average (make experiment.duration longer)")
    sl = slice(settle_periods * npp, (settle_periods + n_avg) * npp)
    kw = {"fs": 1.0 / Ts, "window": "boxcar", "nperseg": npp, "noverlap": 0,
          "detrend": "constant"}
    uu = np.asarray(u, dtype=float)[sl]
    _, p_uu = signal.welch(uu, **kw)
    idx = exc.lines
    out = []
    for x in (y, q):
        xx = np.asarray(x, dtype=float)[sl]
        _, p_ux = signal.csd(uu, xx, **kw)
        _, coh = signal.coherence(uu, xx, **kw)
        out.append((p_ux[idx] / p_uu[idx], np.nan_to_num(coh[idx], nan=0.0)))
    (h_y, c_y), (h_q, c_q) = out
    return FrfResult(exc.f_hz, h_y, h_q, c_y, c_q, n_avg, settle_periods, exc.period_s)


def model_response(params: Any, hysteresis: Any, f_hz: np.ndarray, Ts: float, *,
                   delay: int = 0, amp_gain: float = 1.0, amp_bandwidth_hz: float = math.inf
                   ) -> tuple[np.ndarray, np.ndarray]:
    """The linear model's tip/u [m/V] and charge/u [C/V] at ``f_hz``, as the loop samples
    the plant.

    The whole beam (:func:`piezoctl_core.plant_model.modal_linear_model`, hysteresis slope at the
    origin in k2) discretised with a zero-order hold over ``Ts``; the measurement of
    sample k is taken before command k acts (``C (zI - Ad)^-1 Bd``), times ``z^-delay``
    and the bench amplifier ``gain (1 - a) / (1 - a z^-1)``, ``a = exp(-2 pi f_bw Ts)``.

    Parameters
    ----------
    params : PlantParams
        The plant (its ``modes`` included).
    hysteresis : object or None
        Its hysteresis model (``slope_at_origin()``), None: linear.
    f_hz : numpy.ndarray
        Frequencies [Hz].
    Ts : float
        Sample period [s].
    delay : int, optional
        Command delay of the path [samples].
    amp_gain, amp_bandwidth_hz : float, optional
        The bench amplifier (default ideal).
    """
    from piezoctl_core.plant_model import modal_linear_model
    from scipy.linalg import expm

    slope = float(hysteresis.slope_at_origin()) if hysteresis is not None and \
        hasattr(hysteresis, "slope_at_origin") else 0.0
    A, B, _, C = modal_linear_model(params, k2_extra=slope)
    n = A.shape[0]
    M = np.zeros((n + 1, n + 1))
    M[:n, :n] = A * Ts
    M[:n, n:] = B * Ts
    E = expm(M)
    Ad, Bd = E[:n, :n], E[:n, n:]
    z = np.exp(2j * np.pi * np.asarray(f_hz, dtype=float) * Ts)
    lhs = z[:, None, None] * np.eye(n)[None] - Ad[None]
    x = np.linalg.solve(lhs, np.broadcast_to(Bd, (z.size, n, 1)).astype(complex))
    H = np.einsum("ij,fjk->fi", C, x)
    g = z ** (-int(delay)) * amp_gain
    if math.isfinite(amp_bandwidth_hz):
        a = math.exp(-2.0 * math.pi * amp_bandwidth_hz * Ts)
        g = g * (1.0 - a) / (1.0 - a / z)
    return H[:, 0] * g, H[:, 1] * g


def _peaks(f: np.ndarray, mag_db: np.ndarray, prominence_db: float) -> list[float]:
    """Peak frequencies of ``mag_db`` (scipy.signal.find_peaks), each refined by a parabola
    through the peak and its two neighbours."""
    from scipy.signal import find_peaks

    idx, _ = find_peaks(mag_db, prominence=prominence_db)
    out = []
    for i in idx:
        if 0 < i < len(f) - 1:
            y0, y1, y2 = mag_db[i - 1], mag_db[i], mag_db[i + 1]
            den = y0 - 2.0 * y1 + y2
            d = 0.5 * (y0 - y2) / den if den != 0 else 0.0
            out.append(float(f[i] + d * (f[i + 1] - f[i - 1]) / 2.0))
        else:
            out.append(float(f[i]))
    return out


def locate_modes(res: FrfResult, model_tip: Any, min_coherence: float = 0.9,
                 prominence_db: float = 6.0) -> list[dict[str, float]]:
    """The resonances of the measured tip response matched with the model's.

    The model's peaks are found on a grid 50 times finer than the lines (``model_tip(f)``
    gives the model at any frequency); each measured peak (lines with coherence above
    ``min_coherence``, prominence ``prominence_db``) is refined by a parabola in dB and
    matched with the nearest model peak.

    Parameters
    ----------
    res : FrfResult
        The measurement.
    model_tip : callable
        ``model_tip(f_hz) -> complex ndarray``.
    min_coherence : float, optional
        Lines below it are not used.
    prominence_db : float, optional
        Smallest prominence of a peak [dB].

    Returns
    -------
    list of dict
        ``f_measured_hz``, ``f_model_hz``, ``error_rel`` per model peak in the band.
    """
    ok = res.tip_coherence >= min_coherence
    f = res.f_hz[ok]
    meas = _peaks(f, 20 * np.log10(np.abs(res.tip[ok]) + 1e-300), prominence_db) if f.size else []
    fine = np.linspace(res.f_hz[0], res.f_hz[-1], 50 * res.f_hz.size)
    model = _peaks(fine, 20 * np.log10(np.abs(model_tip(fine)) + 1e-300), prominence_db)
    out = []
    for fm in model:
        if not meas:
            out.append({"f_model_hz": fm, "f_measured_hz": math.nan, "error_rel": math.nan})
            continue
        fx = min(meas, key=lambda v: abs(v - fm))
        out.append({"f_model_hz": fm, "f_measured_hz": fx, "error_rel": (fx - fm) / fm})
    return out


def compare(res: FrfResult, model_tip: np.ndarray, model_q: np.ndarray,
            min_coherence: float = 0.99) -> dict[str, Any]:
    """The largest magnitude [dB] and phase [deg] errors of the measurement against the
    model over the lines whose coherence is at least ``min_coherence``.

    Parameters
    ----------
    res : FrfResult
        The measurement.
    model_tip, model_q : numpy.ndarray
        The model at ``res.f_hz``.
    min_coherence : float, optional
        The coherence a line needs to be judged (default 0.99).

    Returns
    -------
    dict
        Per channel (``tip``, ``charge``): ``lines`` judged of ``lines_total``,
        ``max_mag_err_db``, ``max_phase_err_deg``, ``band_hz`` (lowest and highest judged
        line).
    """
    out: dict[str, Any] = {"min_coherence": min_coherence}
    for name, h, coh, m in (("tip", res.tip, res.tip_coherence, model_tip),
                            ("charge", res.charge, res.charge_coherence, model_q)):
        ok = coh >= min_coherence
        mag = 20 * np.log10(np.abs(h[ok]) / np.abs(m[ok])) if ok.any() else np.zeros(0)
        ph = np.degrees(np.angle(h[ok] / m[ok])) if ok.any() else np.zeros(0)
        out[name] = {
            "lines": int(ok.sum()), "lines_total": int(ok.size),
            "max_mag_err_db": float(np.max(np.abs(mag))) if mag.size else None,
            "max_phase_err_deg": float(np.max(np.abs(ph))) if ph.size else None,
            "band_hz": [float(res.f_hz[ok][0]), float(res.f_hz[ok][-1])] if ok.any() else None,
        }
    return out


def plot_frf(path: Path, res: FrfResult, model_tip: np.ndarray, model_q: np.ndarray,
             title: str, modes: list[dict[str, float]] | None = None) -> None:
    """``frf.png``: Bode magnitude and phase of tip/u and charge/u with their coherence,
    the linear model overlaid.

    Parameters
    ----------
    path : Path
        The image.
    res : FrfResult
        The measurement.
    model_tip, model_q : numpy.ndarray
        The model at ``res.f_hz``.
    title : str
        The figure's title.
    modes : list of dict, optional
        :func:`locate_modes`' result, marked on the tip magnitude.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(3, 2, figsize=(12, 8.5), sharex=True,
                           gridspec_kw={"height_ratios": [3, 2, 1.2]})
    f = res.f_hz
    for col, (h, m, coh, unit, name) in enumerate((
            (res.tip, model_tip, res.tip_coherence, "m/V", "tip / command"),
            (res.charge, model_q, res.charge_coherence, "C/V", "charge / command"))):
        ax[0, col].semilogx(f, 20 * np.log10(np.abs(h) + 1e-300), lw=1.0, label="measured")
        ax[0, col].semilogx(f, 20 * np.log10(np.abs(m) + 1e-300), "k--", lw=0.9,
                            label="linear model")
        ax[0, col].set_ylabel(f"|{name}| [dB re 1 {unit}]")
        ax[0, col].legend(loc="best", fontsize=8)
        ax[1, col].semilogx(f, np.degrees(np.unwrap(np.angle(h))), lw=1.0)
        ax[1, col].semilogx(f, np.degrees(np.unwrap(np.angle(m))), "k--", lw=0.9)
        ax[1, col].set_ylabel("phase [deg]")
        ax[2, col].semilogx(f, coh, lw=1.0)
        ax[2, col].axhline(0.99, color="0.6", lw=0.7, ls=":")
        ax[2, col].set_ylim(-0.05, 1.05)
        ax[2, col].set_ylabel("coherence")
        ax[2, col].set_xlabel("frequency [Hz]")
        for a in ax[:, col]:
            a.grid(True, which="both", alpha=0.3)
    for md in modes or []:
        if math.isfinite(md["f_measured_hz"]):
            ax[0, 0].axvline(md["f_measured_hz"], color="C3", lw=0.6, alpha=0.6)
    fig.suptitle(f"{title}: {res.n_averages} periods of {res.period_s:g} s averaged "
                 f"(after {res.settle_periods} to settle)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
