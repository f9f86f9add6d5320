"""What every transport shares: the link's error, the measurement and fault records, the
frame counters, the common base (Measurement / Fault / other replies) and the exclusive lock
on a serial device. :mod:`piezoctl.link.transport` (serial, inproc, the registry
``open_transport``) and :mod:`piezoctl.link.can_transport` both build on it, so neither imports
the other back.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field
from typing import Any

from piezoctl_core.protocol import load_protocol

from piezoctl.errors import PiezoctlError


class LinkError(PiezoctlError, RuntimeError):
    """The link is unusable (open failed, closed by the peer, I/O error)."""


@dataclass(frozen=True)
class Measurement:
    """One DAQ sample as received: SI units, the sender's status word."""

    seq: int
    tip: float
    charge: float
    current: float
    amp_voltage: float
    status: int
    t_rx: float  # host monotonic time of reception [s]


@dataclass
class FaultReport:
    """A Fault frame from the bench: code and name, status word, detail, host receive time [s]."""

    code: int
    name: str
    status: int
    detail: int
    t_rx: float


@dataclass
class LinkCounters:
    """Frames seen on the link, by kind (commands sent, measurements, faults, rejected, other)."""

    commands: int = 0
    measurements: int = 0
    faults: int = 0
    dropped: int = 0  # frames the decoder rejected (bad CRC, garbage, ...)
    other: int = 0


def _measurement(seq: int, f: dict[str, Any]) -> Measurement:
    return Measurement(seq, float(f["tip_displacement"]), float(f["charge"]), float(f["current"]),
                       float(f["amp_voltage"]), int(f["status"]), time.monotonic())


@dataclass
class _Base:
    name: str
    bitrate: float | None = None
    counters: LinkCounters = field(default_factory=LinkCounters)
    faults: list[FaultReport] = field(default_factory=list)
    #: other messages received (ParamValue, Heartbeat, ...) as (name, seq, fields)
    replies: list[tuple[str, int, dict[str, Any]]] = field(default_factory=list)
    _hb_seq: int = 0

    def _on_message(self, msg_name: str, seq: int, fields: dict[str, Any]) -> Measurement | None:
        if msg_name == "Measurement":
            self.counters.measurements += 1
            return _measurement(seq, fields)
        if msg_name == "Fault":
            self.counters.faults += 1
            proto = load_protocol()
            code = int(fields["code"])
            name = next((e.name for e in proto.errors if e.code == code), f"code {code}")
            self.faults.append(FaultReport(code, name, int(fields["status"]),
                                           int(fields["detail"]), time.monotonic()))
            return None
        self.counters.other += 1
        self.replies.append((msg_name, seq, fields))
        del self.replies[:-64]  # bounded: nobody reading them must not grow memory
        return None

    def _heartbeat_fields(self) -> dict[str, Any]:
        uptime = int(time.monotonic() * 1000) & 0xFFFFFFFF
        return {"uptime": uptime, "protocol_version": load_protocol().version, "state": 0}


def _is_lock_error(exc: BaseException) -> bool:
    """True when opening failed because another process holds the port."""
    import errno

    return getattr(exc, "errno", None) in (errno.EBUSY, errno.EAGAIN, errno.EWOULDBLOCK) \
        or "exclusively lock" in str(exc)


def _lock_device(path: str) -> int:
    """An exclusive ``flock`` on a serial device (released by close or process exit)."""
    import fcntl

    try:
        fd = os.open(path, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
    except OSError as exc:
        if _is_lock_error(exc):
            raise LinkError(f"{path} is in use by another host; one host drives a bench "
                            "at a time") from exc
        raise LinkError(f"cannot open {path}: {exc}") from exc
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError as exc:
        os.close(fd)
        raise LinkError(f"{path} is in use by another host (exclusive lock held); one host "
                        "drives a bench at a time") from exc
    return fd
