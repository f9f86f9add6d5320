"""The HTTP and WebSocket side of ``piezoctl serve`` (aiohttp).

Reading is open to whoever reaches the port (on 127.0.0.1, the users of this machine):
the page (``/``), the state (``GET /api/state``), the parameters (``GET /api/params``),
the runs and their records (``GET /api/runs``, ``/api/runs/N/log.parquet``,
``/api/runs/N/metrics.json``), the stream (``/api/stream``, a WebSocket; or
``GET /api/frames?after=SEQ``). Served on another address, reading needs the token too.

Changing needs the token (``Authorization: Bearer TOKEN``) and the control lease: one
client at a time holds it (``POST /api/control/claim``; a second claim is refused with who
holds it since when; the lease ends on ``/api/control/release`` or after
:data:`LEASE_S` seconds without a request). ``POST /api/start``, ``/api/params`` (during a run: the live
changes of :mod:`piezoctl.serve.live`), ``/api/learning`` need the lease;
``POST /api/stop`` the token only (stopping is always allowed to who may control).

Every request body is a small JSON object with known keys (at most
:data:`MAX_BODY` bytes); every viewer message a small JSON object (``{"type": "ping"}``, at
most :data:`MAX_WS_MESSAGE` bytes). Anything else is refused with a reason and logged (the
server's ``run.log``), and so is a request without the token, a flood (more than
:data:`RATE_PER_S` requests, :data:`READ_RATE_PER_S` reads or :data:`RATE_PER_S` viewer
messages a second from one client: 429, or the WebSocket closed) and a viewer that
stops reading (closed after :data:`STALL_S` seconds behind). None of this reaches the
loop: it runs in its own thread and only appends its blocks to the stream
(:mod:`piezoctl.serve.stream`). The checks and their limits (token, lease, body, rate):
:mod:`piezoctl.serve.guard`.
"""

from __future__ import annotations

import asyncio
import collections
import hmac
import json
import logging
import math
import re
import secrets
import time
from pathlib import Path
from typing import Any

from aiohttp import WSMsgType, web
from piezoctl_core.config import ConfigError

from piezoctl.serve.guard import LEASE_S, MAX_BODY, RATE_PER_S, Guard, _Bucket
from piezoctl.serve.session import BenchSession, Busy

__all__ = ["MAX_WS_MESSAGE", "STALL_S", "Server"]

log = logging.getLogger("piezoctl.serve")

STATIC = Path(__file__).resolve().parent / "static"
#: Largest viewer message [bytes].
MAX_WS_MESSAGE = 1024
#: A viewer this many seconds behind is closed.
STALL_S = 5.0
#: The stream is pumped at least this often [s] (and at once when the loop hands a block).
PUMP_S = 0.05
#: Frames kept for ``/api/frames`` and a viewer that joins (about 30 s).
KEEP_FRAMES = 600
#: Parameters: at most this many in one request, each key spelled like ``--set``'s.
MAX_PARAMS = 16
#: Status bits the page's fault trigger fires on: the controller's faults and the device's.
_FAULT_BITS = 0xFF | 0x9000
_KEY = re.compile(r"^[a-z][a-z0-9_]*(\.[a-z0-9_]+){1,3}$", re.I)


class Server(Guard):
    """The bench's web server (see the module docstring; the checks: :class:`Guard`).

    Parameters
    ----------
    session : BenchSession
        The bench it serves.
    token : str
        The control token.
    host : str
        Address to listen on.
    port : int
        Port (0: any free one; :attr:`port` says which after :meth:`start`).
    public : bool
        Listening beyond loopback: reading needs the token too.
    """

    def __init__(self, session: BenchSession, token: str, host: str = "127.0.0.1",
                 port: int = 8765, public: bool = False) -> None:
        self.session, self.token, self.host, self.port = session, token, host, port
        self.public = public
        self.frames: collections.deque[tuple[int, str]] = collections.deque(maxlen=KEEP_FRAMES)
        self.seq = 0
        self.lease: dict[str, Any] | None = None
        self.viewers: set[Any] = set()
        self.refused: collections.Counter[str] = collections.Counter()
        self._buckets: dict[str, _Bucket] = {}
        self._new = asyncio.Event()
        self._runner: web.AppRunner | None = None
        self._tasks: list[asyncio.Task] = []
        self._state_text = ""
        self._log_t0, self._log_n, self._log_dropped = 0.0, 0, 0
        self.stats = {"frames": 0, "viewers_peak": 0, "viewers_closed_stalled": 0,
                      "viewers_closed_flood": 0, "messages_refused": 0}

    # --- set-up ---------------------------------------------------------------------

    def app(self) -> web.Application:
        """The aiohttp application."""
        app = web.Application(client_max_size=MAX_BODY, middlewares=[self._guard])
        r = app.router
        r.add_get("/", self._index)
        r.add_get("/static/{name}", self._static)
        r.add_get("/api/state", self._get_state)
        r.add_get("/api/params", self._get_params)
        r.add_get("/api/runs", self._get_runs)
        r.add_get("/api/runs/{rid}/{name}", self._get_run_file)
        r.add_get("/api/frames", self._get_frames)
        r.add_get("/api/stream", self._stream)
        r.add_post("/api/control/claim", self._claim)
        r.add_post("/api/control/renew", self._renew)
        r.add_post("/api/control/release", self._release)
        r.add_post("/api/start", self._start)
        r.add_post("/api/stop", self._stop)
        r.add_post("/api/params", self._set_params)
        r.add_post("/api/learning", self._learning)
        return app

    async def start(self) -> None:
        """Listen, start the pump."""
        self._runner = web.AppRunner(self.app(), access_log=None, handle_signals=False)
        await self._runner.setup()
        site = web.TCPSite(self._runner, self.host, self.port, reuse_address=True)
        await site.start()
        sock = site._server.sockets[0] if site._server else None  # type: ignore[union-attr]
        if sock is not None:
            self.port = int(sock.getsockname()[1])
        loop = asyncio.get_running_loop()
        self._pushed = asyncio.Event()
        self.session.feed.on_push = lambda: loop.call_soon_threadsafe(self._pushed.set)
        self._tasks.append(asyncio.create_task(self._pump()))

    async def close(self) -> None:
        """Close every viewer and stop listening."""
        self.session.feed.on_push = None
        for t in self._tasks:
            t.cancel()
        # all at once, 2 s at most: a stalled viewer does not answer the close
        await asyncio.gather(*(asyncio.wait_for(ws.close(code=1001, message=b"server stopping"),
                                                2.0) for ws in list(self.viewers)),
                             return_exceptions=True)
        if self._runner is not None:
            await self._runner.cleanup()

    # --- pages and files --------------------------------------------------------------

    async def _index(self, request: web.Request) -> web.StreamResponse:
        return web.FileResponse(STATIC / "index.html", headers={"Cache-Control": "no-cache"})

    async def _static(self, request: web.Request) -> web.StreamResponse:
        name = request.match_info["name"]
        path = STATIC / name
        if "/" in name or name.startswith(".") or not path.is_file():
            raise web.HTTPNotFound()
        return web.FileResponse(path)

    async def _get_state(self, request: web.Request) -> web.StreamResponse:
        return web.json_response(self._state())

    def _state(self) -> dict[str, Any]:
        st = self.session.state()
        alive = self._lease_alive()
        st["controller"] = ({"peer": self.lease["peer"], "since": self.lease["since"]}
                            if alive and self.lease else None)
        st["viewers"] = len(self.viewers)
        st["seq"] = self.seq
        st["fault_mask"] = _FAULT_BITS
        return _json_safe(st)

    async def _get_params(self, request: web.Request) -> web.StreamResponse:
        return web.json_response(_json_safe(self.session.params()))

    async def _get_runs(self, request: web.Request) -> web.StreamResponse:
        return web.json_response(self.session.run_list())

    async def _get_run_file(self, request: web.Request) -> web.StreamResponse:
        try:
            rid = int(request.match_info["rid"])
        except ValueError:
            raise web.HTTPNotFound() from None
        name = request.match_info["name"]
        if name not in ("log.parquet", "metrics.json", "log.meta.json", "plot.png"):
            raise web.HTTPNotFound()
        d = self.session.run_dir(rid)
        if d is None:
            raise web.HTTPNotFound()
        path = d / name
        if not path.is_file():
            done = self.session.runs[rid]["done"]
            return web.json_response({"error": f"run {rid} has no {name}" + (
                "" if done else " yet: it is written when the run ends"), "code": "not_yet"},
                status=404 if done else 409)
        return web.FileResponse(path, headers={
            "Content-Disposition": f'attachment; filename="run{rid:03d}_{name}"'})

    async def _get_frames(self, request: web.Request) -> web.StreamResponse:
        try:
            after = int(request.query.get("after", "-1"))
            wait = min(5.0, max(0.0, float(request.query.get("wait", "0"))))
        except ValueError:
            raise self._refuse(request, 400, "after and wait are numbers", "malformed"
                               ) from None
        if wait and (not self.frames or self.frames[-1][0] <= after):
            try:
                await asyncio.wait_for(self._new_frame(after), wait)
            except TimeoutError:
                pass
        texts = [t for s, t in self.frames if s > after]
        body = f'{{"seq": {self.seq}, "frames": [{",".join(texts)}]}}'
        return web.Response(text=body, content_type="application/json")

    async def _new_frame(self, after: int) -> None:
        while not self.frames or self.frames[-1][0] <= after:
            self._new.clear()
            await self._new.wait()

    # --- control ----------------------------------------------------------------------

    async def _claim(self, request: web.Request) -> web.StreamResponse:
        self._check_token(request)
        await self._body(request, ())
        if self._lease_alive():
            lid = request.headers.get("X-Piezoctl-Lease", "")
            assert self.lease is not None
            if not hmac.compare_digest(lid.encode(), self.lease["id"].encode()):
                raise self._refuse(request, 409, self._held_by(), "busy")
        self.lease = {"id": secrets.token_urlsafe(16), "peer": request.remote or "?",
                      "since": time.time(), "seen": time.monotonic()}
        log.info("control lease claimed by %s", self.lease["peer"])
        return web.json_response({"lease": self.lease["id"], "lease_s": LEASE_S})

    async def _renew(self, request: web.Request) -> web.StreamResponse:
        self._check_lease(request)
        await self._body(request, ())
        return web.json_response({"lease_s": LEASE_S})

    async def _release(self, request: web.Request) -> web.StreamResponse:
        self._check_lease(request)
        await self._body(request, ())
        log.info("control lease released by %s", self.lease["peer"] if self.lease else "?")
        self.lease = None
        return web.json_response({"released": True})

    async def _start(self, request: web.Request) -> web.StreamResponse:
        self._check_lease(request)
        await self._body(request, ())
        try:
            rid = self.session.start()
        except Busy as exc:
            raise self._refuse(request, 409, str(exc), "running") from None
        return web.json_response({"run": rid, **self._state()})

    async def _stop(self, request: web.Request) -> web.StreamResponse:
        self._check_token(request)
        data = await self._body(request, ("wait",))
        wait = data.get("wait", 0)
        if not isinstance(wait, int | float) or isinstance(wait, bool) or \
                not 0 <= wait <= 30:
            raise self._refuse(request, 400, f"wait: {wait!r} is not a number of seconds "
                               "in [0, 30]", "malformed")
        was = self.session.running()
        self.session.stop()
        if wait:
            loop = asyncio.get_running_loop()
            await loop.run_in_executor(None, self.session.stop, float(wait))
        log.info("stop requested by %s%s", request.remote, "" if was else " (no run)")
        return web.json_response(self._state())

    async def _set_params(self, request: web.Request) -> web.StreamResponse:
        self._check_lease(request)
        data = await self._body(request, ("set",))
        changes = data.get("set")
        if not isinstance(changes, dict) or not changes or len(changes) > MAX_PARAMS:
            raise self._refuse(request, 400, f"set: an object of 1..{MAX_PARAMS} "
                               "'SECTION.KEY': value entries", "malformed")
        for k, v in changes.items():
            if not _KEY.match(k):
                raise self._refuse(request, 400, f"set: {k!r} is not a SECTION.KEY of --set",
                                   "malformed")
            ok = (isinstance(v, bool | int | str) or (isinstance(v, float) and
                                                      math.isfinite(v)))
            if not ok or (isinstance(v, str) and len(v) > 200):
                raise self._refuse(request, 400, f"set: {k}: {v!r} is not a number, "
                                   "boolean or short string", "malformed")
        try:
            # in the executor: a live change waits (briefly) for the loop to take it
            out = await asyncio.get_running_loop().run_in_executor(
                None, self.session.set_params, changes)
        except Busy as exc:
            raise self._refuse(request, 409, str(exc), "running") from None
        except (ConfigError, ValueError) as exc:
            raise self._refuse(request, 400, " ".join(str(exc).splitlines()), "invalid"
                               ) from None
        return web.json_response(_json_safe(out))

    async def _learning(self, request: web.Request) -> web.StreamResponse:
        self._check_lease(request)
        data = await self._body(request, ("do",))
        action = data.get("do")
        if action not in ("freeze", "unfreeze", "reset"):
            raise self._refuse(request, 400, "do: 'freeze', 'unfreeze' or 'reset'",
                               "malformed")
        try:
            # in the executor: the loop takes it at a sample (a reset: period) boundary
            out = await asyncio.get_running_loop().run_in_executor(
                None, self.session.learning, action)
        except Busy as exc:
            raise self._refuse(request, 409, str(exc), "running") from None
        except (ConfigError, ValueError) as exc:
            raise self._refuse(request, 400, " ".join(str(exc).splitlines()), "invalid"
                               ) from None
        return web.json_response(_json_safe(out))

    # --- the stream -------------------------------------------------------------------

    async def _pump(self) -> None:
        last_state_t = 0.0
        while True:
            # a block from the loop wakes the pump at once; the state goes out every 0.25 s
            try:
                await asyncio.wait_for(self._pushed.wait(), PUMP_S)
            except TimeoutError:
                pass
            self._pushed.clear()
            try:
                frames = self.session.feed.pump()
            except Exception:  # noqa: BLE001 - the view must not die with one bad block
                log.exception("stream pump")
                continue
            rid = self.session.run_id
            first_new = self.seq + 1
            new: list[str] = []
            for f in frames:
                self.seq += 1
                f.update(type="frame", seq=self.seq, run=rid)
                text = json.dumps(f, separators=(",", ":"))  # encoded once for every viewer
                self.frames.append((self.seq, text))
                new.append(text)
                self.stats["frames"] += 1
            now = time.monotonic()
            state = None
            if frames or now - last_state_t > 0.25:
                st = self._state()
                st["type"] = "state"
                state = json.dumps(st, separators=(",", ":"))
                if state == self._state_text and not frames and now - last_state_t < 2:
                    state = None
                else:
                    self._state_text, last_state_t = state, now
            if frames:
                self._new.set()
            for ws in list(self.viewers):
                q = ws._pz_queue
                if ws._pz_cursor >= first_new - 1:  # up to date: this tick's frames
                    q.extend(new)
                else:  # joined: the history it has not seen, once
                    q.extend(t for sq, t in self.frames if sq > ws._pz_cursor)
                ws._pz_cursor = self.seq
                if state is not None:
                    q.append(state)
                if q:
                    ws._pz_wake.set()

    async def _stream(self, request: web.Request) -> web.StreamResponse:
        if self.public:
            self._check_token(request, request.query.get("token", ""))
        ws = web.WebSocketResponse(max_msg_size=MAX_WS_MESSAGE, heartbeat=10.0)
        await ws.prepare(request)
        ws._pz_queue = collections.deque(maxlen=int(STALL_S / PUMP_S) * 4)  # type: ignore[attr-defined]
        ws._pz_cursor = max(0, self.seq - 200)  # type: ignore[attr-defined]  # ~10 s of history
        ws._pz_wake = asyncio.Event()  # type: ignore[attr-defined]
        self.viewers.add(ws)
        self.stats["viewers_peak"] = max(self.stats["viewers_peak"], len(self.viewers))
        peer = request.remote
        sender = asyncio.create_task(self._send_loop(ws, peer))
        bucket = _Bucket(RATE_PER_S)
        try:
            async for msg in ws:
                if msg.type == WSMsgType.TEXT:
                    if not bucket.take():
                        self.stats["viewers_closed_flood"] += 1
                        self.refused["flood"] += 1
                        self._log_refusal("viewer %s closed: more than %g messages a second",
                                          peer, RATE_PER_S)
                        await ws.close(code=1008, message=b"flood")
                        break
                    try:
                        data = json.loads(msg.data)
                        ok = isinstance(data, dict) and data.get("type") == "ping" and \
                            len(data) == 1
                    except ValueError:
                        ok = False
                    if not ok:
                        self.stats["messages_refused"] += 1
                        self.refused["malformed"] += 1
                        self._log_refusal("viewer %s: refused message %r (a viewer sends "
                                          'only {"type": "ping"})', peer, msg.data[:80])
                        await ws.send_str(json.dumps({"type": "error", "error":
                                                      "refused: a viewer sends only "
                                                      '{"type": "ping"}'}))
                        continue
                    await ws.send_str('{"type":"pong"}')
                elif msg.type == WSMsgType.ERROR:
                    self.refused["oversized"] += 1
                    self._log_refusal("viewer %s closed: %s", peer, ws.exception())
                    break
                elif msg.type == WSMsgType.BINARY:
                    self.refused["malformed"] += 1
                    self._log_refusal("viewer %s: refused a binary message", peer)
        finally:
            self.viewers.discard(ws)
            sender.cancel()
        return ws

    async def _send_loop(self, ws: Any, peer: str | None) -> None:
        q, wake = ws._pz_queue, ws._pz_wake
        try:
            while not ws.closed:
                await wake.wait()
                wake.clear()
                while q:
                    text = q.popleft()
                    try:
                        await asyncio.wait_for(ws.send_str(text), STALL_S)
                    except TimeoutError:
                        self.stats["viewers_closed_stalled"] += 1
                        log.warning("viewer %s closed: %g s behind (stalled)", peer, STALL_S)
                        await ws.close(code=1008, message=b"stalled")
                        return
                if len(q) == q.maxlen:  # dropped what it could not take: it is behind
                    pass
        except (ConnectionResetError, asyncio.CancelledError):
            return
        except Exception as exc:  # noqa: BLE001 - a viewer gone mid-send
            log.info("viewer %s: %s", peer, exc)


def _json_safe(x: Any) -> Any:
    """NaN and infinities as None, Paths as strings (JSON has neither)."""
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, dict):
        return {str(k): _json_safe(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_json_safe(v) for v in x]
    if isinstance(x, Path):
        return str(x)
    return x
