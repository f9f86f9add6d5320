"""Test helper shared by the emulator's wire tests: what a socket receives until EOF."""

from __future__ import annotations

import socket

from piezoctl_core.protocol import FrameDecoder, decode_message, load_protocol

PROTO = load_protocol()


def frames_until_eof(sock: socket.socket, timeout: float) -> list[tuple[str, dict]]:
    """Everything ``sock`` receives until EOF (each read within ``timeout`` s), decoded to
    ``(message name, fields)``."""
    sock.settimeout(timeout)
    data = b""
    while chunk := sock.recv(4096):
        data += chunk
    return [(decode_message(f, PROTO)[0].name, decode_message(f, PROTO)[1])
            for f in FrameDecoder(PROTO).feed(data)]
