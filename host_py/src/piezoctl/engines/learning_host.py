"""The learning feedforward in ``piezoctl sim`` and in the host loops of ``piezoctl run``
and ``piezoctl serve`` (issue 21, docs/learning.md).

The same C as the firmware servo and its float32 twin (``pz_ilc_step`` of
``controller_c/include/pz/pz_ilc.h``): the C engines (the batch engine
``host_py/csrc/pz_batch.c``, the real-time loop ``host_py/csrc/pz_rtloop.c``) call it per
sample themselves; the Python loops (``sim --engine python``, ``run --loop python``,
``serve``) call it through cffi with :class:`HostLearning`, with the same conversions to
``pz_real``, so both give the same log to the last bit. Per sample k >= :attr:`start`::

    e = (pz_real) r(k) - (pz_real) tip(k)      the measured tip (sim: the sensors' reading)
    c = pz_ilc_step(e, held)                   held: the last sample's output saturated
    the law follows (pz_real) r(k) + c         (icsmc_ff: r_f(k) + c, the derivatives as they are)

The learning filter is made as ``piezoctl learn`` makes it
(:func:`piezoctl.engines.learning_twin.learning_params`: the design model's loop measured
on the float32 twin, with the experiment's observer, else ``strong_kalman``); the first
whole periods (:func:`~piezoctl.engines.learning_twin.warm_periods`) are not learned from.
A law fault, a stop other than completion (a fault, a link error, Ctrl-C) and a tip reading
out of the sensor's range freeze it (``frozen by the loop``). The run saves the table as
``learning_table.csv`` in its folder (``[learning] table = DIR`` starts a later run from
it) and records the learning in ``metrics.json`` (``learning``).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from piezoctl.laws.learning import Ilc, IlcParams, LearningError, save_table

__all__ = ["DEFAULT_OBSERVER", "HostLearning", "prepare", "summary"]

#: The observer of the twin the learning filter is made on when the run has none (as
#: ``piezoctl learn``'s default).
DEFAULT_OBSERVER = "strong_kalman"
_SATURATED = 0x0100  # PZ_STATUS_SATURATED
_FAULT_MASK = 0x00FF  # PZ_FAULT_MASK
_F32 = np.float32
_NOT_FROZEN = 0xFFFFFFFF
#: The learning filters made so far (the twin's loop measurement takes seconds), by
#: experiment and observer.
_FILTERS: dict[tuple, IlcParams] = {}


@dataclass
class HostLearning:
    """The learning of one run: the C instance and what the loop needs around it.

    Attributes
    ----------
    ilc : Ilc
        The C learning (``ilc.table()``, ``ilc.frozen_why()``).
    params : IlcParams
        Its parameters (the filter from the model, the table it starts from).
    start : int
        The first sample it runs at (a whole number of periods: the warm periods).
    precision : {"f64", "f32"}
        The C build (that of the law).
    amplitude : float
        The reference's amplitude [m] (the per-period figures in % of it).
    observer : str
        The observer of the twin the filter was made on.
    frozen_at : int or None
        The first sample after which the learning was frozen (None: it was not).
    held : bool
        The last sample's output saturated (that sample teaches nothing).
    pending_reset : bool
        ``piezoctl serve``: a reset waits for the next period boundary.
    actions : list of dict
        ``piezoctl serve``: the freezes, unfreezes and resets the loop took (sample, do).
    """

    ilc: Ilc
    params: IlcParams
    start: int
    precision: str
    amplitude: float
    observer: str
    frozen_at: int | None = None
    held: bool = False
    pending_reset: bool = False
    actions: list[dict[str, Any]] = field(default_factory=list)

    @property
    def n(self) -> int:
        """Samples per period."""
        return self.params.n

    # --- the Python loops, per sample (the order of pz_batch.c / pz_rtloop.c) ---------

    def step(self, k: int, r: float, tip: float) -> float | None:
        """The correction for sample ``k`` from its reference and measured tip; None
        before :attr:`start` (the law then follows r as without learning).

        Parameters
        ----------
        k : int
            Sample index.
        r : float
            The reference [m].
        tip : float
            The measured tip [m].
        """
        if k < self.start:
            return None
        if self.precision == "f32":
            e = float(_F32(_F32(r) - _F32(tip)))
        else:
            e = r - tip
        return self.ilc.step(e, self.held)

    def law_ref(self, r: float, c: float | None) -> float:
        """The reference the law follows: ``(pz_real) r + c`` (``r`` itself when ``c`` is
        None).

        Parameters
        ----------
        r : float
            The reference (or the feedforward's r_f) [m].
        c : float or None
            The correction of :meth:`step`.
        """
        if c is None:
            return r
        if self.precision == "f32":
            return float(_F32(_F32(r) + _F32(c)))
        return r + c

    def after(self, k: int, status: int) -> None:
        """After the law's step of sample ``k``: the hold of the next sample, a law fault
        freezes, when it froze.

        Parameters
        ----------
        k : int
            Sample index.
        status : int
            The law's status word of that sample.
        """
        self.held = bool(status & _SATURATED)
        if status & _FAULT_MASK:
            self.ilc.freeze()
        if self.frozen_at is None and self.ilc.frozen:
            self.frozen_at = k

    def skip(self, k: int) -> None:
        """A sample the real-time loop did not act on: teaches nothing, keeps the phase."""
        if k >= self.start:
            self.ilc.step(0.0, True)

    def stop(self, k: int) -> None:
        """The run stopped at sample ``k`` (not completed): the table is frozen."""
        self.ilc.freeze()
        if self.frozen_at is None:
            self.frozen_at = k

    def from_c(self, frozen_k: int) -> None:
        """Take the C engine's ``ilc_frozen_k`` (UINT32_MAX: not frozen)."""
        self.frozen_at = None if int(frozen_k) == _NOT_FROZEN else int(frozen_k)

    # --- piezoctl serve: freeze, unfreeze, reset at a sample boundary ------------------

    def at_boundary(self, k: int) -> bool:
        """Whether sample ``k`` starts a period of the table (or the learning has not
        started yet): a reset there keeps the table in phase with the reference."""
        return k <= self.start or (k - self.start) % self.n == 0

    def apply(self, k: int, action: str) -> dict[str, Any]:
        """Apply a served ``action`` at the boundary of sample ``k`` (a reset only at
        :meth:`at_boundary`); returns the read-back (:meth:`state`).

        Parameters
        ----------
        k : int
            The sample it acts from.
        action : {"freeze", "unfreeze", "reset"}
        """
        if action == "freeze":
            self.ilc.freeze()
        elif action == "unfreeze":
            self.ilc.freeze(0)
        elif action == "reset":
            self.ilc.reset()
        else:  # validated by the server
            raise ValueError(f"learning: unknown action {action!r}")
        if self.ilc.frozen:
            if self.frozen_at is None:
                self.frozen_at = k
        else:
            self.frozen_at = None
        self.actions.append({"sample": k, "do": action})
        return self.state()

    def state(self) -> dict[str, Any]:
        """The learning as the loop has it: updates, frozen (why), the table's peak."""
        why = self.ilc.frozen_why()
        return {"updates": self.ilc.updates, "frozen": why or "learning",
                "frozen_at_sample": self.frozen_at,
                "table_peak_m": float(np.max(np.abs(self.ilc.table())))}

    # --- after the run ------------------------------------------------------------------

    def finish(self, log: dict[str, np.ndarray], out: Path | None, rate_hz: float
               ) -> dict[str, Any]:
        """Save the table into the run's folder (``out``; None: nothing written) and the
        record for ``metrics.json``: updates, why it froze and when, the peak |r - y| of
        every whole period [% of the amplitude].

        Parameters
        ----------
        log : dict
            The run's log columns (``r``, ``y``).
        out : Path or None
            The run's folder.
        rate_hz : float
            The sample rate (the table file's comment).
        """
        n = self.n
        err = np.asarray(log["r"]) - np.asarray(log["y"])
        per = [float(np.max(np.abs(err[j * n:(j + 1) * n])) / self.amplitude * 100)
               for j in range(err.size // n)] if self.amplitude > 0 else []
        rec: dict[str, Any] = {
            "kind": "ilc", "n": n, "harmonics": self.params.harmonics,
            "learned_harmonics": int(sum(1 for q in self.params.Q if q > 0)),
            "start_sample": self.start, "precision": self.precision,
            "filter_observer": self.observer, "started_from": self.params.table,
            "updates": self.ilc.updates, "frozen": self.ilc.frozen_why() or "still learning",
            "frozen_at_sample": self.frozen_at, "per_period_peak_pct": per,
        }
        if self.actions:
            rec["actions"] = list(self.actions)
        if out is not None:
            rec["table"] = str(save_table(out, self.ilc.table(), rate_hz))
        return rec


def summary(rec: dict[str, Any]) -> str:
    """One line for the user: how far it learned, why and when it froze, where the table is.

    Parameters
    ----------
    rec : dict
        :meth:`HostLearning.finish`'s record.
    """
    per = rec["per_period_peak_pct"]
    figs = f"; peak |r - y| per period {per[0]:.3g} % -> {per[-1]:.3g} %" if per else ""
    when = (f" after sample {rec['frozen_at_sample']}"
            if rec.get("frozen_at_sample") is not None else "")
    where = f"; table {rec['table']}" if rec.get("table") else ""
    return f"learning: {rec['updates']} updates, {rec['frozen']}{when}{figs}{where}"


def prepare(setup: Any, P_model: np.ndarray | None = None) -> HostLearning | None:
    """The learning of a resolved setup's experiment (``[learning]``), or None without one.

    The filter is :func:`~piezoctl.engines.learning_twin.learning_params` (made once per
    experiment and observer in this process); a ``[learning] table`` is loaded (a wrong
    file: :class:`~piezoctl_core.config.ConfigError`, one line naming it).

    Parameters
    ----------
    setup : Setup
        The run's setup (:func:`piezoctl.setup.resolve`): its experiment, observer, law.
    P_model : ndarray, optional
        The model's loop (default measured on the twin).
    """
    from piezoctl.engines.learning_twin import _amplitude, learning_params, warm_periods

    exp = setup.experiment
    if getattr(exp, "learning", None) is None:
        return None
    observer = setup.observer_name or DEFAULT_OBSERVER
    table = exp.learning.get("table")
    skip = ("learning.table", "experiment.duration")
    key = (exp.name, str(exp.source), observer,  # the twin is float32 whatever the run's
           repr(sorted((k, repr(v)) for k, v in exp.overrides.items()
                       if not k.startswith(skip))))
    params = _FILTERS.get(key)
    if params is None:
        params, _ = learning_params(exp, observer, P_model)
        _FILTERS[key] = params
    params = dataclasses.replace(params, table=table)
    try:
        ilc = Ilc(params, exp.precision)
    except LearningError as exc:  # a table file that does not fit: one line naming it
        from piezoctl_core.config import ConfigError

        raise ConfigError(exp.source, "learning.table", str(exc)) from None
    return HostLearning(ilc, params, warm_periods(exp) * params.n, exp.precision,
                        _amplitude(exp), observer)

