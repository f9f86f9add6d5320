"""The one result every engine returns: :class:`RunResult` (log, metrics, verdict, meta).

``piezoctl sim`` (:func:`piezoctl.engines.sim.simulate`), ``piezoctl run``
(:func:`piezoctl.engines.runner.run_experiment`) and ``piezoctl target run``
(:func:`piezoctl.engines.target.run_on_target`) hand back the same type, so a script, a
report or a plot reads a run the same way whichever engine closed the loop.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from piezoctl.exitcodes import EXIT_HANGUP, EXIT_INTERRUPT, EXIT_TERMINATED

__all__ = ["RunResult"]

_SIGNAL_CODES = (EXIT_INTERRUPT, EXIT_TERMINATED, EXIT_HANGUP)


@dataclass
class RunResult:
    """What a run produced, whichever engine ran it.

    Parameters
    ----------
    log : dict of str to numpy.ndarray
        Every column of ``log.csv`` (SI units), one value per sample done.
    metrics : dict
        The figures of ``metrics.json``.
    verdict : Verdict or None, optional
        The run's verdict (:mod:`piezoctl.logs.verdict`) when the engine judged it
        (``sim``; None where the command judges, e.g. a host run's loss first).
    meta : dict, optional
        What the engine says about the run: ``engine`` (``"c"``, ``"python"``,
        ``"c-loop"``, ``"python-loop"``, ``"target"``), experiment, plant, controller, ...
    experiment : Experiment, optional
        The experiment run.
    out_dir : Path, optional
        The folder written (None: nothing written).
    exit_code : int, optional
        The exit code of the command for this run (0: completed; a signal's 130, 143,
        129; a host run's link or device fault, :mod:`piezoctl.exitcodes`).
    reason : str, optional
        Why the run ended, in words.
    wall_time_s : float, optional
        Wall time of the run [s].
    info : dict, optional
        A target run's device info (``piezoctl target info``).
    faults : list of dict, optional
        A target run's fault records.
    """

    log: dict[str, np.ndarray] = field(repr=False)
    metrics: dict[str, Any]
    verdict: Any = None
    meta: dict[str, Any] = field(default_factory=dict)
    experiment: Any = field(default=None, repr=False)
    out_dir: Path | None = None
    exit_code: int = 0
    reason: str = "completed"
    wall_time_s: float = math.nan
    info: dict[str, Any] = field(default_factory=dict)
    faults: list[dict[str, Any]] = field(default_factory=list)

    @property
    def steps(self) -> int:
        """Samples in the log."""
        t = self.log.get("t") if self.log is not None else None
        return 0 if t is None else int(np.size(t))

    @property
    def stopped(self) -> int:
        """The exit code of a run stopped by Ctrl-C, SIGTERM or SIGHUP (130, 143, 129;
        :mod:`piezoctl.signals`), else 0: its log holds the samples done."""
        return self.exit_code if self.exit_code in _SIGNAL_CODES else 0
