"""The stop request of ``piezoctl serve``: a transport the loop reads it from.

:class:`StopTransport` wraps the bench's transport for :class:`piezoctl.serve.session.BenchSession`'s
run: the loop ends between two samples once a stop is requested, ramps to 0 V through it
and the commands it sent are remembered (the last one, the ramp's).
"""

from __future__ import annotations

import threading
from typing import Any

__all__ = ["STOP_REASON", "StopTransport"]

#: The reason a run stopped by the controlling client gives (metrics.json ``reason``).
STOP_REASON = "stopped by the controlling client"


class StopTransport:
    """A transport that hands the loop a stop request, and remembers the commands sent.

    Every call goes to ``inner``; :meth:`read_measurement` raises the runner's ``Stop``
    once a stop was requested, so the loop ends between two samples, ramps the output to
    0 V (``run``'s own ramp, through :meth:`write_command`) and writes its files.

    Parameters
    ----------
    inner : Transport
        The link to the bench.
    stop : threading.Event
        Set to request the stop.
    """

    def __init__(self, inner: Any, stop: threading.Event) -> None:
        self._inner = inner
        self._stop = stop
        #: (exit code, reason) of the stop; None: the controlling client's (130)
        self.why: tuple[int, str] | None = None
        self.ramping = False
        self.last_u = 0.0
        self.after_stop: list[float] = []

    def __getattr__(self, name: str) -> Any:
        return getattr(self._inner, name)

    def read_measurement(self, timeout: float) -> Any:
        """The inner transport's measurement, or ``Stop`` once a stop is requested.

        Parameters
        ----------
        timeout : float
            Seconds to wait.
        """
        if self._stop.is_set() and not self.ramping:
            from piezoctl.engines.runner import Stop
            from piezoctl.exitcodes import EXIT_INTERRUPT

            self.ramping = True
            code, reason = getattr(self._stop, "why", None) or (EXIT_INTERRUPT, STOP_REASON)
            raise Stop(code, reason)
        return self._inner.read_measurement(timeout)

    def write_command(self, seq: int, voltage: float) -> None:
        """Send the command; remember it (the ramp's commands after a stop too).

        Parameters
        ----------
        seq : int
            Sequence number of the sample the command answers.
        voltage : float
            Amplifier command [V].
        """
        self._inner.write_command(seq, voltage)
        self.last_u = float(voltage)
        if self.ramping:
            self.after_stop.append(float(voltage))
