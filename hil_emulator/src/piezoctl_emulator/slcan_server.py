"""An emulated Lawicel/slcan USB-CAN adapter on a pseudo-terminal, for python-can's
``slcan`` interface, with the :class:`~piezoctl_emulator.bench.EmulatedBench` on its bus.

Bench replies go out as ``tIIILDD..\\r`` frames (a Measurement as its two CAN frames, from
the DAQ node; everything else from the amplifier node). Sessions and lifetime as in
:mod:`.server_loop`: when the holder of the pty leaves, the adapter and the bench power up
afresh for the next one. Link model: ``latency`` (s) delays every reply; with ``pace`` the
replies leave at the adapter's bit rate.
"""

from __future__ import annotations

import os
import time
from typing import Any

from piezoctl_core.protocol import CanAssembler, CanCodec, can_classic_frame_bits

from . import server_loop as loop
from .bench import EmulatedBench

__all__ = ["SlcanServer"]


class SlcanServer(loop.PtySessions, loop.ServerLoop):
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

    Parameters
    ----------
    bench : EmulatedBench
        The bench on the CAN bus (``seq_bits=8``).
    latency : float, optional
        Per-reply delay [s].
    exit_after_idle : float or None, optional
        Exit after this many seconds without a connected client (None or 0: never).
    client_timeout : float or None, optional
        A connected client silent for this long loses its session (None or 0: never).
    pace : bool, optional
        Replies leave at the adapter's bit rate (a bus model) instead of at once.
    """

    _BITRATES = {"0": 10_000, "1": 20_000, "2": 50_000, "3": 100_000, "4": 125_000,
                 "5": 250_000, "6": 500_000, "7": 750_000, "8": 1_000_000, "9": 83_300}
    MAX_LINE = 64

    def __init__(self, bench: EmulatedBench, *, latency: float = 0.0,
                 exit_after_idle: float | None = None,
                 client_timeout: float | None = loop.CLIENT_TIMEOUT_S, pace: bool = False) -> None:
        if bench.seq_bits != 8:
            raise ValueError("SlcanServer needs a bench with seq_bits=8 (CAN seq is mod 256)")
        super().__init__(bench, latency=latency, exit_after_idle=exit_after_idle,
                         client_timeout=client_timeout)
        self.codec = CanCodec()
        self.assembler = CanAssembler(self.codec)
        self._host = self.codec.protocol.nodes["host"]
        self._pty = loop.PtyEndpoint()
        self.path = self._pty.path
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
        """The line printed when listening: prefix, ``can slcan``, the pty path and the client policy."""
        return f"{loop.LINE_PREFIX} can slcan {self.path} {self.policy()}"

    def _rfds(self) -> list[Any]:
        return self._pty_rfds()

    def _wfd(self) -> Any:
        return self._pty_wfd()

    def _write(self, data: bytes) -> int:
        return os.write(self._pty.master, data)

    def _drop_idle(self, now: float) -> None:
        """A silent holder loses its session (bench reset); the adapter stays as it set
        it up (a real adapter stays open while plugged in)."""
        self.end_session(now, reset_link=False)

    def _reset_link(self) -> None:
        """A new session: the adapter powers up again (closed, no bit rate, no partial
        line or frame)."""
        self._line.clear()
        self._overlong = False
        self.is_open = False
        self.listen_only = False
        self.bitrate = None
        self.timestamps = False
        self._overrun = False
        self._bits_pending = 0
        self._bus_free = 0.0
        self.assembler = CanAssembler(self.codec)

    def _encode(self, msg: str, fields: dict[str, Any], seq: int) -> bytes:
        if not self.is_open:
            self.stats["dropped_closed"] += 1
            return b""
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
            time.sleep(loop.MAX_SLEEP)  # the holder went away: housekeeping ends the session
            return
        if not data:
            return
        if not self.in_session:  # a holder that lost its session talks again
            self.start_session(now)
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
        """Session counters plus the CAN assembler's error and incomplete-message counts."""
        out = super().summary()
        out.update(can_errors=self.assembler.errors, can_incomplete=self.assembler.incomplete)
        return out

    def close(self) -> None:
        """Close the pty of the emulated adapter."""
        self._pty.close()


def _is_hex(s: str) -> bool:
    return bool(s) and all(ch in "0123456789abcdefABCDEF" for ch in s)
