"""Transports: one interface for the loop runner, whatever is on the other end.

``serial:URL``      pyserial ``serial_for_url`` (``/dev/ttyUSB0``, a pty path, ``socket://host:port``)
``can:IFACE:CHAN``  python-can, configured the standard way (``can:slcan:/dev/pts/7``,
                    ``can:socketcan:can0``, ``can:virtual:bench``); ``@BITRATE`` suffix optional;
                    plain ``can`` takes interface, channel and bitrate from python-can's own
                    configuration (``~/.canrc``, ``CAN_INTERFACE``/``CAN_CHANNEL``/``CAN_BITRATE``)
``inproc``          the emulated bench in this process, no wire

All speak the protocol of ``config/protocol/piezoctl_protocol.toml`` through
:mod:`piezoctl_core.protocol`; only the far end of the wire differs.
"""

from __future__ import annotations

import time
from typing import Any, Protocol

from piezoctl_core.protocol import FrameDecoder, decode_message, encode_message, load_protocol

from piezoctl.link.transport_base import (
    FaultReport,
    LinkCounters,
    LinkError,
    Measurement,
    _Base,
    _is_lock_error,
)

__all__ = ["FaultReport", "InprocTransport", "LinkCounters", "LinkError", "Measurement",
           "SerialTransport", "Transport", "open_transport"]


def _failed(what: str, exc: BaseException) -> str:
    """``"read failed: <why>"`` once: pyserial's own message already starts with
    ``"read failed: "`` (``"write failed: "``), which is not repeated."""
    why = str(exc)
    return f"{what} failed: {why.removeprefix(f'{what} failed: ')}"


class Transport(Protocol):
    """The one transport interface the host loops use: serial/pty/TCP, CAN, inproc."""

    name: str
    bitrate: float | None  # bit/s (or baud) when the link has one, None otherwise
    counters: LinkCounters
    faults: list[FaultReport]
    replies: list[tuple[str, int, dict[str, Any]]]

    def send(self, msg: str, fields: dict[str, Any], seq: int) -> None:
        """Send message ``msg`` with ``fields`` and sequence number ``seq``.

        Parameters
        ----------
        msg : str
            Message name of the protocol (``piezoctl_core.protocol``), e.g. ``"Heartbeat"``.
        fields : dict
            Field name -> value, in the message's SI units.
        seq : int
            Sequence number (16 bits on a byte link, 8 on CAN).
        """

    def request_sample(self) -> None:
        """Ask the bench for the next sample (lockstep only; a no-op where the bench streams)."""

    def write_command(self, seq: int, voltage: float) -> None:
        """Write the amplifier command ``voltage`` [V] for sample ``seq``.

        Parameters
        ----------
        seq : int
            Sequence number of the sample the command answers.
        voltage : float
            Amplifier command [V].
        """

    def read_measurement(self, timeout: float) -> Measurement | None:
        """The next measurement, or None when none arrived within ``timeout`` seconds."""

    def close(self) -> None:
        """Release the link (device, socket or bus); idempotent."""


class SerialTransport(_Base):
    """Framed (COBS + CRC-16) messages over anything pyserial's ``serial_for_url`` opens.

    A device path (a tty, a pty) is opened with an exclusive lock (``flock``, released
    when the process ends, even by kill -9): a second host on the same bench fails at
    open with a :class:`LinkError` that says the link is in use. A bench that refuses
    the connection (the emulator's ``Fault BUSY``: another client controls it) raises a
    :class:`LinkError` saying so.

    Parameters
    ----------
    url : str
        Anything ``serial.serial_for_url`` opens.
    baudrate : int
        Ignored for ``socket://``.
    name : str, optional
        The link's name in messages (default ``serial:URL``).
    write_timeout : float
        Seconds a write may block.
    connect_timeout : float
        Keep retrying to open the URL for this long (a peer still starting).
    """

    def __init__(self, url: str, baudrate: int = 921_600, *, name: str | None = None,
                 write_timeout: float = 1.0, connect_timeout: float = 0.0) -> None:
        import serial

        super().__init__(name=name or f"serial:{url}",
                         bitrate=None if url.startswith("socket://") else float(baudrate))
        device = "://" not in url
        deadline = time.monotonic() + max(0.0, connect_timeout)
        while True:
            try:
                self._ser = serial.serial_for_url(url, baudrate=baudrate, timeout=0,
                                                  write_timeout=write_timeout,
                                                  **({"exclusive": True} if device else {}))
                break
            except (serial.SerialException, OSError, ValueError) as exc:
                if device and _is_lock_error(exc):
                    raise LinkError(f"serial link {url} is in use by another host (exclusive "
                                    "lock held); one host drives a bench at a time") from exc
                if time.monotonic() >= deadline:
                    raise LinkError(f"cannot open serial link {url!r}: {exc}") from exc
                time.sleep(0.05)  # e.g. QEMU or the emulator still starting
        self._dec = FrameDecoder()
        self._pending: list[Measurement] = []
        self._serial_exc = serial.SerialException
        self._busy = next(e.code for e in load_protocol().errors if e.name == "BUSY")

    def _refused(self) -> LinkError:
        return LinkError(f"{self.name}: the bench refused this connection (BUSY: another "
                         "client controls it)")

    def _check_refused(self, wait: float = 0.0) -> None:  # after a failed read or write
        """Raise the BUSY LinkError if the peer's pending bytes hold a Fault BUSY."""
        data = bytearray()
        try:
            self._ser.timeout = wait
            # byte by byte: pyserial's socket read drops what it read when EOF follows
            while len(data) < 256 and (b := self._ser.read(1)):
                data += b
                self._ser.timeout = 0
        except Exception:  # noqa: BLE001 - a dead link: only its last words matter
            pass
        self._feed_frames(bytes(data))

    def _feed_frames(self, data: bytes) -> None:
        for frame in self._dec.feed(data):
            msg, fields = decode_message(frame)
            if msg.name == "Fault" and int(fields["code"]) == self._busy:
                raise self._refused()
            m = self._on_message(msg.name, frame.seq, fields)
            if m is not None:
                self._pending.append(m)

    def fileno(self) -> int:
        """The link's file descriptor (device, pty or socket), for the C loop."""
        return int(self._ser.fileno())

    def write(self, data: bytes) -> None:
        """Write encoded frames as they are (:class:`LinkError` when the link fails)."""
        try:
            self._ser.write(data)
        except (self._serial_exc, OSError) as exc:
            self._check_refused()
            raise LinkError(f"{self.name}: {_failed('write', exc)}") from exc

    def send(self, msg: str, fields: dict[str, Any], seq: int) -> None:
        """See :meth:`Transport.send`.

        Parameters
        ----------
        msg : str
            Message name of the protocol (``piezoctl_core.protocol``), e.g. ``"Heartbeat"``.
        fields : dict
            Field name -> value, in the message's SI units.
        seq : int
            Sequence number (16 bits on a byte link, 8 on CAN).
        """
        self.write(encode_message(msg, fields, seq & 0xFFFF))

    def request_sample(self) -> None:
        """See :meth:`Transport.request_sample`."""
        self._hb_seq = (self._hb_seq + 1) & 0xFFFF
        self.write(encode_message("Heartbeat", self._heartbeat_fields(), self._hb_seq))

    def write_command(self, seq: int, voltage: float) -> None:
        """See :meth:`Transport.write_command`.

        Parameters
        ----------
        seq : int
            Sequence number of the sample the command answers.
        voltage : float
            Amplifier command [V].
        """
        self.write(encode_message("VoltageCommand", {"voltage": voltage}, seq & 0xFFFF))
        self.counters.commands += 1

    def read_measurement(self, timeout: float) -> Measurement | None:
        """See :meth:`Transport.read_measurement`."""
        deadline = time.monotonic() + timeout
        while True:
            if self._pending:
                return self._pending.pop(0)
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return None
            first = b""
            try:
                self._ser.timeout = remaining
                first = self._ser.read(1)
                rest = self._ser.read(self._ser.in_waiting) if first else b""
            except (self._serial_exc, OSError) as exc:
                self._feed_frames(first)  # the peer's last words may say why
                self._check_refused()
                raise LinkError(f"{self.name}: {_failed('read', exc)}") from exc
            self._feed_frames(first + rest)
            c = self._dec.counters
            self.counters.dropped = c.bad_crc + c.bad_length + c.overlong + c.garbage + \
                c.unknown_msg

    def read_frames(self, wait: float) -> list[Any]:
        """The frames that have arrived, decoded but not interpreted (for a peer that is
        not a bench, e.g. the firmware, whose messages the caller sorts out itself).

        Parameters
        ----------
        wait : float
            When nothing has arrived: seconds to wait for a first byte (0: do not wait).

        Returns
        -------
        list of piezoctl_core.protocol.Frame

        Notes
        -----
        Reads everything that has arrived in one non-blocking read: pyserial's
        ``socket://`` reports ``in_waiting`` as 0 or 1 (a select, not a byte count), so
        reading ``in_waiting`` bytes took one byte per call there (a firmware stream over
        QEMU's TCP link arrived at ~3 records/s against ~1000/s over a pty).
        """
        try:
            first = b""
            if wait > 0 and not self._ser.in_waiting:
                self._ser.timeout = wait
                first = self._ser.read(1)
                if not first:
                    return []
            if self._ser.timeout != 0:
                self._ser.timeout = 0
            data = first + self._ser.read(1 << 16)
        except (self._serial_exc, OSError) as exc:
            raise LinkError(f"{self.name}: {_failed('read', exc)}") from exc
        return self._dec.feed(data) if data else []

    @property
    def frames_dropped(self) -> int:
        """Frames the decoder dropped on this link so far (bad CRC, length, garbage, ...)."""
        return int(self._dec.counters.dropped)

    def close(self) -> None:
        """See :meth:`Transport.close`."""
        try:
            self._ser.close()
        except Exception:  # noqa: BLE001 - closing a dead link must not raise
            pass


class InprocTransport(_Base):
    """The emulated bench in this process: the same messages, no bytes."""

    def __init__(self, bench: Any) -> None:
        super().__init__(name="inproc", bitrate=None)
        self._bench = bench
        self._queue: list[tuple[str, dict, int]] = []
        self._t0 = time.monotonic()

    def _deliver(self, msg: str, fields: dict[str, Any], seq: int) -> None:
        self._queue.extend(self._bench.handle(msg, fields, seq, time.monotonic() - self._t0))

    def send(self, msg: str, fields: dict[str, Any], seq: int) -> None:
        """See :meth:`Transport.send`.

        Parameters
        ----------
        msg : str
            Message name of the protocol (``piezoctl_core.protocol``), e.g. ``"Heartbeat"``.
        fields : dict
            Field name -> value, in the message's SI units.
        seq : int
            Sequence number (16 bits on a byte link, 8 on CAN).
        """
        self._deliver(msg, fields, seq)

    def request_sample(self) -> None:
        """See :meth:`Transport.request_sample`."""
        self._hb_seq = (self._hb_seq + 1) & 0xFFFF
        self._deliver("Heartbeat", self._heartbeat_fields(), self._hb_seq)

    def write_command(self, seq: int, voltage: float) -> None:
        """See :meth:`Transport.write_command`.

        Parameters
        ----------
        seq : int
            Sequence number of the sample the command answers.
        voltage : float
            Amplifier command [V].
        """
        self._deliver("VoltageCommand", {"voltage": voltage}, seq)
        self.counters.commands += 1

    def read_measurement(self, timeout: float) -> Measurement | None:
        """See :meth:`Transport.read_measurement`."""
        deadline = time.monotonic() + timeout
        while True:
            if not self._queue:
                self._queue.extend(self._bench.tick(time.monotonic() - self._t0))
            while self._queue:
                name, fields, seq = self._queue.pop(0)
                m = self._on_message(name, seq, fields)
                if m is not None:
                    return m
            if time.monotonic() >= deadline:
                return None
            time.sleep(min(1e-4, max(0.0, deadline - time.monotonic())))  # real-time bench

    def close(self) -> None:
        """See :meth:`Transport.close`."""
        pass


def open_transport(spec: str, bench_factory: Any = None) -> Transport:
    """A transport from its command-line spelling (see the module docstring).

    Parameters
    ----------
    spec : str
        ``serial:PATH|URL[@BAUD]`` (baud default 921600), ``can`` (python-can's configured
        interface), ``can:INTERFACE:CHANNEL[@BITRATE]`` (bit/s, default 1000000) or ``inproc``.
    bench_factory : callable, optional
        ``bench_factory() -> EmulatedBench``, the bench of ``inproc`` (required there).
    """
    kind, _, rest = spec.partition(":")
    if kind == "serial" and rest:
        url, _, baud = rest.partition("@")
        return SerialTransport(url, int(float(baud)) if baud else 921_600)
    if spec == "can":
        from piezoctl.link.can_transport import CanTransport

        return CanTransport(None, None)
    if kind == "can" and rest:
        iface, _, chan = rest.partition(":")
        chan, _, rate = chan.partition("@")
        if not iface or not chan:
            raise ValueError(f"CAN transport needs can:INTERFACE:CHANNEL, got {spec!r}")
        from piezoctl.link.can_transport import CanTransport

        return CanTransport(iface, chan, int(float(rate)) if rate else 1_000_000)
    if kind == "inproc":
        if bench_factory is None:
            raise ValueError("inproc transport needs an emulated bench")
        return InprocTransport(bench_factory())
    raise ValueError(f"unknown transport {spec!r}: use serial:PATH|URL[@BAUD], "
                     "can:INTERFACE:CHANNEL[@BITRATE] or inproc")


def __getattr__(name: str) -> Any:
    # the CAN classes live in piezoctl.link.can_transport (python-can loaded only when used);
    # ``from piezoctl.link.transport import CanTransport`` keeps working
    if name in ("CanTransport", "CanSeqUnwrapper"):
        from piezoctl.link import can_transport

        return getattr(can_transport, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
