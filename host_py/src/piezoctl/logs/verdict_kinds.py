"""A verdict's kinds, exit codes and precedence (:class:`Verdict`, :data:`PRECEDENCE`):
the vocabulary :mod:`piezoctl.logs.verdict` (the loop's own verdicts) and
:mod:`piezoctl.logs.chain_verdict` (the chain's: noisy, out of range) share.
"""

from __future__ import annotations

from dataclasses import dataclass

from piezoctl.exitcodes import (
    EXIT_DEGRADED,
    EXIT_NOISY,
    EXIT_NOT_SETTLED,
    EXIT_OK,
    EXIT_OUT_OF_RANGE,
    EXIT_SATURATED,
    EXIT_UNSTABLE,
)

__all__ = ["DEGRADED", "EXIT_CODES", "NOISY", "NOT_SETTLED", "OK", "OUT_OF_RANGE",
           "PRECEDENCE", "SATURATED", "UNSTABLE", "Verdict", "with_flags", "worst"]

OK, UNSTABLE, SATURATED, NOT_SETTLED = "ok", "unstable", "saturated", "not settled"
DEGRADED = "degraded"
NOISY, OUT_OF_RANGE = "noisy", "out of range"
EXIT_CODES = {OK: EXIT_OK, UNSTABLE: EXIT_UNSTABLE, SATURATED: EXIT_SATURATED,
              NOT_SETTLED: EXIT_NOT_SETTLED, DEGRADED: EXIT_DEGRADED, NOISY: EXIT_NOISY,
              OUT_OF_RANGE: EXIT_OUT_OF_RANGE}
#: Worst first: the verdict a run with several of them reports (module docstring).
PRECEDENCE = (DEGRADED, UNSTABLE, NOISY, OUT_OF_RANGE, SATURATED, NOT_SETTLED, OK)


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
