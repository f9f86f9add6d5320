"""The target's faults in words: :class:`TargetError`, a Fault in one line
(:func:`describe_fault`) and the exit code it maps to (:func:`fault_exit_code`)."""

from __future__ import annotations

from typing import Any

from piezoctl.errors import PiezoctlError

__all__ = ["TargetError", "describe_fault", "fault_exit_code"]

#: SENSOR_RANGE detail: bit i channel i out of range, bit 3 + i the same channel NaN.
_FE_CHANNELS = (("tip", "limit_tip", "m"), ("charge", "limit_charge", "C"),
                ("current", "limit_current", "A"))


class TargetError(PiezoctlError, RuntimeError):
    """The target refused a configuration, faulted, or lost records."""


def _error_names() -> dict[int, tuple[str, str]]:
    from piezoctl_core.protocol import load_protocol

    return {e.code: (e.name, e.doc) for e in load_protocol().errors}


def fault_exit_code(code: int) -> int:
    """The exit code of a target fault: a sensor channel out of range or NaN and a silent
    front end (no measurement) are sensor faults (4), the host link lost is a link error
    (3), every other fault code a device fault (5)."""
    from piezoctl.exitcodes import EXIT_DEVICE, EXIT_LINK, EXIT_SENSOR

    name = _error_names().get(int(code), ("", ""))[0]
    return {"SENSOR_RANGE": EXIT_SENSOR, "WATCHDOG": EXIT_SENSOR,
            "LINK_LOST": EXIT_LINK}.get(name, EXIT_DEVICE)


def _micro(v: float, unit: str) -> str:
    return f"{v * 1e6:.4g} \N{MICRO SIGN}{unit}"


def describe_fault(fault: dict[str, Any], info: dict[str, Any] | None = None,
                   sample: int | None = None) -> str:
    """One line in words for a target Fault (``{"code", "status", "detail"}``).

    Every code of the protocol's errors table (config/protocol/piezoctl_protocol.toml)
    has words: its ``doc``, and for the servo's own faults what happened with the
    numbers of ``info`` (:meth:`Target.info`: the channel's range, the watchdog periods,
    the host timeout). E.g. ``current channel out of range (±102.4 µA) at sample 1002``.

    Parameters
    ----------
    fault : dict
        The Fault's fields (``detail`` may be None when only SERVO_FAULT is known).
    info : dict, optional
        :meth:`Target.info` of the run (the limits in force).
    sample : int, optional
        The sample (record index) the fault latched at.
    """
    info = info or {}
    code, detail = int(fault["code"]), fault.get("detail")
    name, doc = _error_names().get(code, (f"code {code}", "unknown fault code"))
    if name == "SENSOR_RANGE" and detail:
        parts = []
        for i, (ch, lim, unit) in enumerate(_FE_CHANNELS):
            if detail & (8 << i):
                parts.append(f"{ch} channel invalid (NaN: a failed conversion)")
            elif detail & (1 << i):
                rng = f" (\N{PLUS-MINUS SIGN}{_micro(info[lim], unit)})" if lim in info else ""
                parts.append(f"{ch} channel out of range{rng}")
        words = " and ".join(parts)
    elif name == "SENSOR_RANGE":
        words = "a sensor channel out of range or invalid"
    elif name == "WATCHDOG":
        n = f"{detail:g} " if detail is not None else ""
        cfg = info.get("fe_watchdog_periods")
        words = (f"front end silent: no completed conversion for {n}sample periods"
                 + (f" (FE_WATCHDOG_PERIODS {cfg:g})" if cfg is not None else "")
                 + ", output at 0 V")
    elif name == "LINK_LOST":
        ms = info.get("host_timeout_ms")
        words = ("host link silent" + (f" for {ms:g} ms" if ms is not None else "")
                 + " (HOST_POLICY 1): the target ramped to 0 V")
    elif name == "CONTROLLER_FAULT" and detail is not None:
        from piezoctl_core.protocol import load_protocol

        bits = [b.name for b in load_protocol().status_bits if int(detail) & b.value]
        words = f"controller fault, status 0x{int(detail):04x} ({', '.join(bits) or 'none'})"
    else:
        words = f"{doc} ({name}" + (f", detail {detail}" if detail is not None else "") + ")"
    return words + (f" at sample {sample}" if sample is not None else "")
