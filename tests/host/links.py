"""Test helper shared by the host-loop tests: an emulated bench behind a pty served from a
thread of this process (the C loop needs a file descriptor; no emulator process)."""

from __future__ import annotations

import threading
from collections.abc import Iterator
from contextlib import contextmanager

from piezoctl.link.transport import SerialTransport


@contextmanager
def served(bench) -> Iterator[SerialTransport]:
    """`bench` behind a pty served from a thread of this process."""
    from piezoctl_emulator.servers import SerialServer

    server = SerialServer(bench, "pty", exit_after_idle=30.0)
    th = threading.Thread(target=server.serve_forever, daemon=True)
    th.start()
    try:
        yield SerialTransport(server.path)
    finally:
        server.stop()
        th.join(10)
