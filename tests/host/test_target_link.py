"""The firmware link over ``socket://`` (QEMU's ``-serial tcp:``) reads what has arrived in
one go (issue 18.6): pyserial's socket ``in_waiting`` is 0 or 1, and reading that many
bytes per call delivered the target's recorder stream at ~3 records/s."""

from __future__ import annotations

import fcntl
import socket
import struct
import termios
import time

from piezoctl.link.transport import SerialTransport
from piezoctl_core.protocol import encode_message


def _queued(sock: socket.socket) -> int:
    """Bytes in the socket's receive queue (FIONREAD)."""
    return struct.unpack("i", fcntl.ioctl(sock.fileno(), termios.FIONREAD, b"\0\0\0\0"))[0]


def test_socket_link_reads_every_frame_that_has_arrived_in_one_call():
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(1)
    port = srv.getsockname()[1]
    link = SerialTransport(f"socket://127.0.0.1:{port}")
    peer, _ = srv.accept()
    try:
        data = b"".join(encode_message("Fault", {"code": 6, "status": 0x8000, "detail": i}, i)
                        for i in range(50))
        peer.sendall(data)
        client = link._ser._socket  # the bytes are in the receive queue before the read
        deadline = time.monotonic() + 30
        while _queued(client) < len(data) and time.monotonic() < deadline:
            time.sleep(0.01)
        assert _queued(client) == len(data)
        frames = link.read_frames(0.0)
        assert [f.seq for f in frames] == list(range(50))  # was []: one byte per call
        assert link.read_frames(0.0) == []
        peer.sendall(data)  # the waiting read: its first byte, then all that came with it
        deadline = time.monotonic() + 30
        while _queued(client) < len(data) and time.monotonic() < deadline:
            time.sleep(0.01)
        assert [f.seq for f in link.read_frames(5.0)] == list(range(50))
    finally:
        link.close()
        peer.close()
        srv.close()
