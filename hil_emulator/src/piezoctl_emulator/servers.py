"""Wire servers around an :class:`~piezoctl_emulator.bench.EmulatedBench`.

Single-threaded ``select()`` loops, robust to garbage: undecodable input is counted and
dropped (:class:`piezoctl_core.protocol.FrameDecoder` for serial, :class:`CanAssembler` for
CAN), never raises, never blocks on a reader that does not read (bounded TX buffer,
overflow counted and reported as ``PZ_STATUS_LINK_ERR``).

``SerialServer``
    The framed serial protocol (COBS + CRC-16) on a pseudo-terminal (raw mode; the host
    opens the slave path with pyserial) or on TCP ``127.0.0.1:PORT`` (one client at a
    time, further connections are closed at once; the server ends when the client
    disconnects; port 0 = ephemeral, see ``port``).
``SlcanServer``
    A Lawicel/slcan USB-CAN adapter on a pseudo-terminal, for python-can's ``slcan``
    interface. Bench replies go out as ``tIIILDD..\\r`` frames (a Measurement as its two
    CAN frames, from the DAQ node; everything else from the amplifier node).

Link model: ``latency`` (s) delays every reply; ``baud`` (serial only) paces the replies
at 10 bit-times per byte (8N1): a frame is written when its last byte would have arrived.
Both default to none (lockstep runs as fast as the host).

Every server ends its :meth:`serve_forever` when :meth:`stop` is called (also from a
signal handler or another thread), or after ``exit_after_idle`` seconds without
received bytes (``None`` or 0: never).
"""

from __future__ import annotations

import errno
import math
import os
import select
import socket
import time
import tty
from collections import deque
from typing import Any

from piezoctl_core.protocol import (
    FrameDecoder,
    ProtocolError,
    decode_message,
    encode_message,
    load_protocol,
)

from .bench import EmulatedBench

__all__ = ["SerialServer", "SlcanServer"]

#: TX buffer bound: beyond it, replies are dropped (nobody reads) and counted.
TX_LIMIT = 64 * 1024
#: Longest select() sleep: bounds the watchdog check and stop() latency.
MAX_SLEEP = 0.005
LINE_PREFIX = "PIEZOCTL-EMULATOR"


def _open_pty() -> tuple[int, int, str]:
    master, slave = os.openpty()
    tty.setraw(slave)
    os.set_blocking(master, False)
    return master, slave, os.ttyname(slave)


class _Server:
    """The select loop shared by the servers."""

    def __init__(self, bench: EmulatedBench, *, latency: float = 0.0,
                 exit_after_idle: float | None = 5.0) -> None:
        if not (math.isfinite(latency) and latency >= 0.0):
            raise ValueError(f"latency: must be a finite number >= 0, got {latency!r}")
        self.bench = bench
        self.latency = float(latency)
        self.exit_after_idle = exit_after_idle if exit_after_idle else None
        self._t_start = time.monotonic()
        self._last_rx = 0.0
        self._stop = False
        self._pending: deque[tuple[float, bytes]] = deque()
        self._wbuf = bytearray()
        self.exit_reason = ""
        self.stats: dict[str, int] = dict.fromkeys(
            ("bytes_rx", "bytes_tx", "replies", "tx_overflow", "tx_encode_errors",
             "rx_errors"), 0)

    # -- to be provided by subclasses
    def _rfds(self) -> list[Any]:
        raise NotImplementedError

    def _wfd(self) -> Any:
        raise NotImplementedError

    def _write(self, data: bytes) -> int:
        raise NotImplementedError

    def _on_readable(self, fd: Any, now: float) -> None:
        raise NotImplementedError

    def _encode(self, msg: str, fields: dict[str, Any], seq: int) -> bytes:
        raise NotImplementedError

    def listen_line(self) -> str:
        """The machine-readable line the CLI prints once listening."""
        raise NotImplementedError

    def close(self) -> None:
        """Release the descriptors."""

    # -- common machinery
    def now(self) -> float:
        """Seconds since the server was created (the bench's ``now``)."""
        return time.monotonic() - self._t_start

    def stop(self) -> None:
        """Make :meth:`serve_forever` return (safe from signal handlers and threads)."""
        self._stop = True

    def _queue(self, replies: list[tuple[str, dict, int]], now: float) -> None:
        for msg, fields, seq in replies:
            try:
                data = self._encode(msg, fields, seq)
            except (ProtocolError, KeyError, ValueError, OverflowError):
                self.stats["tx_encode_errors"] += 1
                continue
            self.stats["replies"] += 1
            self._pending.append((self._due(now, len(data)), data))

    def _due(self, now: float, nbytes: int) -> float:
        return now + self.latency

    def _ack(self, data: bytes, now: float) -> None:
        """Queue bytes that are not bench replies (slcan acks): no latency."""
        self._pending.append((now, data))

    def _flush(self, now: float) -> None:
        while self._pending and self._pending[0][0] <= now:
            _, data = self._pending.popleft()
            if len(self._wbuf) + len(data) > TX_LIMIT:
                self.stats["tx_overflow"] += 1
                self.bench.link_error()
                continue
            self._wbuf += data
        if self._wbuf and self._wfd() is not None:
            try:
                n = self._write(bytes(self._wbuf))
            except (BlockingIOError, InterruptedError):
                n = 0
            except OSError:
                self.stats["rx_errors"] += 1
                n = len(self._wbuf)  # the peer is gone; drop
            del self._wbuf[:n]
            self.stats["bytes_tx"] += n

    def _timeout(self, now: float) -> float:
        t = MAX_SLEEP
        if self._pending:
            t = min(t, self._pending[0][0] - now)
        nxt = self.bench.time_to_next_period(now)
        if nxt is not None:
            t = min(t, nxt)
        return max(t, 0.0)

    def poll(self, timeout: float | None = None) -> None:
        """One loop iteration: tick the bench, send what is due, wait and read once."""
        now = self.now()
        self._queue(self.bench.tick(now), now)
        self._flush(now)
        t = self._timeout(now) if timeout is None else timeout
        rfds = self._rfds()
        wfd = self._wfd()
        wfds = [wfd] if (self._wbuf and wfd is not None) else []
        try:
            r, _, _ = select.select(rfds, wfds, [], t)
        except InterruptedError:
            return
        except (OSError, ValueError):  # a descriptor went away under us
            self.stats["rx_errors"] += 1
            time.sleep(t)
            return
        for fd in r:
            self._on_readable(fd, self.now())

    def serve_forever(self) -> str:
        """Serve until :meth:`stop`, idle timeout or (TCP) client disconnect.

        Returns
        -------
        str
            The exit reason: ``"stopped"``, ``"idle"`` or ``"disconnected"``.
        """
        try:
            while not self._stop and not self.exit_reason:
                if self.exit_after_idle is not None and \
                        self.now() - self._last_rx > self.exit_after_idle:
                    self.exit_reason = "idle"
                    break
                self.poll()
            # last replies (e.g. to the final command) go out before closing
            deadline = time.monotonic() + 0.2
            while (self._pending or self._wbuf) and time.monotonic() < deadline \
                    and self._wfd() is not None:
                self._flush(self.now() + self.latency)
                if self._wbuf:
                    time.sleep(0.001)
        finally:
            self.close()
        return self.exit_reason or "stopped"

    def _received(self, n: int, now: float) -> None:
        self.stats["bytes_rx"] += n
        self._last_rx = now

    def summary(self) -> dict[str, Any]:
        """Server stats, decoder counters and bench counters in one dict."""
        out: dict[str, Any] = {"exit": self.exit_reason or "stopped", "k": self.bench.k}
        out.update(self.stats)
        out.update({f"bench_{k}": v for k, v in self.bench.counters.items()})
        return out


class SerialServer(_Server):
    """The framed serial protocol on a pty (``mode="pty"``) or TCP (``mode="tcp"``).

    Parameters
    ----------
    bench : EmulatedBench
        The bench (``seq_bits`` 16).
    mode : {"pty", "tcp"}
        Transport.
    port : int
        TCP port on 127.0.0.1 (0: ephemeral; the chosen one is ``port``).
    latency : float
        Per-reply delay (s).
    baud : float, optional
        Pace the replies at ``baud`` (8N1: 10 bit-times per byte). None: no pacing.
    exit_after_idle : float or None
        See the module docstring.

    Attributes
    ----------
    path : str
        pty mode: the slave device the host opens.
    port : int
        tcp mode: the listening port.
    decoder : FrameDecoder
        Its counters are the bad-frame statistics (reset per TCP client: no).
    """

    def __init__(self, bench: EmulatedBench, mode: str = "pty", port: int = 0, *,
                 latency: float = 0.0, baud: float | None = None,
                 exit_after_idle: float | None = 5.0) -> None:
        if mode not in ("pty", "tcp"):
            raise ValueError(f"mode: must be 'pty' or 'tcp', got {mode!r}")
        if baud is not None and not (math.isfinite(baud) and baud > 0):
            raise ValueError(f"baud: must be a positive number, got {baud!r}")
        super().__init__(bench, latency=latency, exit_after_idle=exit_after_idle)
        self.mode = mode
        self.baud = baud
        self._line_free = 0.0
        self.protocol = load_protocol()
        self.decoder = FrameDecoder(self.protocol)
        self._dropped = 0
        self.stats.update(frames_rx=0, clients=0, rejected_clients=0)
        self.path = ""
        self.port = 0
        self._master = self._slave = -1
        self._lsock: socket.socket | None = None
        self._client: socket.socket | None = None
        if mode == "pty":
            self._master, self._slave, self.path = _open_pty()
        else:
            s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            s.bind(("127.0.0.1", int(port)))
            s.listen(1)
            s.setblocking(False)
            self._lsock = s
            self.port = s.getsockname()[1]

    def listen_line(self) -> str:
        if self.mode == "pty":
            return f"{LINE_PREFIX} serial pty {self.path}"
        return f"{LINE_PREFIX} serial tcp 127.0.0.1 {self.port}"

    def _due(self, now: float, nbytes: int) -> float:
        due = now + self.latency
        if self.baud is None:
            return due
        start = max(due, self._line_free)
        self._line_free = start + nbytes * 10.0 / self.baud
        return self._line_free

    def _encode(self, msg: str, fields: dict[str, Any], seq: int) -> bytes:
        # the protocol is passed explicitly: load_protocol() without arguments resolves the
        # config path (stat calls) on every call, ~80 us a message
        return encode_message(msg, fields, seq & 0xFFFF, self.protocol)

    def _rfds(self) -> list[Any]:
        if self.mode == "pty":
            return [self._master]
        fds: list[Any] = [self._lsock]
        if self._client is not None:
            fds.append(self._client)
        return fds

    def _wfd(self) -> Any:
        return self._master if self.mode == "pty" else self._client

    def _write(self, data: bytes) -> int:
        if self.mode == "pty":
            return os.write(self._master, data)
        assert self._client is not None
        return self._client.send(data)

    def _on_readable(self, fd: Any, now: float) -> None:
        if fd is self._lsock:
            try:
                conn, _ = self._lsock.accept()
            except OSError:
                return
            if self._client is not None:
                self.stats["rejected_clients"] += 1
                conn.close()
                return
            conn.setblocking(False)
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            self._client = conn
            self.stats["clients"] += 1
            self._last_rx = now
            return
        try:
            data = os.read(fd, 4096) if self.mode == "pty" else fd.recv(4096)
        except (BlockingIOError, InterruptedError):
            return
        except OSError as exc:
            self.stats["rx_errors"] += 1
            if self.mode == "tcp":
                self._drop_client()
            elif exc.errno == errno.EIO:
                time.sleep(MAX_SLEEP)  # no slave open (cannot happen: we hold one)
            return
        if not data:
            if self.mode == "tcp":
                self._drop_client()
            return
        self._received(len(data), now)
        self._feed(data, now)

    def _feed(self, data: bytes, now: float) -> None:
        replies = []
        dec, counters = self.decoder, self.decoder.counters
        for b in data:
            frame = dec.feed_byte(b)
            if b != 0:
                continue
            # at each delimiter: a dropped frame is reported (LINK_ERR) in the very next
            # Measurement, even when a good frame follows in the same read
            dropped = counters.dropped
            if dropped != self._dropped:
                self._dropped = dropped
                self.bench.link_error()
            if frame is None:
                continue
            try:
                m, fields = decode_message(frame, self.protocol)
            except (ProtocolError, KeyError, ValueError):
                self.stats["rx_errors"] += 1
                continue
            self.stats["frames_rx"] += 1
            replies += self.bench.handle(m.name, fields, frame.seq, now)
        self._queue(replies, now)
        self._flush(now)

    def _drop_client(self) -> None:
        if self._client is not None:
            try:
                self._client.close()
            except OSError:
                pass
            self._client = None
            self._wbuf.clear()
            self._pending.clear()
            self.exit_reason = "disconnected"

    def summary(self) -> dict[str, Any]:
        out = super().summary()
        c = self.decoder.counters
        out.update(frames_ok=c.frames_ok, bad_crc=c.bad_crc, bad_length=c.bad_length,
                   overlong=c.overlong, garbage=c.garbage, unknown_msg=c.unknown_msg)
        return out

    def close(self) -> None:
        for fd in (self._master, self._slave):
            if fd >= 0:
                try:
                    os.close(fd)
                except OSError:
                    pass
        self._master = self._slave = -1
        for s in (self._client, self._lsock):
            if s is not None:
                try:
                    s.close()
                except OSError:
                    pass
        self._client = self._lsock = None


class SlcanServer(_Server):
    """A Lawicel/slcan CAN adapter on a pty, the bench on its CAN bus.

    Commands (``\\r``-terminated; ``\\r`` = OK, ``\\a`` = error, as the Lawicel spec):
    ``Sn`` (n = 0..9: bitrate, closed only), ``sxxyy`` (BTR, closed only), ``O`` / ``L``
    (open, listen-only; again in the same mode: OK, as python-can sends ``O`` twice;
    in the other mode: error), ``C`` (close; always OK), ``V`` → ``V1010``,
    ``v`` → ``v1010``, ``N`` → ``NPZ01``, ``F`` → ``Fxx`` (status flags: bit 3 data
    overrun = TX dropped since the last F), ``Zn`` (timestamps on/off: a 4-hex-digit
    ms counter after the data), ``Mxxxxxxxx`` / ``mxxxxxxxx`` / ``Wn`` / ``Xn`` / ``Un``
    / ``Qn`` (accepted, no effect), ``tiiildd..`` → ``z\\r``, ``Tiiiiiiiildd..`` →
    ``Z\\r`` (extended: not part of the protocol, dropped), ``riiil`` / ``Riiiiiiiil``
    (remote: acknowledged, dropped). FD frames (``d``/``D``/``b``/``B``) and ``Y`` → ``\\a``
    (a classic adapter). An empty line is ignored. A frame sent while the channel is
    closed, or a malformed one, → ``\\a``.

    Received standard frames go through :class:`CanAssembler`; complete messages from
    the host node go to the bench (``seq_bits`` must be 8). While the channel is closed
    the bench's replies are discarded (as a real adapter's bus would not deliver them).
    """

    _BITRATES = {"0": 10_000, "1": 20_000, "2": 50_000, "3": 100_000, "4": 125_000,
                 "5": 250_000, "6": 500_000, "7": 750_000, "8": 1_000_000, "9": 83_300}
    MAX_LINE = 64

    def __init__(self, bench: EmulatedBench, *, latency: float = 0.0,
                 exit_after_idle: float | None = 5.0, pace: bool = False) -> None:
        from piezoctl_core.protocol import CanAssembler, CanCodec

        if bench.seq_bits != 8:
            raise ValueError("SlcanServer needs a bench with seq_bits=8 (CAN seq is mod 256)")
        super().__init__(bench, latency=latency, exit_after_idle=exit_after_idle)
        self.codec = CanCodec()
        self.assembler = CanAssembler(self.codec)
        self._host = self.codec.protocol.nodes["host"]
        self._master, self._slave, self.path = _open_pty()
        self._line = bytearray()
        self._overlong = False
        self.is_open = False
        self.listen_only = False
        self.bitrate: int | None = None
        self.timestamps = False
        self._overrun = False
        self._errors = 0
        # bus model: with `pace`, replies leave at the adapter's bit rate (worst-case
        # stuffed classic frames, piezoctl_core.protocol.can_classic_frame_bits)
        self.pace = pace
        self._bits_pending = 0
        self._bus_free = 0.0
        self.stats.update(lines=0, cmd_errors=0, frames_rx=0, frames_tx=0, messages_rx=0,
                          ignored_frames=0, dropped_closed=0)

    def listen_line(self) -> str:
        return f"{LINE_PREFIX} can slcan {self.path}"

    def _rfds(self) -> list[Any]:
        return [self._master]

    def _wfd(self) -> Any:
        return self._master if self._master >= 0 else None

    def _write(self, data: bytes) -> int:
        return os.write(self._master, data)

    def _encode(self, msg: str, fields: dict[str, Any], seq: int) -> bytes:
        if not self.is_open:
            self.stats["dropped_closed"] += 1
            return b""
        from piezoctl_core.protocol import can_classic_frame_bits

        out = bytearray()
        for fr in self.codec.encode(msg, fields, seq, node=self.bench.sender(msg)):
            self._bits_pending += can_classic_frame_bits(len(fr.data))
            out += f"t{fr.arbitration_id:03X}{len(fr.data):d}{fr.data.hex().upper()}".encode()
            if self.timestamps:
                out += f"{int(self.now() * 1000) % 60000:04X}".encode()
            out += b"\r"
            self.stats["frames_tx"] += 1
        return bytes(out)

    def _due(self, now: float, nbytes: int) -> float:
        due = now + self.latency
        bits, self._bits_pending = self._bits_pending, 0
        if not self.pace or not self.bitrate:
            return due
        start = max(due, self._bus_free)
        self._bus_free = start + bits / self.bitrate
        return self._bus_free

    def _flush(self, now: float) -> None:
        before = self.stats["tx_overflow"]
        super()._flush(now)
        if self.stats["tx_overflow"] != before:
            self._overrun = True

    def _on_readable(self, fd: Any, now: float) -> None:
        try:
            data = os.read(fd, 4096)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            self.stats["rx_errors"] += 1
            time.sleep(MAX_SLEEP)
            return
        if not data:
            return
        self._received(len(data), now)
        replies: list[tuple[str, dict, int]] = []
        for b in data:
            if b == 0x0D:  # CR
                line, overlong = bytes(self._line), self._overlong
                self._line.clear()
                self._overlong = False
                if overlong:
                    self._error(now)
                elif line:
                    replies += self._command(line, now)
            elif b == 0x0A:  # LF: tolerated, ignored
                continue
            elif len(self._line) < self.MAX_LINE:
                self._line.append(b)
            else:
                self._overlong = True
        self._queue(replies, now)
        self._flush(now)

    def _error(self, now: float) -> None:
        self.stats["cmd_errors"] += 1
        self._ack(b"\a", now)

    def _ok(self, now: float, text: str = "") -> None:
        self._ack(text.encode() + b"\r", now)

    def _command(self, line: bytes, now: float) -> list[tuple[str, dict, int]]:
        self.stats["lines"] += 1
        try:
            s = line.decode("ascii")
        except UnicodeDecodeError:
            self._error(now)
            return []
        c, arg = s[0], s[1:]
        if c == "t":
            return self._frame(arg, now)
        if c in "TrRdDbB":
            return self._other_frame(c, arg, now)
        if c == "S" and arg in self._BITRATES and not self.is_open:
            self.bitrate = self._BITRATES[arg]
            self._ok(now)
        elif c == "s" and len(arg) == 4 and _is_hex(arg) and not self.is_open:
            self.bitrate = None
            self._ok(now)
        elif c in "OL" and not arg and (not self.is_open or self.listen_only == (c == "L")):
            # idempotent: python-can's slcanBus sends "O" twice (set_bitrate, then open)
            self.is_open, self.listen_only = True, c == "L"
            self._ok(now)
        elif c == "C" and not arg:
            self.is_open = False
            self._ok(now)
        elif c == "V" and not arg:
            self._ok(now, "V1010")
        elif c == "v" and not arg:
            self._ok(now, "v1010")
        elif c == "N" and not arg:
            self._ok(now, "NPZ01")
        elif c == "F" and not arg:
            flags = 0x08 if self._overrun else 0
            self._overrun = False
            self._ok(now, f"F{flags:02X}")
        elif c == "Z" and arg in ("0", "1"):
            self.timestamps = arg == "1"
            self._ok(now)
        elif (c in "Mm" and len(arg) == 8 and _is_hex(arg)) or \
                (c in "WXUQ" and len(arg) == 1 and arg.isdigit()):
            self._ok(now)
        else:
            self._error(now)
        return []

    def _frame(self, arg: str, now: float) -> list[tuple[str, dict, int]]:
        if not self.is_open or self.listen_only or len(arg) < 4 or not _is_hex(arg[:3]) \
                or not arg[3].isdigit():
            self._error(now)
            return []
        arb, dlc = int(arg[:3], 16), int(arg[3])
        data_hex = arg[4:]
        if dlc > 8 or len(data_hex) != 2 * dlc or (data_hex and not _is_hex(data_hex)) \
                or arb > 0x7FF:
            self._error(now)
            return []
        self._ok(now, "z")
        self.stats["frames_rx"] += 1
        before = self.assembler.errors
        done = self.assembler.feed(arb, bytes.fromhex(data_hex))
        if self.assembler.errors != before:
            self.bench.link_error()
        if done is None:
            return []
        name, node, seq, fields = done
        if node != self._host:
            self.stats["ignored_frames"] += 1
            return []
        self.stats["messages_rx"] += 1
        return self.bench.handle(name, fields, seq, now)

    def _other_frame(self, c: str, arg: str, now: float) -> list[tuple[str, dict, int]]:
        if c in "dDbB" or not self.is_open:
            self._error(now)
            return []
        self.stats["ignored_frames"] += 1
        self._ok(now, "Z" if c == "T" else "")
        return []

    def summary(self) -> dict[str, Any]:
        out = super().summary()
        out.update(can_errors=self.assembler.errors, can_incomplete=self.assembler.incomplete)
        return out

    def close(self) -> None:
        for fd in (self._master, self._slave):
            if fd >= 0:
                try:
                    os.close(fd)
                except OSError:
                    pass
        self._master = self._slave = -1


def _is_hex(s: str) -> bool:
    return bool(s) and all(ch in "0123456789abcdefABCDEF" for ch in s)
