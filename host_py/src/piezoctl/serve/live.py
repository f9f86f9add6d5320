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
"""

from __future__ import annotations

import collections
import threading
import time
from typing import Any, NamedTuple

__all__ = ["GAIN_FIELDS", "LIVE_KEYS", "LiveChange", "LiveChanges"]

#: The law's gains taken live (the preset's ``[gains]`` name -> the parameter field), for
#: a law that has them (ICSMC, CSMC); live only: between runs the preset file has them.
GAIN_FIELDS = {"gains.lambda": "lam", "gains.delta_d": "delta_d"}
#: The ``--set`` keys a run takes while it runs (and the gains).
LIVE_KEYS = ("reference.amplitude", "reference.offset", "reference.frequency",
             "controller.u_limit", *GAIN_FIELDS)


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
    """

    changes: dict[str, Any]
    reference: Any
    law: Any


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
    """

    def __init__(self, Ts: float) -> None:
        self.Ts = float(Ts)
        self.slot: collections.deque[LiveChange] = collections.deque(maxlen=1)
        self.applied: list[dict[str, Any]] = []
        self.reference: Any = None
        self.law: Any = None
        self.bound = threading.Event()
        self._post = threading.Lock()  # server side only: one poster at a time

    # --- the loop's side (no lock, no wait) -----------------------------------------

    def bind(self, reference: Any, law: Any) -> None:
        """The loop's reference and law at its start (called by the loop)."""
        self.reference, self.law = reference, law
        self.bound.set()

    def take(self, k: int) -> tuple[Any, Any]:
        """Take the waiting change at the boundary of sample ``k`` (called by the loop,
        only when the slot holds one); returns the reference and law to use from ``k``."""
        ch = self.slot.popleft()
        if ch.reference is not None:
            self.reference = ch.reference
        if ch.law is not None:
            self.law = ch.law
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
        return out

    def post(self, change: LiveChange, alive: Any, wait: float = 5.0) -> dict[str, Any] | None:
        """Hand ``change`` to the loop and wait (at most ``wait`` s) until it took it.

        Parameters
        ----------
        change : LiveChange
            Validated.
        alive : callable
            Whether the loop still runs.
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
            while len(self.applied) == n and alive() and time.monotonic() < end:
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
