"""The chain's verdicts on a run's log: noisy (the sensors' noise through the loop drives
the command beyond :data:`U_NOISE_LIMIT_V`, :func:`u_noise_rms`) and out of range (the
command slews faster than the amplifier, or a measured channel leaves the
:class:`FrontEnd`'s range); :func:`log_flags` gives both with their figures. The
precedence with the loop's own verdicts: :mod:`piezoctl.logs.verdict`.
"""

from __future__ import annotations

import math
from collections.abc import Collection, Mapping
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from piezoctl.logs.verdict_kinds import NOISY, OUT_OF_RANGE, Verdict

__all__ = ["SLEW_FRACTION_LIMIT", "U_NOISE_CUTOFF_FACTOR", "U_NOISE_CUTOFF_MIN_HZ",
           "U_NOISE_LIMIT_V", "FrontEnd", "log_flags", "noise_verdict", "range_verdict",
           "u_noise_rms"]

#: The command's noise limit [V rms] of the "noisy" verdict: the issue's goal for a design
#: on the realistic bench (issue 20: "u noise <= 50 mV rms" at zero reference), about what
#: a loop that does not amplify the sensors' noise commands: lqr_paper, a moderate-bandwidth
#: design, commands 38 mV rms on the realistic bench (2 nm sensor noise) through paper_kalman,
#: the ICSMC tuned for bandwidth alone (icsmc_auto_strong) 7.3 V rms with 19 V per-sample
#: swings, far beyond what a 0.2 V/us amplifier follows.
U_NOISE_LIMIT_V = 0.05
#: u noise is what is left of u above this many times the reference's own frequency ...
U_NOISE_CUTOFF_FACTOR = 10.0
#: ... and at least above this frequency [Hz] (a zero or step reference).
U_NOISE_CUTOFF_MIN_HZ = 100.0
#: A run is out of range when more than this fraction of its samples ask the amplifier for
#: a change beyond its slew rate (``|du| > slew Ts``): a persistently slew-limited command
#: (one edge of a step is not; the amplifier rounds it, as any lab amplifier does).
SLEW_FRACTION_LIMIT = 0.01


def u_noise_rms(u: np.ndarray, Ts: float, f_ref: float = 0.0,
                u_limit: float | None = None) -> float:
    """The command's noise [V rms], also on a run with a non-zero reference.

    With ``u_limit``, only the samples before the command first reaches ±``u_limit`` count
    (off the rails: a rail-to-rail limit cycle is no noise, ``saturated`` names it; a loop
    whose noise drives it to the rails is noisy before it gets there). Fewer than 64 such
    samples: 0 (not judged).

    Definition: ``u`` minus its zero-phase low-pass (4th-order Butterworth, forward and
    backward, at ``fc = max(U_NOISE_CUTOFF_MIN_HZ, U_NOISE_CUTOFF_FACTOR * f_ref)``), whose
    spread is taken robustly, ``1.4826 * median(|hp - median(hp)|)`` (the rms of Gaussian
    noise): what the loop does at the reference's pace is taken out with the low-pass
    (a 50 Hz sine through the 500 Hz cut-off leaves 1e-8 of itself), and the few samples
    of an edge (a step, a square wave's flanks) do not count, while noise present over
    the run does. On a zero reference with white noise in ``u`` this is the rms of ``u``.
    When ``fc`` is not below 0.8 of the Nyquist frequency, or the run is shorter than 64
    samples, the same robust spread of ``diff(u) / sqrt(2)`` is used instead.

    Parameters
    ----------
    u : ndarray
        The command per sample [V].
    Ts : float
        The period [s].
    f_ref : float, optional
        The reference's frequency [Hz] (a sine's, a square's; 0 for zero or a step).
    u_limit : float, optional
        The command's limit [V] (see above); None: every sample counts.

    Returns
    -------
    float
        0 for fewer than 3 samples; inf when ``u`` is not finite.
    """
    u = np.asarray(u, float)
    if u_limit is not None:
        at = np.flatnonzero(np.abs(u) >= u_limit * (1 - 1e-6))
        if at.size:
            u = u[:at[0]]
            if u.size < 64:
                return 0.0
    if u.size < 3:
        return 0.0
    if not np.all(np.isfinite(u)):
        return math.inf
    fc = max(U_NOISE_CUTOFF_MIN_HZ, U_NOISE_CUTOFF_FACTOR * float(f_ref))
    nyq = 0.5 / Ts
    if fc < 0.8 * nyq and u.size >= 64:
        from scipy.signal import butter, sosfiltfilt

        hp = u - sosfiltfilt(butter(4, fc / nyq, output="sos"), u)
    else:
        hp = np.diff(u) / math.sqrt(2.0)
    return float(1.4826 * np.median(np.abs(hp - np.median(hp))))


def noise_verdict(u: np.ndarray, Ts: float, f_ref: float = 0.0,
                  limit: float = U_NOISE_LIMIT_V, u_limit: float | None = None
                  ) -> Verdict | None:
    """``noisy`` when :func:`u_noise_rms` of the command is above ``limit``; None otherwise.

    Parameters
    ----------
    u : ndarray
        The command per sample [V].
    Ts : float
        The period [s].
    f_ref : float, optional
        The reference's frequency [Hz] (:func:`u_noise_rms`).
    limit : float, optional
        [V rms], default :data:`U_NOISE_LIMIT_V`.
    u_limit : float, optional
        The command's limit [V]: noise is measured off the rails (:func:`u_noise_rms`).

    Returns
    -------
    Verdict or None
    """
    rms = u_noise_rms(u, Ts, f_ref, u_limit)
    if not rms > limit:
        return None
    return Verdict(NOISY, f"u noise {rms * 1e3:.4g} mV rms above the limit "
                          f"{limit * 1e3:.4g} mV rms: the loop amplifies the sensors' noise")


@dataclass(frozen=True)
class FrontEnd:
    """The measuring front end's ranges (±, SI units), for the ``out of range`` verdict.

    Attributes
    ----------
    name : str
    tip_m, charge_c, current_a : float
        Largest magnitude each channel reads (inf: unlimited).
    """

    name: str
    tip_m: float
    charge_c: float
    current_a: float

    @classmethod
    def host(cls) -> FrontEnd:
        """The host's own plausibility ranges (:mod:`piezoctl.engines.runner`: a reading beyond
        them stops ``run`` with a sensor fault)."""
        from piezoctl.link.sensor_limits import CHARGE_RANGE_C, CURRENT_RANGE_A, TIP_RANGE_M

        return cls("host", TIP_RANGE_M, CHARGE_RANGE_C, CURRENT_RANGE_A)

    @classmethod
    def target(cls, bits: int = 12) -> FrontEnd:
        """The target board's ADC ranges (``controller_c/firmware/board/frontend.h``, the
        emulator's :class:`~piezoctl_emulator.frontend_bridge.FrontEndConfig`): the
        servo's limit ``(mid - 1.5) LSB`` per channel, ±25.6 um, ±10.24 uC, ±102.4 uA
        full scale; a reading beyond it faults the target (SENSOR_RANGE)."""
        from piezoctl_emulator.frontend_bridge import FrontEndConfig

        fe = FrontEndConfig(bits=bits)

        def lim(fs: float) -> float:
            return float((fe.mid - 1.5) * (float(np.float32(fs)) / fe.mid))

        return cls(f"target ({bits}-bit)", lim(fe.tip_fs), lim(fe.charge_fs),
                   lim(fe.current_fs))

    def ranges(self) -> dict[str, float]:
        """``{"tip": m, "charge": C, "current": A}``."""
        return {"tip": self.tip_m, "charge": self.charge_c, "current": self.current_a}


_UNITS = {"tip": ("um", 1e6), "charge": ("uC", 1e6), "current": ("uA", 1e6)}


def range_verdict(u: np.ndarray, Ts: float, slew_v_per_s: float = math.inf,
                  channels: Mapping[str, np.ndarray] | None = None,
                  front_end: FrontEnd | None = None) -> Verdict | None:
    """``out of range`` when the command asks the amplifier for more than its slew rate on
    more than :data:`SLEW_FRACTION_LIMIT` of the samples (``|du| > slew Ts``), or when a
    measured channel (``tip``, ``charge``, ``current`` of ``channels``) has a sample beyond
    ``front_end``'s range (one is enough: a target faults on it); None otherwise.

    Parameters
    ----------
    u : ndarray
        The command per sample [V].
    Ts : float
        The period [s].
    slew_v_per_s : float, optional
        The amplifier's slew rate [V/s] (inf, default: none).
    channels : mapping, optional
        The readings per channel name (m, C, A).
    front_end : FrontEnd, optional
        The ranges; None: channels are not judged.

    Returns
    -------
    Verdict or None
    """
    u = np.asarray(u, float)
    reasons = []
    if math.isfinite(slew_v_per_s) and u.size > 1:
        du = np.abs(np.diff(u))
        over = float(np.mean(du > slew_v_per_s * Ts))
        if over > SLEW_FRACTION_LIMIT:
            reasons.append(f"the command changes faster than the amplifier's "
                           f"{slew_v_per_s * 1e-6:g} V/us on {over:.1%} of the samples (limit "
                           f"{SLEW_FRACTION_LIMIT:.0%}; |du| p99 {np.percentile(du, 99):.3g} V "
                           f"per sample vs {slew_v_per_s * Ts:.3g} V)")
    if channels is not None and front_end is not None:
        for name, lim in front_end.ranges().items():
            if name not in channels or not math.isfinite(lim):
                continue
            v = np.asarray(channels[name], float)
            bad = ~(np.abs(v) <= lim)
            if np.any(bad):
                k = int(np.argmax(bad))
                unit, scale = _UNITS[name]
                reasons.append(f"{name} {v[k] * scale:.4g} {unit} at sample {k} beyond the "
                               f"{front_end.name} front end's ±{lim * scale:.4g} {unit} "
                               f"(peak {np.nanmax(np.abs(v)) * scale:.4g} {unit})")
    if not reasons:
        return None
    return Verdict(OUT_OF_RANGE, "; ".join(reasons))


def log_flags(log: Mapping[str, np.ndarray], Ts: float, *, f_ref: float = 0.0,
              slew_v_per_s: float = math.inf, front_end: FrontEnd | None = None,
              judge_noise: bool = True, not_logged: Collection[str] = (),
              u_limit: float | None = None) -> tuple[dict[str, Any], list[Verdict]]:
    """The figures and flags (noisy, out of range) of a ``sim`` or ``run`` log, the same
    judgment as each corner of ``robust --bench`` (:mod:`piezoctl.analysis.robust_chain`).

    The channels judged against ``front_end``: the log's tip ``y`` (``sim``: the true tip;
    ``run``: the sensor's reading) and its ``Q``, ``Qdot`` (the controller's state: the
    true one in a full-state ``sim``, the observer's estimate otherwise: a host run logs
    the charge and current readings only through it).

    Parameters
    ----------
    log : mapping
        Columns ``u``, ``y``, ``Q``, ``Qdot``.
    Ts : float
        The period [s].
    f_ref : float, optional
        The reference's frequency [Hz] (:func:`u_noise_rms`).
    slew_v_per_s : float, optional
        The amplifier's slew rate [V/s] (inf: an ideal amplifier).
    front_end : FrontEnd, optional
        Default :meth:`FrontEnd.host`.
    judge_noise : bool, optional
        False for an open-loop drive (its command is the waveform, not a loop's noise).
    not_logged : collection of str, optional
        Columns without data (``run --remote``: the estimate stays on the target).
    u_limit : float, optional
        The controller's voltage limit: u noise off the rails (:func:`u_noise_rms`).

    Returns
    -------
    (dict, list of Verdict)
        ``u_noise_V``, ``u_noise_limit_V``, ``du_p99_V``, ``peak_tip_m``,
        ``peak_charge_C``, ``peak_current_A``, ``front_end``, ``slew_limit_V_per_s``; and
        the flags raised (empty: none).
    """
    fe = FrontEnd.host() if front_end is None else front_end
    u = np.asarray(log["u"], float)
    du = np.abs(np.diff(u))
    chans = {name: np.asarray(log[col], float) for name, col in
             (("tip", "y"), ("charge", "Q"), ("current", "Qdot")) if col not in not_logged}

    def peak(name: str) -> float | None:
        v = chans.get(name)
        return float(np.max(np.abs(v))) if v is not None and v.size else None

    figs: dict[str, Any] = {
        "u_noise_V": u_noise_rms(u, Ts, f_ref, u_limit) if judge_noise else None,
        "u_noise_limit_V": U_NOISE_LIMIT_V,
        "du_p99_V": float(np.percentile(du, 99)) if du.size else 0.0,
        "peak_tip_m": peak("tip"), "peak_charge_C": peak("charge"),
        "peak_current_A": peak("current"), "front_end": asdict(fe),
        "slew_limit_V_per_s": slew_v_per_s if math.isfinite(slew_v_per_s) else None}
    flags = [noise_verdict(u, Ts, f_ref, u_limit=u_limit) if judge_noise else None,
             range_verdict(u, Ts, slew_v_per_s, chans, fe)]
    return figs, [f for f in flags if f is not None]
