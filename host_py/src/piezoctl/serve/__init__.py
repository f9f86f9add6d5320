"""``piezoctl serve``: one bench, a browser scope and a Python client (docs/serve.md).

* :mod:`piezoctl.serve.session` -- the bench and its runs (the loop of ``piezoctl run``, in
  its own thread; the state it reports is the loop's own);
* :mod:`piezoctl.serve.target` -- the target servo as the bench (``--target PORT``: the
  runs of ``piezoctl target run``; the state the servo's own);
* :mod:`piezoctl.serve.stream` -- the viewers' stream, decimated with min/max;
* :mod:`piezoctl.serve.app` -- HTTP and WebSocket (aiohttp): token, control lease,
  validation, limits;
* ``static/`` -- the page (uPlot 1.6.32, MIT, vendored: ``static/uPlot.LICENSE``).

:func:`serve_in_thread` starts a server in a background thread (scripts, tests,
docs/api.md); ``piezoctl serve`` runs one in the foreground (:func:`serve_forever`).
"""

from __future__ import annotations

import argparse
import asyncio
import secrets
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Any

__all__ = ["Served", "namespace", "serve_forever", "serve_in_thread"]


def namespace(transport: str = "inproc", clock: str = "lockstep", **kw: Any
              ) -> argparse.Namespace:
    """The options of ``piezoctl serve`` as a namespace (``run``'s defaults).

    Parameters
    ----------
    transport : str, optional
        ``--transport`` (default inproc).
    clock : {"lockstep", "realtime"}, optional
        ``--clock``.
    **kw
        Any other option by its attribute name (``bench``, ``seed``, ``observer``,
        ``overrides`` as a list of ``KEY=VALUE``, ``duration``, ``rate``, ``target``
        (the servo's port: :class:`~piezoctl.serve.target.TargetSession`),
        ``connect_timeout``, ...).
    """
    d: dict[str, Any] = {"transport": transport, "clock": clock, "observer": None,
                         "bench": None, "seed": None, "watchdog_ms": None,
                         "link_timeout": None, "front_end": "host", "overrides": [],
                         "rate": None, "duration": None, "target": None,
                         "connect_timeout": 0.0}
    d.update(kw)
    return argparse.Namespace(**d)


@dataclass
class Served:
    """A server running in a background thread (:func:`serve_in_thread`).

    Attributes
    ----------
    url : str
        ``http://127.0.0.1:PORT/``.
    token : str
        Its control token.
    session : BenchSession
        The bench it owns.
    server : Server
        The aiohttp side.
    """

    url: str
    token: str
    session: Any
    server: Any
    _loop: Any = None
    _thread: Any = None

    def close(self) -> None:
        """Stop the run (ramp to 0 V), wait for its files, stop the server."""
        self.session.shutdown()
        fut = asyncio.run_coroutine_threadsafe(self.server.close(), self._loop)
        try:
            fut.result(10)
        finally:
            self._loop.call_soon_threadsafe(self._loop.stop)
            self._thread.join(10)

    def __enter__(self) -> Served:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def serve_in_thread(experiment: str, out: str | Path, port: int = 0,
                    token: str | None = None, public: bool = False,
                    **options: Any) -> Served:
    """Serve ``experiment`` on 127.0.0.1 from a background thread.

    Parameters
    ----------
    experiment : str
        Experiment preset name or TOML file.
    out : str or Path
        Folder of the runs (``out/runNNN``).
    port : int, optional
        0: any free port.
    token : str, optional
        The control token (default: a new random one).
    public : bool, optional
        Reading needs the token too, as on an address beyond loopback (it still listens
        on 127.0.0.1).
    **options
        ``piezoctl serve``'s options (:func:`namespace`).

    Returns
    -------
    Served
    """
    from piezoctl.serve.app import Server
    from piezoctl.serve.session import BenchSession

    args = namespace(**options)
    if args.target is not None:
        from piezoctl.serve.target import TargetSession

        session: Any = TargetSession(experiment, args, Path(out))
    else:
        session = BenchSession(experiment, args, Path(out))
    tok = token or secrets.token_urlsafe(24)
    server = Server(session, tok, "127.0.0.1", port, public=public)
    loop = asyncio.new_event_loop()
    ready = threading.Event()
    err: list[BaseException] = []

    def body() -> None:
        asyncio.set_event_loop(loop)
        try:
            loop.run_until_complete(server.start())
        except BaseException as exc:  # noqa: BLE001 - handed to the caller
            err.append(exc)
            ready.set()
            return
        ready.set()
        loop.run_forever()

    th = threading.Thread(target=body, name="pz-serve", daemon=True)
    th.start()
    ready.wait(30)
    if err:
        raise err[0]
    return Served(f"http://127.0.0.1:{server.port}/", tok, session, server, loop, th)


def serve_forever(server: Any, on_ready: Any = None) -> int:
    """Run ``server`` until SIGINT, SIGTERM or SIGHUP; then stop the run (ramp to 0 V).

    Parameters
    ----------
    server : Server
        The server (its session is shut down on the way out).
    on_ready : callable, optional
        Called once it listens (``server.port`` is known).

    Returns
    -------
    int
        The exit code of the signal (130, 143, 129).
    """
    import signal

    from piezoctl.signals import EXIT_CODES

    code = [EXIT_CODES[signal.SIGINT]]

    async def main() -> None:
        loop = asyncio.get_running_loop()
        stop = asyncio.Event()
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
            def on_signal(s: int = sig) -> None:
                code[0] = EXIT_CODES[s]
                stop.set()
            try:
                loop.add_signal_handler(sig, on_signal)
            except (ValueError, RuntimeError):  # not the main thread
                pass
        await server.start()
        if on_ready is not None:
            on_ready()
        try:
            await stop.wait()
        finally:
            # the loop first (ramp to 0 V, files), in a worker thread: the viewers still
            # see the ramp and the end state while it runs
            await loop.run_in_executor(None, server.session.shutdown, code[0])
            await asyncio.sleep(0.2)
            await server.close()

    try:
        asyncio.run(main())
    finally:
        server.session.shutdown()  # also when the event loop failed
    return code[0]
