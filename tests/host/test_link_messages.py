"""A dead serial link's error says why once (issue 22 point 2b): pyserial's own message
starts with ``read failed:`` / ``write failed:``, and the link's text used to repeat it
(``serial:socket://...: read failed: read failed: [Errno 104] Connection reset by peer``)."""

from __future__ import annotations

import os
import socket
import struct
import time

import pytest
from piezoctl.link.transport import LinkError, SerialTransport


def _errors(t: SerialTransport) -> list[str]:
    texts = []
    for call in (lambda: t.read_frames(0.2), lambda: t.read_measurement(0.2),
                 lambda: t.write(b"\x00" * 8)):
        with pytest.raises(LinkError) as info:
            call()
        texts.append(str(info.value))
    return texts


def test_reset_tcp_link_errors_say_failed_once():
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(1)
    url = f"socket://127.0.0.1:{srv.getsockname()[1]}"
    t = SerialTransport(url)
    try:
        peer, _ = srv.accept()
        peer.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
        peer.close()  # a reset: the next recv raises ECONNRESET
        time.sleep(0.05)
        texts = _errors(t)
    finally:
        t.close()
        srv.close()
    assert texts[0] == f"serial:{url}: read failed: [Errno 104] Connection reset by peer"
    assert texts[2].startswith(f"serial:{url}: write failed: ")
    for text in texts:
        assert text.count("failed:") == 1, text


def test_dead_pty_errors_say_failed_once():
    master, slave = os.openpty()
    name = os.ttyname(slave)
    t = SerialTransport(name)
    try:
        os.close(master)  # the peer is gone: reads and writes on the slave fail (EIO)
        texts = _errors(t)
    finally:
        t.close()
        os.close(slave)
    assert texts[2] == f"serial:{name}: write failed: [Errno 5] Input/output error"
    for text in texts:
        assert text.startswith(f"serial:{name}: ") and text.count("failed:") == 1, text
