"""The framed serial protocol (COBS + CRC-16) served on a pseudo-terminal or on TCP
``127.0.0.1:PORT``, around an :class:`~piezoctl_emulator.bench.EmulatedBench`.

Sessions and lifetime as in :mod:`.server_loop`. TCP specifics: the listen backlog is
:data:`BACKLOG`. The bench is claimed by a valid frame, not by a connection: a
connection accepted while the bench is free is a candidate, with its own frame decoder,
until it sends a frame that decodes as a protocol message; the first candidate to do so
holds the bench from that frame on (its session starts there, the frame and what
follows it go to the bench), and the other candidates are refused. A connection that
has not sent a valid frame (silent, or garbage only) therefore never locks out a client
that has; a candidate without a valid frame for ``client_timeout`` gets ``Fault
LINK_LOST`` and is closed (at most :data:`CANDIDATES_MAX` wait at once). A connection
refused while another client holds the bench (at accept, or a candidate outpaced) gets
one ``Fault BUSY`` frame (when it first talks, or 0.5 s after accept) and is closed once
the peer closes (drained for at most 30 s, so the Fault is not lost to a reset); a
silent client gets ``Fault LINK_LOST`` (detail = ms of silence) and is closed. On a pty
the host takes the lock (``piezoctl.link.transport``), so a second host cannot open it; a
silent holder gets ``Fault LINK_LOST`` too (its session ends, the bench is reset; it
cannot be closed) and its next bytes start a new session (a LINK_LOST left unread is
discarded then, so it is never read as the reply to them).

Link model: ``latency`` (s) delays every reply; ``baud`` paces the replies at 10
bit-times per byte (8N1): a frame is written when its last byte would have arrived.
"""

from __future__ import annotations

import math
import os
import socket
import time
from typing import Any

from piezoctl_core.protocol import (
    FrameDecoder,
    ProtocolError,
    decode_message,
    encode_message,
    load_protocol,
)

from .bench import EmulatedBench
from .server_loop import (
    CLIENT_TIMEOUT_S,
    LINE_PREFIX,
    MAX_SLEEP,
    PtyEndpoint,
    PtySessions,
    ServerLoop,
)

__all__ = ["BACKLOG", "CANDIDATES_MAX", "SerialServer"]

#: TCP listen backlog.
BACKLOG = 64
#: Refused connections kept open (draining) at most this long, at most this many.
REFUSE_LINGER_S = 30.0
REFUSE_MAX = 256
#: A refused peer that does not talk gets its Fault BUSY this long after accept.
REFUSE_AFTER_S = 0.5
#: Connections waiting for their first valid frame (candidates) at most; more are closed.
CANDIDATES_MAX = 256


class _Candidate:
    """A TCP connection that has not sent a valid frame yet: its own decoder, the bytes
    since its last delimiter (where a claiming frame may have begun) and when it came."""

    __slots__ = ("accepted", "decoder", "tail")

    def __init__(self, decoder: FrameDecoder, accepted: float) -> None:
        self.decoder, self.tail, self.accepted = decoder, b"", accepted


class SerialServer(PtySessions, ServerLoop):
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
    exit_after_idle, client_timeout : float or None
        See :class:`~piezoctl_emulator.server_loop.ServerLoop`.

    Attributes
    ----------
    path : str
        pty mode: the slave device the host opens.
    port : int
        tcp mode: the listening port.
    decoder : FrameDecoder
        Its counters are the bad-frame statistics of all sessions.
    """

    def __init__(self, bench: EmulatedBench, mode: str = "pty", port: int = 0, *,
                 latency: float = 0.0, baud: float | None = None,
                 exit_after_idle: float | None = None,
                 client_timeout: float | None = CLIENT_TIMEOUT_S) -> None:
        if mode not in ("pty", "tcp"):
            raise ValueError(f"mode: must be 'pty' or 'tcp', got {mode!r}")
        if baud is not None and not (math.isfinite(baud) and baud > 0):
            raise ValueError(f"baud: must be a positive number, got {baud!r}")
        super().__init__(bench, latency=latency, exit_after_idle=exit_after_idle,
                         client_timeout=client_timeout)
        self.mode = mode
        self.baud = baud
        self._line_free = 0.0
        self.protocol = load_protocol()
        self.decoder = FrameDecoder(self.protocol)
        self._dropped = 0
        self._err = {e.name: e.code for e in self.protocol.errors}
        self._refused_seq = 0
        self.stats.update(frames_rx=0, clients=0, rejected_clients=0, unclaimed_drops=0)
        self.path = ""
        self.port = 0
        self._pty: PtyEndpoint | None = None  # type: ignore[assignment]
        self._lsock: socket.socket | None = None
        self._client: socket.socket | None = None
        # refused connections: [send BUSY at, close at, BUSY sent] (monotonic clock)
        self._closing: dict[socket.socket, list] = {}
        # accepted while the bench was free, no valid frame yet (the first one claims it)
        self._candidates: dict[socket.socket, _Candidate] = {}
        if mode == "pty":
            self._pty = PtyEndpoint()
            self.path = self._pty.path
        else:
            s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            s.bind(("127.0.0.1", int(port)))
            s.listen(BACKLOG)
            s.setblocking(False)
            self._lsock = s
            self.port = s.getsockname()[1]

    def listen_line(self) -> str:
        """The listening line: prefix, kind, the path or port to connect to, the client policy."""
        if self.mode == "pty":
            return f"{LINE_PREFIX} serial pty {self.path} {self.policy()}"
        return f"{LINE_PREFIX} serial tcp 127.0.0.1 {self.port} {self.policy()}"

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

    def _fault_frame(self, code: str, detail: int) -> bytes:
        self._refused_seq = (self._refused_seq + 1) & 0xFFFF
        return encode_message("Fault", {"code": self._err[code], "status": 0,
                                        "detail": int(detail) & 0xFFFFFFFF},
                              self._refused_seq, self.protocol)

    # -- select plumbing
    def _rfds(self) -> list[Any]:
        if self.mode == "pty":
            return self._pty_rfds()
        # the client first: a client that left is noticed before a new one is judged
        fds: list[Any] = [] if self._client is None else [self._client]
        return [*fds, *self._candidates, *self._closing, self._lsock]

    def _wfd(self) -> Any:
        return self._pty_wfd() if self.mode == "pty" else self._client

    def _write(self, data: bytes) -> int:
        if self.mode == "pty":
            return os.write(self._pty.master, data)
        assert self._client is not None
        return self._client.send(data)

    def _housekeeping(self, now: float) -> None:
        if self.mode == "pty":
            super()._housekeeping(now)
            return
        mono = time.monotonic()
        for s, (send_at, deadline, _sent) in list(self._closing.items()):
            if mono > deadline:
                self._close_refused(s)
            elif mono >= send_at:
                self._send_busy(s)
        if self.client_timeout is not None:
            for s, cand in list(self._candidates.items()):
                if mono - cand.accepted > self.client_timeout:  # never claimed the bench
                    self.stats["unclaimed_drops"] += 1
                    self._candidates.pop(s)
                    try:
                        s.send(self._fault_frame("LINK_LOST",
                                                 round((mono - cand.accepted) * 1000.0)))
                    except OSError:
                        pass
                    self._close_quietly(s)

    def has_pending_clients(self) -> bool:
        """TCP connections waiting for their first valid frame (they keep the idle exit
        off: a client is connected)."""
        return bool(self._candidates)

    def _reset_link(self) -> None:
        self.decoder.reset()
        self._dropped = self.decoder.counters.dropped
        self._line_free = 0.0

    # -- TCP clients
    def _accept(self, now: float) -> None:
        assert self._lsock is not None
        for _ in range(BACKLOG):  # everything that is waiting, without blocking
            try:
                conn, _ = self._lsock.accept()
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                self.stats["rx_errors"] += 1
                return
            conn.setblocking(False)
            if self._client is not None and not self._client_alive(now):
                self._drop_client(now)
            if self._client is not None:
                self._refuse(conn)
                continue
            if len(self._candidates) >= CANDIDATES_MAX:
                self.stats["rejected_clients"] += 1
                self._close_quietly(conn)
                continue
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            # a candidate: the bench is its once it sends a valid frame (_on_candidate)
            self._candidates[conn] = _Candidate(FrameDecoder(self.protocol), time.monotonic())

    def _on_candidate(self, conn: socket.socket, now: float) -> None:
        """Bytes from a connection without a valid frame yet: the first valid frame claims
        a free bench (that frame and what follows go to it), or is refused (BUSY) when
        another client got there first. Anything before it is dropped; it is no bench's
        input."""
        try:
            data = conn.recv(4096)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            data = b""
        cand = self._candidates[conn]
        if not data:  # it left without claiming
            self._candidates.pop(conn)
            self._close_quietly(conn)
            return
        buf = cand.tail + data
        start = 0  # where the frame ending at the next delimiter began, in buf
        claim = -1
        for frame in cand.decoder.feed_delimited(data):
            end = buf.index(b"\x00", start)
            if frame is not None:
                try:
                    decode_message(frame, self.protocol)
                except (ProtocolError, KeyError, ValueError):
                    pass
                else:
                    claim = start
                    break
            start = end + 1
        if claim < 0:
            cand.tail = buf[start:][-(self.protocol.max_encoded_frame + 1):]
            return
        self._candidates.pop(conn)
        if self._client is not None and not self._client_alive(now):
            self._drop_client(now)
        if self._client is not None:  # outpaced by another client
            self._refuse(conn)
            if conn in self._closing:  # it talks: it is listening now
                self._send_busy(conn)
            return
        self._client = conn
        self.stats["clients"] += 1
        self.start_session(now)
        mono = time.monotonic()
        for other in list(self._candidates):  # the bench is taken: BUSY for the others
            acc = self._candidates.pop(other).accepted
            self._refuse(other)
            if other in self._closing:
                self._closing[other][0] = max(mono, acc + REFUSE_AFTER_S)
        rest = buf[claim:]
        self._received(len(rest), now)
        self._feed(rest, now)

    def _client_alive(self, now: float) -> bool:
        """False if the current client has closed (its input is read first)."""
        for _ in range(64):  # bounded: a client that keeps talking is alive
            if self._client is None:
                return False
            try:
                peek = self._client.recv(1, socket.MSG_PEEK)
            except (BlockingIOError, InterruptedError):
                return True
            except OSError:
                return False
            if not peek:
                return False
            self._on_readable(self._client, now)  # its pending bytes first
        return True

    def _refuse(self, conn: socket.socket) -> None:
        """Another client holds the bench: one Fault BUSY frame, then close.

        The Fault goes out when the refused peer first talks, or :data:`REFUSE_AFTER_S`
        after accept (a client library may discard what arrives while it opens, as
        pyserial's ``socket://`` does); the connection is then drained until the peer
        closes (at most :data:`REFUSE_LINGER_S`), so the Fault is not lost to a reset.
        """
        self.stats["rejected_clients"] += 1
        if len(self._closing) >= REFUSE_MAX:
            conn.close()
            return
        mono = time.monotonic()
        self._closing[conn] = [mono + REFUSE_AFTER_S, mono + REFUSE_LINGER_S, False]

    def _send_busy(self, conn: socket.socket) -> None:
        entry = self._closing[conn]
        if entry[2]:
            return
        entry[2] = True
        try:
            conn.send(self._fault_frame("BUSY", 0))
            conn.shutdown(socket.SHUT_WR)
        except OSError:
            self._close_refused(conn)

    def _close_refused(self, s: socket.socket) -> None:
        self._closing.pop(s, None)
        self._close_quietly(s)

    @staticmethod
    def _close_quietly(s: socket.socket) -> None:
        try:
            s.close()
        except OSError:
            pass

    def _drop_client(self, now: float) -> None:
        if self._client is not None:
            try:
                self._client.close()
            except OSError:
                pass
            self._client = None
        self.end_session(now)

    def _drop_idle(self, now: float) -> None:
        if self.mode == "tcp" and self._client is not None:
            try:
                self._client.send(self._fault_frame(
                    "LINK_LOST", round((now - self._last_rx) * 1000.0)))
            except OSError:
                pass
            self._drop_client(now)
        else:  # a pty holder cannot be disconnected: its session ends and it is told
            silent_ms = round((now - self._last_rx) * 1000.0)
            self.end_session(now)
            try:  # after a delimiter: a reply cut short by the end of the session ends there
                os.write(self._pty.master, b"\x00" + self._fault_frame("LINK_LOST", silent_ms))
            except OSError:
                pass

    # -- input
    def _on_readable(self, fd: Any, now: float) -> None:
        if fd is self._lsock:
            self._accept(now)
            return
        if fd in self._candidates:
            self._on_candidate(fd, now)
            return
        if fd in self._closing:
            try:
                data = fd.recv(65536)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                self._close_refused(fd)
                return
            if data:
                self._send_busy(fd)  # it talks: it is listening now
            else:
                self._close_refused(fd)
            return
        try:
            data = os.read(fd, 4096) if self.mode == "pty" else fd.recv(4096)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            self.stats["rx_errors"] += 1
            if self.mode == "tcp":
                self._drop_client(now)
            else:
                time.sleep(MAX_SLEEP)  # the holder went away: housekeeping ends it
            return
        if not data:
            if self.mode == "tcp":
                self._drop_client(now)
            return
        if not self.in_session:  # pty: a holder that lost its session talks again
            self._pty.flush(incoming=False)  # the LINK_LOST nobody read is not its reply
            self.start_session(now)
        self._received(len(data), now)
        self._feed(data, now)

    def _feed(self, data: bytes, now: float) -> None:
        replies: list = []
        counters = self.decoder.counters
        proto = self.protocol
        # one entry per delimiter: a dropped frame is reported (LINK_ERR) in the very next
        # Measurement, even when a good frame follows in the same read
        for frame in self.decoder.feed_delimited(data):
            dropped = counters.dropped
            if dropped != self._dropped:
                self._dropped = dropped
                self.bench.link_error()
            if frame is None:
                continue
            try:
                m, fields = decode_message(frame, proto)
            except (ProtocolError, KeyError, ValueError):
                self.stats["rx_errors"] += 1
                continue
            self.stats["frames_rx"] += 1
            replies += self.bench.handle(m.name, fields, frame.seq, now)
        if replies:
            self._queue(replies, now)
        self._flush(now)

    def summary(self) -> dict[str, Any]:
        """Session and frame counters for the exit summary (adds the frame decoder's counters)."""
        out = super().summary()
        c = self.decoder.counters
        out.update(frames_ok=c.frames_ok, bad_crc=c.bad_crc, bad_length=c.bad_length,
                   overlong=c.overlong, garbage=c.garbage, unknown_msg=c.unknown_msg)
        return out

    def close(self) -> None:
        """Close the pty or the listening and client sockets; idempotent."""
        if self._pty is not None:
            self._pty.close()
        for s in (self._client, self._lsock, *self._closing, *self._candidates):
            if s is not None:
                try:
                    s.close()
                except OSError:
                    pass
        self._closing.clear()
        self._candidates.clear()
        self._client = self._lsock = None
