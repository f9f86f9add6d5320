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
from dataclasses import dataclass

import numpy as np
from piezoctl_core.experiment import TIP_RANGE_M

from piezoctl.logs.chain_verdict import (
    SLEW_FRACTION_LIMIT,
    U_NOISE_CUTOFF_FACTOR,
    U_NOISE_CUTOFF_MIN_HZ,
    U_NOISE_LIMIT_V,
    FrontEnd,
    log_flags,
    noise_verdict,
    range_verdict,
    u_noise_rms,
)
from piezoctl.logs.verdict_kinds import (
    DEGRADED,
    EXIT_CODES,
    NOISY,
    NOT_SETTLED,
    OK,
    OUT_OF_RANGE,
    PRECEDENCE,
    SATURATED,
    UNSTABLE,
    Verdict,
    with_flags,
    worst,
)

__all__ = [
    "DEGRADED", "EXIT_CODES", "MISSED_FRACTION_LIMIT", "MISSED_GAP_LIMIT", "NOISY",
    "NOT_SETTLED", "OK", "OUT_OF_RANGE", "PRECEDENCE", "SATURATED", "SATURATED_FRACTION",
    "SLEW_FRACTION_LIMIT", "STATE_COLUMNS", "TAIL_FRACTION", "U_NOISE_CUTOFF_FACTOR",
    "U_NOISE_CUTOFF_MIN_HZ", "U_NOISE_LIMIT_V", "UNSTABLE", "FrontEnd", "SampleLoss",
    "Verdict", "corner_verdict", "deadline_misses", "log_flags", "loss_verdict",
    "noise_verdict", "range_verdict", "run_verdict", "sample_loss", "sim_verdict",
    "u_noise_rms", "with_flags", "worst",
]

#: The part of a run the verdict looks at: its last 10 %.
TAIL_FRACTION = 0.10
#: A run is saturated when the command is at the limit for more than this fraction of the tail.
SATURATED_FRACTION = 0.5

#: A host-loop run is degraded when it missed more than this fraction of its samples ...
MISSED_FRACTION_LIMIT = 0.01
#: ... or when one gap (consecutive samples without a row in the log) is longer than this
#: many periods.
MISSED_GAP_LIMIT = 10

#: The state columns a closed-loop verdict reads (when the engine logs them).
STATE_COLUMNS = ("q", "qdot", "Q", "Qdot")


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
        Columns ``y``, ``u``, ``q``, ``qdot``, ``Q``, ``Qdot`` as :mod:`piezoctl.logs.recorder`.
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
