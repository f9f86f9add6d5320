"""Honest verdicts on a closed-loop run: ok, diverged (unstable), saturated, not settled,
degraded (a host-loop run that lost samples), noisy (the sensors' noise through the loop
drives the command beyond :data:`U_NOISE_LIMIT_V`), out of range (the command slews faster
than the amplifier, or a measured channel leaves the front end's range).

Precedence, when a run or a set of corners has several (:data:`PRECEDENCE`, the one
:func:`worst` and :func:`with_flags` apply; the exit code is the first present's; the
reason names the others): degraded > unstable > noisy > out of range > saturated > not
settled > ok. A log that lost samples says nothing reliable about the law; a diverged loop
is the worst the law can do; noise comes before the range and the rails because it is
their cause when they come together (a loop that amplifies the sensors' noise slews the
amplifier, then rides the rails and drives the front end out of range: fix the noise
first; the noise is measured off the rails, before the command first reaches its limit,
so a rail-to-rail limit cycle on its own is saturated, not noisy); out of range means the
bench would not run the law as simulated (the front end faults or clips, the amplifier
does not follow); saturated is a law that runs but rides the rails; not settled is merely
slow.

Kept apart from the simulation engines (``sim``, ``robust``): a verdict is a judgment on a
finished log, whatever produced it.
"""

from __future__ import annotations

import math
from collections.abc import Collection, Mapping
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from piezoctl_core.experiment import TIP_RANGE_M

from piezoctl.exitcodes import (
    EXIT_DEGRADED,
    EXIT_NOISY,
    EXIT_NOT_SETTLED,
    EXIT_OK,
    EXIT_OUT_OF_RANGE,
    EXIT_SATURATED,
    EXIT_UNSTABLE,
)

#: The part of a run the verdict looks at: its last 10 %.
TAIL_FRACTION = 0.10
#: A run is saturated when the command is at the limit for more than this fraction of the tail.
SATURATED_FRACTION = 0.5

#: A host-loop run is degraded when it missed more than this fraction of its samples ...
MISSED_FRACTION_LIMIT = 0.01
#: ... or when one gap (consecutive samples without a row in the log) is longer than this
#: many periods.
MISSED_GAP_LIMIT = 10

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

OK, UNSTABLE, SATURATED, NOT_SETTLED = "ok", "unstable", "saturated", "not settled"
DEGRADED = "degraded"
NOISY, OUT_OF_RANGE = "noisy", "out of range"
EXIT_CODES = {OK: EXIT_OK, UNSTABLE: EXIT_UNSTABLE, SATURATED: EXIT_SATURATED,
              NOT_SETTLED: EXIT_NOT_SETTLED, DEGRADED: EXIT_DEGRADED, NOISY: EXIT_NOISY,
              OUT_OF_RANGE: EXIT_OUT_OF_RANGE}
#: Worst first: the verdict a run with several of them reports (module docstring).
PRECEDENCE = (DEGRADED, UNSTABLE, NOISY, OUT_OF_RANGE, SATURATED, NOT_SETTLED, OK)
#: The state columns a closed-loop verdict reads (when the engine logs them).
STATE_COLUMNS = ("q", "qdot", "Q", "Qdot")


@dataclass(frozen=True)
class Verdict:
    """What a run's log says about its closed loop.

    Attributes
    ----------
    kind : str
        ``"ok"``, ``"unstable"`` (diverged), ``"saturated"`` or ``"not settled"``.
    reason : str
        One line with the figures behind it.
    """

    kind: str
    reason: str

    @property
    def exit_code(self) -> int:
        """The command's exit code for this verdict (:mod:`piezoctl.exitcodes`)."""
        return EXIT_CODES[self.kind]

    def line(self) -> str:
        """``verdict: saturated (...)``."""
        return f"verdict: {self.kind} ({self.reason})"


def sim_verdict(log: Mapping[str, np.ndarray], u_limit: float,
                not_logged: Collection[str] = ()) -> Verdict:
    """Judge a simulated run from its log.

    * unstable: a non-finite tip, state or command, or the tip beyond the sensor range
      ±``TIP_RANGE_M`` (the loop diverged); a NaN in a logged column is divergence, a
      column in ``not_logged`` is not read at all;
    * saturated: over the last 10 % of the run the command is at ±``u_limit`` more than
      half of the time (a rail-to-rail limit cycle, or pinned at one rail);
    * ok otherwise.

    Parameters
    ----------
    log : mapping
        Columns ``y``, ``u``, ``q``, ``qdot``, ``Q``, ``Qdot`` as :mod:`piezoctl.recorder`.
    u_limit : float
        The controller's voltage limit [V].
    not_logged : collection of str, optional
        State columns the engine does not log (NaN by construction, e.g. the state estimate
        of ``run --remote firmware:...``, which stays on the target): not judged.

    Returns
    -------
    Verdict
    """
    y, u = np.asarray(log["y"], float), np.asarray(log["u"], float)
    n = len(y)
    if n == 0:
        return Verdict(OK, "no samples")
    judged = [c for c in STATE_COLUMNS if c not in not_logged]
    states = np.column_stack([np.asarray(log[c], float) for c in judged]) if judged \
        else np.zeros((n, 0))
    if not (np.all(np.isfinite(y)) and np.all(np.isfinite(u)) and np.all(np.isfinite(states))):
        k = int(np.argmax(~(np.isfinite(y) & np.isfinite(u) & np.all(np.isfinite(states), 1))))
        return Verdict(UNSTABLE, f"non-finite state or command at sample {k}")
    peak = float(np.max(np.abs(y)))
    if peak > TIP_RANGE_M:
        k = int(np.argmax(np.abs(y) > TIP_RANGE_M))
        return Verdict(UNSTABLE, f"tip {y[k]:.3g} m at sample {k} is beyond the sensor range "
                                 f"±{TIP_RANGE_M:g} m: diverged")
    tail = u[n - max(1, int(math.ceil(TAIL_FRACTION * n))):]
    at_limit = float(np.mean(np.abs(tail) >= u_limit * (1 - 1e-6)))
    if at_limit > SATURATED_FRACTION:
        both = bool(np.any(tail > 0.99 * u_limit) and np.any(tail < -0.99 * u_limit))
        how = "rail to rail" if both else "at one rail"
        return Verdict(SATURATED, f"the command is at ±{u_limit:g} V {at_limit:.0%} of the "
                                  f"last {TAIL_FRACTION:.0%} of the run, {how}")
    return Verdict(OK, f"peak |tip| {peak:.3g} m, at the limit {at_limit:.0%} of the last "
                       f"{TAIL_FRACTION:.0%}")


@dataclass(frozen=True)
class SampleLoss:
    """The samples of a host-loop run that have no row in its log.

    Attributes
    ----------
    expected : int
        Samples the run covered: ``n_expected`` (a completed run: all of them), else up to
        the last logged one.
    missed : int
        Samples without a row (never acted on: lost on the link, skipped as older than a
        newer one, or dropped from a full ring).
    gaps : tuple of (int, int)
        Each run of consecutive missed samples as (first sample index, length).
    """

    expected: int
    missed: int
    gaps: tuple[tuple[int, int], ...]

    @property
    def fraction(self) -> float:
        """``missed / expected`` (0 for no samples)."""
        return self.missed / self.expected if self.expected else 0.0

    @property
    def longest_gap(self) -> int:
        """The longest gap in periods (0: none)."""
        return max((g for _, g in self.gaps), default=0)


def sample_loss(t: np.ndarray, Ts: float, n_expected: int | None = None) -> SampleLoss:
    """The missed samples of a log from its time column (``t = k Ts`` of each row).

    Parameters
    ----------
    t : ndarray
        The log's ``t`` column [s].
    Ts : float
        The control period [s].
    n_expected : int, optional
        Samples the run was to cover (a completed run: the experiment's ``n_steps``, so a
        tail that never came counts); None: up to the last logged sample.

    Returns
    -------
    SampleLoss
    """
    k = np.rint(np.asarray(t, float) / Ts).astype(np.int64)
    if k.size == 0:
        return SampleLoss(int(n_expected or 0), int(n_expected or 0),
                          ((0, int(n_expected)),) if n_expected else ())
    end = int(k[-1]) + 1 if n_expected is None else max(int(n_expected), int(k[-1]) + 1)
    edges = np.concatenate(([-1], k, [end]))
    lengths = np.diff(edges) - 1
    at = np.flatnonzero(lengths > 0)
    gaps = tuple((int(edges[i] + 1), int(lengths[i])) for i in at)
    return SampleLoss(end, int(np.sum(lengths[at])), gaps)


def loss_verdict(loss: SampleLoss) -> Verdict | None:
    """``degraded`` when more than :data:`MISSED_FRACTION_LIMIT` of the samples were missed
    or one gap is longer than :data:`MISSED_GAP_LIMIT` periods; None otherwise.

    Parameters
    ----------
    loss : SampleLoss

    Returns
    -------
    Verdict or None
    """
    frac_over = loss.missed > MISSED_FRACTION_LIMIT * loss.expected
    gap_over = loss.longest_gap > MISSED_GAP_LIMIT
    if not (frac_over or gap_over):
        return None
    return Verdict(DEGRADED, f"{loss.missed} of {loss.expected} samples missed "
                             f"({loss.fraction:.2%}, limit {MISSED_FRACTION_LIMIT:.0%}), longest "
                             f"gap {loss.longest_gap} periods (limit {MISSED_GAP_LIMIT}): the log "
                             "is not a valid record of the law")


def run_verdict(log: Mapping[str, np.ndarray], u_limit: float, Ts: float,
                n_expected: int | None = None, not_logged: Collection[str] = ()) -> Verdict:
    """Judge a completed host-loop run: :func:`loss_verdict` first (a run that lost samples
    is ``degraded``, whatever its log would say), then :func:`sim_verdict`.

    Parameters
    ----------
    log : mapping
        The run's columns (``t`` among them).
    u_limit : float
        The controller's voltage limit [V].
    Ts : float
        The control period [s].
    n_expected : int, optional
        The experiment's samples (see :func:`sample_loss`).
    not_logged : collection of str, optional
        As for :func:`sim_verdict`.

    Returns
    -------
    Verdict
    """
    law = sim_verdict(log, u_limit, not_logged)
    lost = loss_verdict(sample_loss(log["t"], Ts, n_expected))
    if lost is None:
        return law
    return Verdict(DEGRADED, f"{lost.reason}; the law's own verdict would be {law.kind}")


def deadline_misses(latency: np.ndarray, Ts: float, clock: str) -> int:
    """Deadline misses: samples whose command left more than one period after their
    measurement arrived (``latency > Ts``), in real time; 0 in lockstep (the bench waits
    for each command: there is no deadline). The one definition for the live view, the
    run summary and ``metrics.json``.

    Parameters
    ----------
    latency : ndarray
        Measurement arrival to command written, per sample [s].
    Ts : float
        The control period [s].
    clock : str
        ``"realtime"`` or ``"lockstep"`` (anything but real time has no deadlines).

    Returns
    -------
    int
    """
    if clock != "realtime":
        return 0
    return int(np.count_nonzero(np.asarray(latency, float) > Ts))


def corner_verdict(linear_stable: bool, spectral_radius: float, slowest_pole_rad_s: float,
                   nonlinear_stable: bool | None, time_at_limit_end_s: float,
                   duration_s: float | None) -> Verdict:
    """Judge one corner of the robustness box.

    * unstable: the linearized discrete loop has a pole outside the unit circle;
    * saturated: linearly stable, but the nonlinear run sits at the voltage limit at its end;
    * not settled: linearly stable and off the rails, but the error is above the tolerance at
      the end (the slowest pole's time constant says how long it would need);
    * ok otherwise (and with the linear analysis only: linearly stable).

    Parameters
    ----------
    linear_stable : bool
    spectral_radius : float
    slowest_pole_rad_s : float
        ``-ln(rho) / Ts``.
    nonlinear_stable : bool or None
        None when no nonlinear run was made.
    time_at_limit_end_s : float
        Time at the voltage limit over the end of the nonlinear run.
    duration_s : float or None
        The nonlinear run's length.

    Returns
    -------
    Verdict
    """
    if not linear_stable:
        return Verdict(UNSTABLE, f"spectral radius {spectral_radius:.6f} >= 1")
    if nonlinear_stable is None or nonlinear_stable:
        return Verdict(OK, f"spectral radius {spectral_radius:.6f}")
    if time_at_limit_end_s > 0:
        return Verdict(SATURATED, f"at the voltage limit {time_at_limit_end_s:.3g} s at the end")
    tau = 1.0 / slowest_pole_rad_s if slowest_pole_rad_s > 0 else math.inf
    run = f" vs a {duration_s:g} s run" if duration_s else ""
    return Verdict(NOT_SETTLED, f"slowest pole {slowest_pole_rad_s:.3g} rad/s: time constant "
                                f"{tau:.3g} s{run}")


def worst(verdicts: list[Verdict]) -> str:
    """The verdict a set of corners reports: the first of :data:`PRECEDENCE` present.

    Parameters
    ----------
    verdicts : list of Verdict

    Returns
    -------
    str
        The worst kind present, ``"ok"`` if none.
    """
    kinds = {v.kind for v in verdicts}
    return next((k for k in PRECEDENCE if k in kinds), OK)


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
        """The host's own plausibility ranges (:mod:`piezoctl.runner`: a reading beyond
        them stops ``run`` with a sensor fault)."""
        from piezoctl.sensor_limits import CHARGE_RANGE_C, CURRENT_RANGE_A, TIP_RANGE_M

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


def with_flags(law: Verdict, *flags: Verdict | None) -> Verdict:
    """The verdict of a run: the law's own (:func:`sim_verdict`, :func:`run_verdict`) or a
    flag (:func:`noise_verdict`, :func:`range_verdict`), whichever comes first in
    :data:`PRECEDENCE`; the others' reasons follow in the reason.

    Parameters
    ----------
    law : Verdict
    *flags : Verdict or None

    Returns
    -------
    Verdict
    """
    present = [law, *(f for f in flags if f is not None)]
    if len(present) == 1:
        return law
    first = min(present, key=lambda v: PRECEDENCE.index(v.kind))
    rest = [v for v in present if v is not first and v.kind != OK]
    if not rest:
        return first
    return Verdict(first.kind, first.reason + "; also " +
                   "; ".join(f"{v.kind}: {v.reason}" for v in rest))


def log_flags(log: Mapping[str, np.ndarray], Ts: float, *, f_ref: float = 0.0,
              slew_v_per_s: float = math.inf, front_end: FrontEnd | None = None,
              judge_noise: bool = True, not_logged: Collection[str] = (),
              u_limit: float | None = None) -> tuple[dict[str, Any], list[Verdict]]:
    """The figures and flags (noisy, out of range) of a ``sim`` or ``run`` log, the same
    judgment as each corner of ``robust --bench`` (:mod:`piezoctl.robust_chain`).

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
