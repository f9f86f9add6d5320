"""Honest verdicts on a closed-loop run: ok, diverged (unstable), saturated, not settled.

Kept apart from the simulation engines (``sim``, ``robust``): a verdict is a judgment on a
finished log, whatever produced it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from piezoctl_core.experiment import TIP_RANGE_M

from piezoctl.exitcodes import EXIT_NOT_SETTLED, EXIT_OK, EXIT_SATURATED, EXIT_UNSTABLE

#: The part of a run the verdict looks at: its last 10 %.
TAIL_FRACTION = 0.10
#: A run is saturated when the command is at the limit for more than this fraction of the tail.
SATURATED_FRACTION = 0.5

OK, UNSTABLE, SATURATED, NOT_SETTLED = "ok", "unstable", "saturated", "not settled"
EXIT_CODES = {OK: EXIT_OK, UNSTABLE: EXIT_UNSTABLE, SATURATED: EXIT_SATURATED,
              NOT_SETTLED: EXIT_NOT_SETTLED}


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


def sim_verdict(log: Mapping[str, np.ndarray], u_limit: float) -> Verdict:
    """Judge a simulated run from its log.

    * unstable: a non-finite tip, state or command, or the tip beyond the sensor range
      ±``TIP_RANGE_M`` (the loop diverged);
    * saturated: over the last 10 % of the run the command is at ±``u_limit`` more than
      half of the time (a rail-to-rail limit cycle, or pinned at one rail);
    * ok otherwise.

    Parameters
    ----------
    log : mapping
        Columns ``y``, ``u``, ``q``, ``qdot``, ``Q``, ``Qdot`` as :mod:`piezoctl.recorder`.
    u_limit : float
        The controller's voltage limit [V].

    Returns
    -------
    Verdict
    """
    y, u = np.asarray(log["y"], float), np.asarray(log["u"], float)
    n = len(y)
    if n == 0:
        return Verdict(OK, "no samples")
    states = np.column_stack([np.asarray(log[c], float) for c in ("q", "qdot", "Q", "Qdot")])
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
    """The verdict a set of corners reports: unstable before saturated before not settled.

    Parameters
    ----------
    verdicts : list of Verdict

    Returns
    -------
    str
        The worst kind present, ``"ok"`` if none.
    """
    kinds = {v.kind for v in verdicts}
    for k in (UNSTABLE, SATURATED, NOT_SETTLED):
        if k in kinds:
            return k
    return OK
