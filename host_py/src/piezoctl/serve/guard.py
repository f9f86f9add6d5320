"""The checks of ``piezoctl serve``'s requests: token, control lease, body, rate.

:class:`Guard` is the part of :class:`piezoctl.serve.app.Server` that refuses: a request
without the token (401), without the lease or with another client's (409), a body that is
not a small JSON object with known keys (400, 413 beyond :data:`MAX_BODY` bytes), a flood
(429: more than :data:`RATE_PER_S` requests or :data:`READ_RATE_PER_S` reads a second from
one client). Every refusal is counted and logged (at most :data:`LOG_PER_S` lines a second).
The lease ends after :data:`LEASE_S` seconds without a request.
"""

from __future__ import annotations

import hmac
import json
import logging
import time
from typing import Any

from aiohttp import web

from piezoctl.errors import PiezoctlError

__all__ = ["LEASE_S", "LOG_PER_S", "MAX_BODY", "RATE_PER_S", "READ_RATE_PER_S", "Guard"]

log = logging.getLogger("piezoctl.serve")

#: Seconds without a request after which the control lease ends.
LEASE_S = 15.0
#: Largest request body [bytes].
MAX_BODY = 4096
#: Requests (or viewer messages) a second one client may send.
RATE_PER_S = 20.0
#: Refusals logged one by one per second (the rest: counted in one line).
LOG_PER_S = 20
#: Reads (``GET /api/...``) a second one client may send.
READ_RATE_PER_S = 50.0


class _Refused(PiezoctlError):
    """A request refused: HTTP ``status``, the ``reason`` in words, its ``code``."""

    def __init__(self, status: int, reason: str, code: str) -> None:
        super().__init__(reason)
        self.status, self.reason, self.code = status, reason, code


class _Bucket:
    """A token bucket: ``rate`` a second, bursts of ``2 rate``."""

    def __init__(self, rate: float) -> None:
        self.rate, self.level, self.t = rate, 2 * rate, time.monotonic()

    def take(self) -> bool:
        now = time.monotonic()
        self.level = min(2 * self.rate, self.level + (now - self.t) * self.rate)
        self.t = now
        if self.level < 1:
            return False
        self.level -= 1
        return True


class Guard:
    """The request checks of :class:`piezoctl.serve.app.Server` (a mixin: the server holds
    ``token``, ``public``, ``lease``, ``refused``, the rate buckets and the log counters)."""

    token: str
    public: bool
    lease: dict[str, Any] | None
    refused: Any
    _buckets: dict[str, _Bucket]
    _log_t0: float
    _log_n: int
    _log_dropped: int

    def _refuse(self, request: web.Request, status: int, reason: str, code: str) -> _Refused:
        self.refused[code] += 1
        self._log_refusal("refused %s %s from %s: %s", request.method, request.path,
                          request.remote, reason)
        return _Refused(status, reason, code)

    def _log_refusal(self, fmt: str, *args: Any) -> None:
        """Log a refusal: at most :data:`LOG_PER_S` lines a second, then one line with how
        many more there were (a flood must not flood the log, nor stall the server on a
        slow stderr)."""
        now = time.monotonic()
        if now - self._log_t0 >= 1.0:
            if self._log_dropped:
                log.warning("... and %d more refusals in that second (not logged one by one)",
                            self._log_dropped)
            self._log_t0, self._log_n, self._log_dropped = now, 0, 0
        if self._log_n < LOG_PER_S:
            self._log_n += 1
            log.warning(fmt, *args)
        else:
            self._log_dropped += 1

    @web.middleware
    async def _guard(self, request: web.Request, handler: Any) -> web.StreamResponse:
        try:
            if self.public and request.path.startswith("/api/") and \
                    request.path != "/api/stream":
                self._check_token(request)
            if request.path.startswith("/api/"):
                post = request.method == "POST"
                if not self._bucket(request, post).take():
                    rate = RATE_PER_S if post else READ_RATE_PER_S
                    raise self._refuse(request, 429, f"more than {rate:g} "
                                       f"{'requests' if post else 'reads'} a second: slow "
                                       "down", "flood")
            return await handler(request)
        except _Refused as exc:
            return web.json_response({"error": exc.reason, "code": exc.code},
                                     status=exc.status)
        except web.HTTPRequestEntityTooLarge:
            self.refused["oversized"] += 1
            self._log_refusal("refused %s %s from %s: body larger than %d bytes",
                              request.method, request.path, request.remote, MAX_BODY)
            return web.json_response({"error": f"body larger than {MAX_BODY} bytes",
                                      "code": "oversized"}, status=413)

    def _bucket(self, request: web.Request, post: bool = True) -> _Bucket:
        """The rate bucket of a request: the lease holder's own, else one per address and
        kind (with or without a valid token), so a flood from the same machine does not
        slow the controlling client down."""
        le = self.lease
        lid = request.headers.get("X-Piezoctl-Lease", "")
        if le is not None and lid and hmac.compare_digest(lid.encode(), le["id"].encode()):
            key = "lease"
        else:
            auth = request.headers.get("Authorization", "")
            ok = auth.startswith("Bearer ") and hmac.compare_digest(auth[7:].encode(),
                                                                    self.token.encode())
            key = f"{'token' if ok else 'anon'}:{request.remote}"
        key += ":post" if post else ":get"
        if key not in self._buckets and len(self._buckets) > 1000:
            self._buckets.clear()  # many addresses: start over rather than grow
        return self._buckets.setdefault(key, _Bucket(RATE_PER_S if post else READ_RATE_PER_S))

    def _check_token(self, request: web.Request, given: str | None = None) -> None:
        if given is None:
            auth = request.headers.get("Authorization", "")
            given = auth[7:] if auth.startswith("Bearer ") else ""
        if not given or not hmac.compare_digest(given.encode(), self.token.encode()):
            raise self._refuse(request, 401, "no valid token (Authorization: Bearer TOKEN; "
                               "the token is in the server's token file)", "token")

    def _lease_alive(self) -> bool:
        le = self.lease
        if le is None:
            return False
        if time.monotonic() - le["seen"] > LEASE_S:
            log.info("control lease of %s ended (%g s without a request)", le["peer"], LEASE_S)
            self.lease = None
            return False
        return True

    def _check_lease(self, request: web.Request) -> None:
        self._check_token(request)
        lid = request.headers.get("X-Piezoctl-Lease", "")
        if not self._lease_alive():
            raise self._refuse(request, 409, "no control lease: claim it first "
                               "(POST /api/control/claim)", "no_lease")
        assert self.lease is not None
        if not hmac.compare_digest(lid.encode(), self.lease["id"].encode()):
            raise self._refuse(request, 409, self._held_by(), "busy")
        self.lease["seen"] = time.monotonic()

    def _held_by(self) -> str:
        le = self.lease
        assert le is not None
        since = time.strftime("%H:%M:%S", time.gmtime(le["since"]))
        return (f"refused: another client controls the bench ({le['peer']}, since {since} "
                f"UTC); it ends with its release or {LEASE_S:g} s without a request")

    async def _body(self, request: web.Request, allowed: tuple[str, ...]) -> dict[str, Any]:
        raw = await request.read()
        if not raw:
            return {}
        try:
            data = json.loads(raw)
        except (ValueError, UnicodeDecodeError):
            raise self._refuse(request, 400, "malformed body: not JSON", "malformed") from None
        if not isinstance(data, dict):
            raise self._refuse(request, 400, "malformed body: not a JSON object", "malformed")
        bad = sorted(set(data) - set(allowed))
        if bad:
            raise self._refuse(request, 400, f"unknown key(s) {', '.join(map(repr, bad))} "
                               f"(allowed: {', '.join(allowed) or 'none'})", "malformed")
        return data
