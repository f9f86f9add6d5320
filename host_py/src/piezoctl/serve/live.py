"""Live changes: parameters the controlling client changes while the loop runs.

The server validates a change in its own thread (the files' rules, the front end's tip
range, ``u_limit`` in (0, 80] V and not above the run's start value, the C law's own
parameter check by building the new law), then hands it to the loop through a single slot
(:class:`LiveChanges`, a one-element deque: one ``append`` by the server, one ``popleft``
by the loop, no lock). The loop (:func:`piezoctl.engines.host_loop._python_loop`) looks at
the slot once per sample, before it computes the reference: a change takes effect at that
sample boundary, for that sample and all after it. The loop never waits on the server:
an empty slot costs it one truth test.

What changes live: :data:`LIVE_KEYS`. The reference's amplitude, offset and frequency
(the new reference is evaluated at the same ``t = k Ts``: the law keeps its memory),
``controller.u_limit`` and the gains ``gains.lambda``, ``gains.delta_d``
(:data:`GAIN_FIELDS`): the law is built again with them and re-initialised at the
boundary, so its memory (the integral, the hysteresis estimate) starts again, as
``pz_<law>_init`` does. Everything else is taken between runs.

The learning feedforward (``[learning]``, docs/learning.md) runs in the served loop too;
the controlling client freezes, unfreezes or resets it (:func:`learning`, ``POST
/api/learning``) through the same slot: a freeze or an unfreeze at the next sample, a reset
(table 0, learning armed) at the next period boundary of the table, so it stays in phase
with the reference. Each is recorded in ``live_changes`` like the other changes, with the
learning as the loop has it after it (``read_back["learning"]``). With ``[learning]`` the
reference is not changed live (the table is learned for it): between runs.
"""

from __future__ import annotations

import collections
import json
import logging
import math
import threading
import time
from pathlib import Path
from typing import Any, NamedTuple

from piezoctl_core.config import ConfigError

from piezoctl.errors import PiezoctlError

log = logging.getLogger("piezoctl.serve")

__all__ = ["GAIN_FIELDS", "LEARNING_ACTIONS", "LIVE_KEYS", "Busy", "LiveChange", "LiveChanges",
           "learning", "record_live", "set_live"]

#: The law's gains taken live (the preset's ``[gains]`` name -> the parameter field), for
#: a law that has them (ICSMC, CSMC); live only: between runs the preset file has them.
GAIN_FIELDS = {"gains.lambda": "lam", "gains.delta_d": "delta_d"}
#: The ``--set`` keys a run takes while it runs (and the gains).
LIVE_KEYS = ("reference.amplitude", "reference.offset", "reference.frequency",
             "controller.u_limit", *GAIN_FIELDS)


class Busy(PiezoctlError, RuntimeError):
    """The bench cannot do that now (a run is under way, or none is); the message says why."""


class LiveChange(NamedTuple):
    """One validated change, ready for the loop.

    Attributes
    ----------
    changes : dict
        The ``--set`` keys and values asked for.
    reference : callable or None
        The new reference (None: unchanged).
    law : object or None
        The new law, initialised (None: unchanged).
    learning : str or None
        A learning action: ``"freeze"``, ``"unfreeze"`` or ``"reset"`` (None: none).
    """

    changes: dict[str, Any]
    reference: Any
    law: Any
    learning: str | None = None


class LiveChanges:
    """The single-slot handoff between the server and a running loop (module docstring).

    Attributes
    ----------
    slot : collections.deque
        At most one :class:`LiveChange` waiting for the loop.
    applied : list of dict
        Each change the loop took: ``sample`` (the first sample it acted on), ``t`` [s],
        ``set`` (the keys and values) and ``read_back`` (the loop's own values after it).
    reference, law : object
        What the loop uses now (bound by the loop at its start, swapped at each change).
    learn : piezoctl.engines.learning_host.HostLearning or None
        The loop's learning feedforward (None: the experiment has no ``[learning]``).
    """

    def __init__(self, Ts: float) -> None:
        self.Ts = float(Ts)
        self.slot: collections.deque[LiveChange] = collections.deque(maxlen=1)
        self.applied: list[dict[str, Any]] = []
        self.reference: Any = None
        self.law: Any = None
        self.learn: Any = None
        self.bound = threading.Event()
        self.closed = False  # set by the loop after its last sample
        self._post = threading.Lock()  # server side only: one poster at a time

    # --- the loop's side (no lock, no wait) -----------------------------------------

    def bind(self, reference: Any, law: Any, learning: Any = None) -> None:
        """The loop's reference and law at its start (called by the loop).

        Parameters
        ----------
        reference : callable
            The reference r(t) the loop evaluates.
        law : object
            The law it steps.
        learning : HostLearning, optional
            Its learning feedforward.
        """
        self.reference, self.law, self.learn = reference, law, learning
        self.bound.set()

    def take(self, k: int) -> tuple[Any, Any]:
        """Take the waiting change at the boundary of sample ``k`` (called by the loop,
        only when the slot holds one); returns the reference and law to use from ``k``.
        A learning reset waits in the slot for the table's next period boundary."""
        ch = self.slot[0]
        if ch.learning == "reset" and self.learn is not None and \
                not self.learn.at_boundary(k):
            return self.reference, self.law
        self.slot.popleft()
        if ch.reference is not None:
            self.reference = ch.reference
        if ch.law is not None:
            self.law = ch.law
        if ch.learning is not None and self.learn is not None:
            self.learn.apply(k, ch.learning)
        self.applied.append({"sample": k, "t": k * self.Ts, "set": dict(ch.changes),
                             "read_back": self.values()})
        return self.reference, self.law

    # --- the server's side ------------------------------------------------------------

    def values(self) -> dict[str, Any]:
        """The live parameters as the loop has them (its reference and law objects)."""
        ref, law = self.reference, self.law
        params = getattr(law, "params", None)
        out = {"reference.amplitude": getattr(ref, "amplitude", None),
               "reference.offset": getattr(ref, "offset", None),
               "reference.frequency": getattr(ref, "frequency", None),
               "controller.u_limit": (float(params.u_limit) if params is not None
                                      else None)}
        for key, name in GAIN_FIELDS.items():
            if hasattr(params, name):
                out[key] = float(getattr(params, name))
        if self.learn is not None:
            out["learning"] = self.learn.state()
        return out

    def post(self, change: LiveChange, alive: Any, wait: float = 5.0) -> dict[str, Any] | None:
        """Hand ``change`` to the loop and wait (at most ``wait`` s) until it took it.

        Parameters
        ----------
        change : LiveChange
            Validated.
        alive : callable
            Whether the loop's thread still runs (and :attr:`closed`: the loop is past its
            last sample).
        wait : float, optional
            Seconds to wait for the loop to take it.

        Returns
        -------
        dict or None
            The entry of :attr:`applied` (sample, read-back), or None when the loop ended
            (or did not take it in time: then it is withdrawn, if still there).
        """
        with self._post:
            n = len(self.applied)
            self.slot.append(change)
            end = time.monotonic() + wait
            while len(self.applied) == n and alive() and not self.closed and \
                    time.monotonic() < end:
                time.sleep(0.0005)
            if len(self.applied) > n:
                return self.applied[n]
            try:  # not taken: withdraw it
                self.slot.remove(change)
            except ValueError:  # the loop popped it meanwhile: it is being applied
                end = time.monotonic() + 1.0
                while len(self.applied) == n and time.monotonic() < end:
                    time.sleep(0.0005)
            return self.applied[n] if len(self.applied) > n else None


def set_live(session: Any, changes: dict[str, Any]) -> dict[str, Any]:
    """A change during a run: validated here (module docstring), taken by the loop at a
    sample boundary; the read-back is the loop's own.

    Parameters
    ----------
    session : BenchSession
        The session whose run takes it.
    changes : dict
        :data:`LIVE_KEYS` and their values.

    Returns
    -------
    dict
        The session's parameters and ``live``: the entry of :attr:`LiveChanges.applied`.

    Raises
    ------
    ConfigError
        A key that is not live, or a value the files, the front end or the C refuse.
    Busy
        The run had not reached sample 0, or ended before taking a gain change.
    """
    from piezoctl_core.experiment import Experiment


    not_live = [k for k in changes if k not in LIVE_KEYS]
    if not_live:
        raise ConfigError("--set", not_live[0], "is not taken during a run (live: "
                          f"{', '.join(LIVE_KEYS)}); stop the run, then set it")
    end = time.monotonic() + 5.0  # a run just started: its loop binds before sample 0
    while (session._live is None or not session._live.bound.is_set()) and session.running() \
            and time.monotonic() < end:
        time.sleep(0.001)
    live = session._live
    if not session.running() or (live is not None and live.closed):
        return _ended_meanwhile(session, changes)
    if live is None or not live.bound.is_set():
        raise Busy("the run has not reached its first sample yet: set again")
    # the gains are the preset's: not --set keys, checked here (as the file: positive)
    merged = {**session.overrides, **{k: v for k, v in changes.items()
                                   if k not in GAIN_FIELDS}}
    exp = session._validated(Experiment.load(session.name, merged))
    law = live.law
    params = getattr(law, "params", None)
    ref_keys = any(k.startswith("reference.") for k in changes)
    if ref_keys and live.learn is not None:
        raise ConfigError("--set", next(k for k in changes if k.startswith("reference.")),
                          "the learning's table is learned for this reference: change it "
                          "between runs (or reset the learning: /api/learning)")
    if ref_keys and (getattr(law, "driven", False) or hasattr(law, "step_ff")):
        raise ConfigError("--set", next(iter(changes)), f"the law {exp.controller!r} "
                          "plays a table made from the reference before sample 0; "
                          "change the reference between runs")
    fields: dict[str, float] = {}
    for key, name in GAIN_FIELDS.items():
        if key not in changes:
            continue
        v = changes[key]
        if not hasattr(params, name):
            raise ConfigError("--set", key, f"the law {exp.controller!r} has no "
                              f"[gains] {key.partition('.')[2]}")
        if isinstance(v, bool) or not isinstance(v, int | float) or not (
                math.isfinite(v) and v > 0):
            raise ConfigError("--set", key, f"must be a positive number, got {v!r}")
        fields[name] = float(v)
    if "controller.u_limit" in changes:
        u = float(changes["controller.u_limit"])
        if u > session._run_u_limit:
            raise ConfigError("--set", "controller.u_limit", f"{u:g} V is above the "
                              f"run's start value {session._run_u_limit:g} V: during a run "
                              "u_limit only goes down (or back up to it)")
        fields["u_limit"] = u
    new_law = None
    if fields:
        if not hasattr(params, "with_") or not hasattr(law, "set_u_filter"):
            raise ConfigError("--set", next(iter(changes)), f"the law "
                              f"{exp.controller!r} does not take live parameters")
        new_law = type(law)(params.with_(**fields), law.precision)  # the C checks them
        new_law.set_u_filter(law.u_filter)
    change = LiveChange(dict(changes), exp.reference if ref_keys else None, new_law)
    got = live.post(change, session.running)
    if got is None:
        return _ended_meanwhile(session, changes)
    with session._lock:  # the next run starts with them too
        session.overrides, session.exp = merged, exp
    log.info("live change at sample %d: %s", got["sample"],
             json.dumps(changes, default=str))
    return {**session.params(), "live": got}

def _ended_meanwhile(session: Any, changes: dict[str, Any]) -> dict[str, Any]:
    """The run ended before its loop took ``changes``: they are for the next run (the
    gains, live only, are refused)."""

    if any(k in GAIN_FIELDS for k in changes):
        raise Busy("the run ended before the loop took the change: nothing changed")
    return session._set_next(changes)


#: The learning actions of ``POST /api/learning``.
LEARNING_ACTIONS = ("freeze", "unfreeze", "reset")


def learning(session: Any, action: str) -> dict[str, Any]:
    """Freeze, unfreeze or reset the running loop's learning feedforward (``[learning]``):
    handed to the loop through the slot and taken at a sample boundary (a reset at the
    table's next period boundary); the answer is what the loop has after it.

    Parameters
    ----------
    session : BenchSession
        The session whose run takes it.
    action : {"freeze", "unfreeze", "reset"}

    Returns
    -------
    dict
        ``learning``: the loop's learning after it (updates, frozen, frozen_at_sample,
        table_peak_m), and ``live``: the entry of :attr:`LiveChanges.applied`.

    Raises
    ------
    ConfigError
        No ``[learning]`` in the experiment, or an unknown action.
    Busy
        No run is under way, it has not reached sample 0, or it ended before the loop
        took the action.
    """
    exp = session.exp
    if action not in LEARNING_ACTIONS:
        raise ConfigError(exp.source, "learning", f"{action!r}: one of "
                          f"{', '.join(LEARNING_ACTIONS)}")
    if getattr(exp, "learning", None) is None:
        raise ConfigError(exp.source, "learning", f"{action}: {exp.name} has no "
                          "[learning] table: nothing to freeze or reset")
    end = time.monotonic() + 10.0  # a run just started: its learning filter is being made
    while (session._live is None or not session._live.bound.is_set()) and session.running() \
            and time.monotonic() < end:
        time.sleep(0.001)
    live = session._live
    if not session.running() or live is None or live.closed:
        raise Busy(f"learning {action}: no run is under way (each run starts from "
                   "[learning] table, 0 by default)")
    if not live.bound.is_set():
        raise Busy("the run has not reached its first sample yet: ask again")
    if live.learn is None:  # pragma: no cover - a [learning] experiment's loop has one
        raise ConfigError(exp.source, "learning", f"{action}: the loop runs no learning")
    got = live.post(LiveChange({"learning": action}, None, None, action), session.running)
    if got is None:
        raise Busy(f"learning {action}: the run ended before the loop took it")
    log.info("learning %s at sample %d: %s", action, got["sample"],
             json.dumps(got["read_back"].get("learning"), default=str))
    return {"learning": got["read_back"].get("learning"), "live": got}


def record_live(out: Path, applied: list[dict[str, Any]]) -> None:
    """The run's live changes into its ``log.meta.json`` (``live_changes``: each with the
    first sample it acted on).

    Parameters
    ----------
    out : Path
        The run's folder.
    applied : list of dict
        :attr:`LiveChanges.applied`.
    """
    from piezoctl.logs.logfiles import META_NAME

    path = out / META_NAME
    try:
        meta = json.loads(path.read_text())
    except (OSError, ValueError):
        return
    meta["live_changes"] = list(applied)
    path.write_text(json.dumps(meta, indent=2, default=str) + "\n")
