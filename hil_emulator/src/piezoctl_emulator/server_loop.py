"""The serving machinery shared by the wire servers (:mod:`.serial_server`,
:mod:`.slcan_server`): one single-threaded ``select()`` loop around an
:class:`~piezoctl_emulator.bench.EmulatedBench`, client sessions, and the pty endpoint.

Sessions
--------
One client controls the bench at a time. A session starts when a client claims the bench
(TCP: its first valid frame, so a connection that never sends one locks nobody out;
pty: someone opened the slave side, which the host locks) and ends when it leaves (TCP:
closed; pty: every slave descriptor closed) or is dropped for silence (no byte for
``client_timeout`` seconds). When a session ends, whatever it left behind is dropped
(partial frame, queued replies) and the bench is reset (:meth:`EmulatedBench.reset`):
every session starts from a fresh bench at sample 0. A pty client cannot be
disconnected by the server; a silent one loses its session (bench reset) and its next
bytes start a new one.

Lifetime
--------
:meth:`ServerLoop.serve_forever` returns when :meth:`ServerLoop.stop` is called (also
from a signal handler or another thread) or, with ``exit_after_idle`` set, when no client
has been connected for that many seconds after the last one left. It never exits before
the first client has connected.

Robustness: undecodable input is counted and dropped by the subclasses; a reader that
does not read never blocks the loop (bounded TX buffer, overflow counted and reported as
``PZ_STATUS_LINK_ERR``).
"""

from __future__ import annotations

import math
import os
import select
import termios
import time
import tty
from collections import deque
from typing import Any

from piezoctl_core.protocol import ProtocolError

from .bench import EmulatedBench

__all__ = ["CLIENT_TIMEOUT_S", "LINE_PREFIX", "MAX_SLEEP", "TX_LIMIT", "PtyEndpoint",
           "ServerLoop"]

#: TX buffer bound: beyond it, replies are dropped (nobody reads) and counted.
TX_LIMIT = 64 * 1024
#: Longest select() sleep: bounds the watchdog check, pty hang-up polling and stop().
MAX_SLEEP = 0.005
#: Default silence after which a client loses the bench (s).
CLIENT_TIMEOUT_S = 30.0
LINE_PREFIX = "PIEZOCTL-EMULATOR"


def _check_timeout(name: str, value: float | None) -> float | None:
    if value is None or value == 0:
        return None
    if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
        raise ValueError(f"{name}: must be a finite number >= 0 (0: never), got {value!r}")
    return float(value)


class ServerLoop:
    """The select loop, TX queue and session bookkeeping shared by the servers.

    Parameters
    ----------
    bench : EmulatedBench
        The bench served.
    latency : float
        Per-reply delay (s).
    exit_after_idle : float or None
        Exit after this many seconds without a connected client, counted from when the
        last client left (None or 0: never). Never before the first client.
    client_timeout : float or None
        A connected client silent for this long loses its session (None or 0: never).
    """

    def __init__(self, bench: EmulatedBench, *, latency: float = 0.0,
                 exit_after_idle: float | None = None,
                 client_timeout: float | None = CLIENT_TIMEOUT_S) -> None:
        if not (math.isfinite(latency) and latency >= 0.0):
            raise ValueError(f"latency: must be a finite number >= 0, got {latency!r}")
        self.bench = bench
        self.latency = float(latency)
        self.exit_after_idle = _check_timeout("exit_after_idle", exit_after_idle)
        self.client_timeout = _check_timeout("client_timeout", client_timeout)
        self._t_start = time.monotonic()
        self._last_rx = 0.0
        self._stop = False
        self._pending: deque[tuple[float, bytes]] = deque()
        self._wbuf = bytearray()
        self.exit_reason = ""
        self.in_session = False
        self._sessions = 0
        self._last_left: float | None = None  # when the last session ended
        self.stats: dict[str, int] = dict.fromkeys(
            ("bytes_rx", "bytes_tx", "replies", "tx_overflow", "tx_encode_errors",
             "rx_errors", "sessions", "idle_drops"), 0)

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

    def _reset_link(self) -> None:
        """Forget partial input of the session that ended (decoder, line buffer...)."""

    def _drop_idle(self, now: float) -> None:
        """The session's client was silent for ``client_timeout``: end the session."""
        self.end_session(now)

    def _housekeeping(self, now: float) -> None:
        """Called once per loop iteration before waiting (pty hang-up polling...)."""

    def has_pending_clients(self) -> bool:
        """Connected clients that have not claimed the bench yet (TCP candidates): while
        there are any, the idle exit waits."""
        return False

    def listen_line(self) -> str:
        """The line the CLI prints once listening (machine-readable start, then policy)."""
        raise NotImplementedError

    def close(self) -> None:
        """Release the descriptors."""

    # -- sessions
    def policy(self) -> str:
        """The client and idle policy, in words (the end of the listening line)."""
        ct = "never" if self.client_timeout is None else f"after {self.client_timeout:g} s"
        ex = ("never (stop with Ctrl-C / SIGTERM)" if self.exit_after_idle is None else
              f"{self.exit_after_idle:g} s after the last client left (never before the "
              "first)")
        return (f"policy: one client at a time; a silent client is dropped {ct}; each "
                f"session starts from a reset bench; exit {ex}")

    def start_session(self, now: float) -> None:
        """A client connected: it controls the bench from now on."""
        self.in_session = True
        self._sessions += 1
        self.stats["sessions"] += 1
        self._last_rx = now

    def end_session(self, now: float, reset_link: bool = True) -> None:
        """The client left (or was dropped): drop its leftovers, reset the bench (and,
        with ``reset_link``, the link state: partial frames, adapter state).

        Parameters
        ----------
        now : float
            Server time [s] of the end (:meth:`now`).
        reset_link : bool, optional
            Also reset the link state.
        """
        if not self.in_session:
            return
        self.in_session = False
        self._pending.clear()
        self._wbuf.clear()
        if reset_link:
            self._reset_link()
        self.bench.reset()
        self._last_left = now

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
        """One loop iteration: sessions, wait, read; when nothing was waiting, judge
        silence (client timeout, the bench's tick); send what is due.

        Silence is judged only after a select() found no input, so a server process that
        was itself starved by a loaded machine does not take queued input for silence.
        """
        now = self.now()
        self._housekeeping(now)
        if self.in_session and (self._pending or self._wbuf):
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
        if r and self.bench.clock == "lockstep":
            return
        now = self.now()
        if not r and self.in_session and self.client_timeout is not None and \
                now - self._last_rx > self.client_timeout:
            self.stats["idle_drops"] += 1
            self._drop_idle(now)
        if self.in_session:
            self._queue(self.bench.tick(now), now)
            self._flush(now)

    def serve_forever(self) -> str:
        """Serve until :meth:`stop` or the idle exit (see the module docstring).

        Returns
        -------
        str
            The exit reason: ``"stopped"`` or ``"idle"``.
        """
        try:
            while not self._stop and not self.exit_reason:
                if self.exit_after_idle is not None and not self.in_session and \
                        self._last_left is not None and not self.has_pending_clients() and \
                        self.now() - self._last_left > self.exit_after_idle:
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
        self._fresh_rx = True

    #: Bytes were read since the last :meth:`_housekeeping` (their sender still held the
    #: link when it wrote them; a hang-up after that is seen by the next select()).
    _fresh_rx = False

    def summary(self) -> dict[str, Any]:
        """Server stats and bench counters (all sessions) in one dict."""
        out: dict[str, Any] = {"exit": self.exit_reason or "stopped", "k": self.bench.k}
        out.update(self.stats)
        out.update({f"bench_{k}": v for k, v in self.bench.counters.items()})
        return out


class PtyEndpoint:
    """A pseudo-terminal whose slave side the clients open (raw mode).

    The server keeps only the master: with no slave descriptor open the master reports a
    hang-up, so :meth:`connected` tells whether a client holds the slave. Bytes written
    while nobody holds it would wait for the next client, so they are not written, and
    both queues are flushed when a client arrives or leaves.
    """

    def __init__(self) -> None:
        master, slave = os.openpty()
        tty.setraw(slave)
        self.path = os.ttyname(slave)
        os.close(slave)
        os.set_blocking(master, False)
        self.master = master
        self._poll = select.poll()
        self._poll.register(master, select.POLLIN)

    def connected(self) -> bool:
        """True while some process holds the slave side open."""
        if self.master < 0:
            return False
        return not any(ev & select.POLLHUP for _, ev in self._poll.poll(0))

    def flush(self, incoming: bool) -> None:
        """Discard the bytes queued towards the slave (replies the last client left
        unread: a new client sees nothing stale) and, with ``incoming``, those the last
        client wrote and the server did not read yet."""
        try:
            termios.tcflush(self.master, termios.TCIOFLUSH if incoming else termios.TCOFLUSH)
        except (OSError, termios.error):
            pass

    def close(self) -> None:
        """Close the master (the slave path disappears)."""
        if self.master >= 0:
            try:
                os.close(self.master)
            except OSError:
                pass
        self.master = -1


class PtySessions:
    """Mixin for the pty servers: session start/end from the slave being held."""

    _pty: PtyEndpoint
    _fresh_rx: bool

    def _housekeeping(self, now: float) -> None:
        if self._fresh_rx and self._holder:
            # the holder just talked: skip the hang-up poll (one syscall per lockstep step);
            # if it has left since, select() reports the hang-up, the read fails (no bytes,
            # so _fresh_rx stays False) and the next iteration polls
            self._fresh_rx = False
            return
        up = self._pty.connected()
        if up and not self._holder:
            self._holder = True
            self._pty.flush(incoming=False)  # keep what the new client already wrote
            self.start_session(now)  # type: ignore[attr-defined]
        elif not up and self._holder:
            self._holder = False
            self.end_session(now)  # type: ignore[attr-defined]
            self._pty.flush(incoming=True)

    _holder = False

    def _pty_rfds(self) -> list[Any]:
        # while nobody holds the slave the master is "readable" (hang-up): do not spin
        return [self._pty.master] if self._holder else []

    def _pty_wfd(self) -> Any:
        return self._pty.master if self._holder and self._pty.master >= 0 else None
