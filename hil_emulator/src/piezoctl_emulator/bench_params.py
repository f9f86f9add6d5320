"""The bench's parameters over the protocol: ``ParamGet`` / ``ParamSet`` addressed to the
amplifier, the DAQ or broadcast, answered with ``ParamValue`` (the rules are in the
docstring of :mod:`.bench`), and the ranges the bench accepts."""

from __future__ import annotations

import math
from typing import Any

__all__ = ["Reply", "answer_param", "valid_link_timeout", "valid_watchdog"]

#: A reply of the bench: ``(message name, fields, seq)``.
Reply = tuple[str, dict[str, Any], int]


def _number_in(v: Any, lo: float, hi: float) -> bool:
    return (not isinstance(v, bool) and isinstance(v, (int, float)) and math.isfinite(v)
            and lo <= v <= hi)


def valid_watchdog(v: Any) -> bool:
    """Whether ``v`` is a watchdog time the bench takes: a number in 1..1000 ms."""
    return _number_in(v, 1.0, 1000.0)


def valid_link_timeout(v: Any) -> bool:
    """Whether ``v`` is a lockstep dead-peer timeout the bench takes: 0.05..3600 s."""
    return _number_in(v, 0.05, 3600.0)


def answer_param(bench: Any, proto: Any, counters: dict[str, int], msg_name: str,
                 fields: dict[str, Any], seq: int) -> list[Reply]:
    """The reply to one ``ParamGet`` / ``ParamSet`` (none when addressed to another node).

    Parameters
    ----------
    bench : EmulatedBench
        Its ``watchdog_ms``, ``amplifier`` and ``rate_hz`` are read and set.
    proto : Protocol
        Node ids, parameter ids and error codes.
    counters : dict
        The bench's counters (``other_target``, ``param_requests``, ``param_errors``).
    msg_name : {"ParamGet", "ParamSet"}
    fields : dict
        The decoded request (``target``, ``param``, and ``value`` for a set).
    seq : int
        The request's seq, which the reply carries.

    Returns
    -------
    list of Reply
    """
    nodes = proto.nodes
    err = {e.name: e.code for e in proto.errors}
    target = int(fields["target"])
    ours = (nodes["amplifier"], nodes["daq"], nodes["broadcast"])
    if target not in ours:
        counters["other_target"] += 1
        return []
    counters["param_requests"] += 1
    pid = int(fields["param"])
    param = {q.id: q for q in proto.params}.get(pid)
    ok, bad, ro = err["OK"], err["BAD_PARAM"], err["READ_ONLY"]
    result = ok
    if param is None:
        counters["param_errors"] += 1
        return [("ParamValue", {"param": pid, "value": 0.0, "result": bad}, seq)]
    name = param.name
    if msg_name == "ParamSet":
        value = float(fields["value"])
        if name == "WATCHDOG_MS":
            if valid_watchdog(value):
                bench.watchdog_ms = value
            else:
                result = bad
        elif name == "VOLTAGE_LIMIT":
            if not bench.amplifier.set_voltage_limit(value):
                result = bad
        else:  # SAMPLE_RATE (fixed by the experiment), CLOCK_MODE, PROTOCOL_VERSION, NODE_ID
            result = ro
        if result != ok:
            counters["param_errors"] += 1
    current = {
        "WATCHDOG_MS": bench.watchdog_ms,
        "VOLTAGE_LIMIT": bench.amplifier.voltage_limit,
        "SAMPLE_RATE": bench.rate_hz,
        "CLOCK_MODE": 1.0 if bench.clock == "realtime" else 0.0,
        "PROTOCOL_VERSION": float(proto.version),
        "NODE_ID": float(target if target == nodes["daq"] else nodes["amplifier"]),
    }.get(name, 0.0)
    return [("ParamValue", {"param": pid, "value": float(current), "result": result}, seq)]
