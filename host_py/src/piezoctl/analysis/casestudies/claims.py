"""What a case study is: the experiments it runs (:class:`Run`), the claims it checks
(:class:`ClaimResult`) and the verdict words.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

REPRODUCED = "reproduced"


NOT_REPRODUCED = "not reproduced"


CONDITIONAL = "reproduced only under stated conditions"


@dataclass
class ClaimResult:
    """One checked claim: the quote, what was measured, the verdict and why."""

    case: str
    figure: str
    quote: str
    measured: str
    verdict: str
    why: str
    values: dict[str, float] = field(default_factory=dict)

    @classmethod
    def checked(cls, case: str, figure: str, quote: str, measured: str, ok: bool, why: str,
                values: dict[str, float]) -> list[ClaimResult]:
        """The one claim of a check that reproduces it or not (``ok``), as a list.

        Parameters
        ----------
        case, figure, quote, measured, why, values
            As the fields.
        ok : bool
            REPRODUCED if true, else NOT_REPRODUCED.

        Returns
        -------
        list of ClaimResult
        """
        return [cls(case, figure, quote, measured, REPRODUCED if ok else NOT_REPRODUCED, why,
                    values)]


@dataclass(frozen=True)
class Run:
    """One simulation of a case: an experiment file, optionally modified."""

    label: str
    experiment: str
    changes: Mapping[str, Any] = field(default_factory=dict)

    def load(self):
        """The experiment file with :attr:`changes` applied."""
        from piezoctl_core.experiment import Experiment

        exp = Experiment.load(self.experiment)
        return replace(exp, **self.changes) if self.changes else exp


@dataclass(frozen=True)
class CaseStudy:
    """A case study: its runs, the evaluation of its claims and its figure."""

    name: str
    figure: str
    title: str
    runs: tuple[Run, ...]
    evaluate: Callable[[dict[str, Any]], list[ClaimResult]]
    plot: Callable[[dict[str, Any], Path], Path] | None = None
    special: Callable[[], dict[str, Any]] | None = None  # non-simulation work (Bode, robust)


def _um(x: float) -> str:
    return f"{x * 1e6:.3f} µm"


def _nm(x: float) -> str:
    return f"{x * 1e9:.2f} nm"
