"""The wire servers around an :class:`~piezoctl_emulator.bench.EmulatedBench` (one
import for both): :class:`SerialServer` (framed serial protocol on a pty or TCP,
:mod:`.serial_server`) and :class:`SlcanServer` (an slcan CAN adapter on a pty,
:mod:`.slcan_server`); the loop and the session rules they share are in
:mod:`.server_loop`.
"""

from __future__ import annotations

from .serial_server import SerialServer
from .server_loop import CLIENT_TIMEOUT_S, LINE_PREFIX, MAX_SLEEP, TX_LIMIT
from .slcan_server import SlcanServer

__all__ = ["CLIENT_TIMEOUT_S", "LINE_PREFIX", "MAX_SLEEP", "TX_LIMIT", "SerialServer",
           "SlcanServer"]
