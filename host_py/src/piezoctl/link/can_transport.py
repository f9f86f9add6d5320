"""The CAN transport (python-can): the Measurement/Command exchange of
:mod:`piezoctl.link.transport` carried by CAN frames, and the unwrapping of the 8-bit sequence
number those frames carry. Imported only when a ``can:`` transport is opened (python-can
is not loaded for serial or inproc runs)."""

from __future__ import annotations

import math
import os
import time
from typing import Any

from piezoctl.link.transport_base import LinkError, Measurement, _Base, _lock_device


class CanSeqUnwrapper:
    """Full sample index of Measurements whose CAN frames carry only ``seq mod 256``.

    The gap is measured, not guessed: the reception time of the frame since the last
    Measurement, divided by the sample period, says how many samples went by; of the
    indices congruent to the received 8 bits, the one nearest to that estimate is taken.
    Exact while the arrival jitter stays under 128 periods (12.8 ms at 10 kHz, 45 ms at
    the 2.8 kHz classic CAN carries); a late or early frame changes the estimate by its
    jitter, not by a multiple of 256. Without a period (``period = None``) the nearest
    index to the last one is taken (gaps of more than 127 samples are then misread).

    Parameters
    ----------
    period : float or None
        Sample period [s].
    """

    def __init__(self, period: float | None = None) -> None:
        self.period = period
        self._last: int | None = None
        self._t_last = 0.0

    def unwrap(self, seq8: int, t_rx: float) -> int:
        """Index (mod 2^16, as the serial seq) of a Measurement with ``seq8`` received at
        ``t_rx`` (seconds, any clock with a fixed origin, e.g. python-can's timestamp).

        Parameters
        ----------
        seq8 : int
            The frame's 8-bit sequence number.
        t_rx : float
            Its receive time [s].
        """
        if self._last is None:
            full = seq8 & 0xFF
        else:
            expect = self._last
            if self.period:
                expect += max(0, round((t_rx - self._t_last) / self.period))
            delta = (seq8 - expect) & 0xFF
            if delta >= 0x80:
                delta -= 0x100
            full = expect + delta
            if full < self._last:  # a stale duplicate: reported, not a new base
                return full & 0xFFFF
        self._last, self._t_last = full, t_rx
        return full & 0xFFFF


class CanTransport(_Base):
    """The protocol's CAN mapping (DBC) over any python-can bus.

    Parameters
    ----------
    interface : str or None
        python-can interface (``"slcan"``, ``"socketcan"``, ...); None: python-can's
        configuration decides interface and channel.
    channel : str or None
        The channel (``/dev/ttyACM0``, ``can0``).
    bitrate : int or None, optional
        Bus bit rate [bit/s].
    **bus_kwargs
        Passed to ``can.Bus``.
    """

    def __init__(self, interface: str | None, channel: str | None,
                 bitrate: int | None = 1_000_000, **bus_kwargs: Any) -> None:
        import can
        from piezoctl_core.protocol import CanAssembler, CanCodec

        if interface is None:  # python-can's configuration decides everything
            cfg = can.util.load_config()
            interface, channel = cfg.get("interface"), cfg.get("channel")
            bitrate = cfg.get("bitrate", bitrate)
        super().__init__(name=f"can:{interface}:{channel}",
                         bitrate=float(bitrate) if bitrate else None)
        self._lock_fd = -1
        if interface == "slcan" and str(channel).startswith("/dev/"):
            # one host per adapter: the serial device is locked as SerialTransport does
            self._lock_fd = _lock_device(str(channel))
        if interface == "slcan" and str(channel).startswith("/dev/pts/"):
            # python-can waits 2 s for a USB adapter to boot; an emulated one on a pty is ready
            bus_kwargs.setdefault("sleep_after_open", 0)
        try:
            self._bus = can.Bus(interface=interface, channel=channel, bitrate=bitrate,
                                **bus_kwargs)
        except (can.CanError, OSError, ValueError, NotImplementedError) as exc:
            self._unlock()
            raise LinkError(f"cannot open CAN bus {interface}:{channel}: {exc}") from exc
        self._codec = CanCodec()
        self._asm = CanAssembler(self._codec)
        self._can_error = can.CanError
        self._seq = CanSeqUnwrapper()  # CAN frames carry seq mod 256

    def set_sample_period(self, Ts: float) -> None:
        """The DAQ's sample period: lets a gap of any length be measured (see
        :class:`CanSeqUnwrapper`); without it gaps of more than 127 samples are ambiguous."""
        self._seq.period = float(Ts)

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
        self._send(msg, fields, seq)

    def _send(self, msg: str, fields: dict[str, Any], seq: int) -> None:
        try:
            for frame in self._codec.encode(msg, fields, seq, node="host"):
                # 5 s: the host's lockstep dead-peer timeout (a loaded machine stalls the peer)
                self._bus.send(frame.to_python_can(), timeout=5.0)
        except (self._can_error, OSError) as exc:
            raise LinkError(f"{self.name}: send failed: {exc}") from exc

    def request_sample(self) -> None:
        """See :meth:`Transport.request_sample`."""
        self._hb_seq = (self._hb_seq + 1) & 0xFFFF
        self._send("Heartbeat", self._heartbeat_fields(), self._hb_seq)

    def write_command(self, seq: int, voltage: float) -> None:
        """See :meth:`Transport.write_command`.

        Parameters
        ----------
        seq : int
            Sequence number of the sample the command answers.
        voltage : float
            Amplifier command [V].
        """
        # CAN signals are scaled integers: a non-finite command is sent as 0 V (the
        # controller never produces one; this is the last line of defence).
        v = voltage if math.isfinite(voltage) else 0.0
        self._send("VoltageCommand", {"voltage": v}, seq)
        self.counters.commands += 1

    def read_measurement(self, timeout: float) -> Measurement | None:
        """See :meth:`Transport.read_measurement`."""
        deadline = time.monotonic() + timeout
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return None
            try:
                rx = self._bus.recv(timeout=remaining)
            except (self._can_error, OSError) as exc:
                raise LinkError(f"{self.name}: receive failed: {exc}") from exc
            if rx is None:
                return None
            done = self._asm.feed(rx.arbitration_id, bytes(rx.data))
            self.counters.dropped = self._asm.errors
            if done is None:
                continue
            name, _node, seq, fields = done
            if name == "Measurement":
                seq = self._seq.unwrap(seq, float(rx.timestamp))
            m = self._on_message(name, seq, fields)
            if m is not None:
                return m

    def _unlock(self) -> None:
        if self._lock_fd >= 0:
            os.close(self._lock_fd)
            self._lock_fd = -1

    def close(self) -> None:
        """See :meth:`Transport.close`."""
        try:
            self._bus.shutdown()
        except Exception:  # noqa: BLE001
            pass
        self._unlock()
