"""SIGTERM and SIGHUP stop a command the way Ctrl-C does, each with its own exit code.

While :func:`handled` is active (``piezoctl`` wraps every command in it), SIGTERM and
SIGHUP raise :class:`StopSignal`, a :class:`KeyboardInterrupt`, in the main thread, so
every path that handles Ctrl-C runs for them too: ``run`` ramps the output to 0 V and
writes its log, metrics and plot, ``sim`` writes what it computed, ``sweep`` keeps the
points done and shuts its Dask workers down. Only the exit code differs
(:func:`exit_code`): 130 for SIGINT, 143 for SIGTERM, 129 for SIGHUP
(:mod:`piezoctl.exitcodes`).

SIGINT raises KeyboardInterrupt as Python's :func:`signal.default_int_handler` does, also
when the process was started with SIGINT ignored (a background job of a non-interactive
shell, ``cmd &``): otherwise Python raises no KeyboardInterrupt there and a Ctrl-C (or
``kill -INT``) would be lost. An ignored SIGHUP (``nohup``) stays ignored. A repeated
SIGTERM or SIGHUP while the stop is under way is ignored, so the ramp and the files are
finished (SIGKILL stops at once; the amplifier's watchdog then takes over).

Inside :func:`deferred` a signal is held and raised when the block ends: a few lines that
must run together (a command sent and its sample logged; samples taken from the C loop's
ring and handed to the recorder) are never cut in half by the stop.
"""

from __future__ import annotations

import os
import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from types import FrameType

from piezoctl.exitcodes import EXIT_HANGUP, EXIT_INTERRUPT, EXIT_TERMINATED

__all__ = ["EXIT_CODES", "REASONS", "StopSignal", "deferred", "exit_code", "handled",
           "reason"]

#: Exit code per stopping signal.
EXIT_CODES: dict[int, int] = {signal.SIGINT: EXIT_INTERRUPT, signal.SIGTERM: EXIT_TERMINATED,
                              signal.SIGHUP: EXIT_HANGUP}
#: The stop reason (summary line, metrics.json ``reason``) per exit code.
REASONS: dict[int, str] = {EXIT_INTERRUPT: "interrupted (Ctrl-C)",
                           EXIT_TERMINATED: "terminated (SIGTERM)",
                           EXIT_HANGUP: "hang-up (SIGHUP)"}


class StopSignal(KeyboardInterrupt):
    """SIGTERM or SIGHUP, raised as a :class:`KeyboardInterrupt` that carries the signal.

    Parameters
    ----------
    signum : int
        The signal received.
    """

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = int(signum)


def exit_code(exc: BaseException | None = None) -> int:
    """The exit code of a stop by ``exc`` (a plain KeyboardInterrupt: Ctrl-C, 130).

    Parameters
    ----------
    exc : BaseException, optional
        The KeyboardInterrupt caught (None: Ctrl-C).

    Returns
    -------
    int
        130, 143 or 129.
    """
    return EXIT_CODES.get(getattr(exc, "signum", signal.SIGINT), EXIT_INTERRUPT)


def reason(stop: BaseException | int | None = None) -> str:
    """``"interrupted (Ctrl-C)"``, ``"terminated (SIGTERM)"`` or ``"hang-up (SIGHUP)"``.

    Parameters
    ----------
    stop : BaseException or int, optional
        The KeyboardInterrupt caught, or an exit code of :data:`EXIT_CODES`.

    Returns
    -------
    str
    """
    code = stop if isinstance(stop, int) else exit_code(stop)
    return REASONS.get(code, REASONS[EXIT_INTERRUPT])


_stopping = False
#: Depth of the :func:`deferred` blocks under way, and the interrupt they hold.
_depth = 0
_held: KeyboardInterrupt | None = None


class _Deferred:
    """The context manager of :func:`deferred` (a class: cheap enough for a loop body)."""

    def __enter__(self) -> None:
        global _depth
        _depth += 1

    def __exit__(self, exc_type: object, *_: object) -> bool:
        global _depth, _held
        _depth -= 1
        if not _depth and _held is not None:
            held, _held = _held, None
            if exc_type is None:
                raise held
        return False


_DEFERRED = _Deferred()


def deferred() -> _Deferred:
    """A block that a stop signal does not cut: the KeyboardInterrupt is raised at its end.

    Returns
    -------
    context manager
    """
    return _DEFERRED


def _silence_terminal() -> None:
    """After a hang-up the terminal is gone: what stdout/stderr would print there goes to
    /dev/null instead of failing (EIO) half-way through the stop."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
    except OSError:
        return
    for fd in (1, 2):
        try:
            if os.isatty(fd):
                os.dup2(devnull, fd)
        except OSError:
            pass
    os.close(devnull)


def _raise(signum: int, _frame: FrameType | None) -> None:
    global _stopping, _held
    if signum == signal.SIGHUP:
        _silence_terminal()
    if signum != signal.SIGINT:
        if _stopping:  # the stop (ramp, files) is under way: let it finish
            return
        _stopping = True
    exc = KeyboardInterrupt() if signum == signal.SIGINT else StopSignal(signum)
    if _depth:  # inside deferred(): raised at the end of the block
        if _held is None:
            _held = exc
        return
    raise exc


@contextmanager
def handled() -> Iterator[None]:
    """SIGTERM/SIGHUP raise :class:`StopSignal`, SIGINT KeyboardInterrupt, in the block.

    The previous handlers are restored on exit. Outside the main thread (where Python
    cannot set handlers) it does nothing.

    Yields
    ------
    None
    """
    global _stopping, _held
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    saved: dict[int, object] = {}
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        prev = signal.getsignal(sig)
        if sig == signal.SIGHUP and prev == signal.SIG_IGN:
            continue  # nohup: the user asked to outlive the terminal
        saved[sig] = prev
        signal.signal(sig, _raise)
    _stopping, _held = False, None
    try:
        yield
    finally:
        for sig, prev in saved.items():
            signal.signal(sig, prev if prev is not None else signal.SIG_DFL)
        _stopping, _held = False, None
