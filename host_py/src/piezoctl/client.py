"""A Python client of ``piezoctl serve``, in the manner of PIPython (docs/api.md).

    from piezoctl.client import connect

    with connect("http://127.0.0.1:8765/", token=open("runs/x_serve/serve.token").read()) as bench:
        print(bench.state()["state"])                 # idle, running, ramping, completed, ...
        bench.set_params({"reference.amplitude": 4e-6})   # validated, read back
        bench.start()
        for frame in bench.subscribe(seconds=1.0):    # the min/max stream the page draws
            print(frame["t"][-1], max(frame["y"]))
        bench.stop()                                   # ramp to 0 V
        bench.download(bench.state()["run"], "run.parquet")

Standard library only (``urllib``): the stream is read with ``GET /api/frames`` (long
poll), the page's WebSocket carries the same frames. A refusal of the server (no token,
another client controls, an invalid parameter, a run under way) raises
:class:`ServerRefused` with the server's reason.
"""

from __future__ import annotations

import json
import time
import urllib.error
import urllib.request
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from piezoctl.errors import PiezoctlError

__all__ = ["BenchClient", "ServerRefused", "connect"]


class ServerRefused(PiezoctlError, RuntimeError):
    """The server refused a request; ``status`` is the HTTP status, ``code`` its kind
    (``token``, ``busy``, ``no_lease``, ``invalid``, ``malformed``, ``running``, ...).

    Parameters
    ----------
    status : int
        HTTP status.
    code : str
        The kind of refusal.
    reason : str
        The server's reason, one line.
    """

    def __init__(self, status: int, code: str, reason: str) -> None:
        super().__init__(f"{reason} (HTTP {status}, {code})")
        self.status, self.code, self.reason = status, code, reason


class BenchClient:
    """One connection to a server (:func:`connect`).

    Parameters
    ----------
    url : str
        ``http://HOST:PORT/``.
    token : str, optional
        The control token (None: read only).
    timeout : float, optional
        Seconds to wait for an answer.
    """

    def __init__(self, url: str, token: str | None = None, timeout: float = 10.0) -> None:
        self.url = url.rstrip("/") + "/"
        self.token = token.strip() if token else None
        self.timeout = timeout
        self.lease: str | None = None

    # --- plumbing -----------------------------------------------------------------

    def _request(self, method: str, path: str, body: dict[str, Any] | None = None,
                 raw: bool = False, timeout: float | None = None) -> Any:
        data = None if body is None else json.dumps(body).encode()
        req = urllib.request.Request(self.url + path.lstrip("/"), data=data, method=method)
        if data is not None:
            req.add_header("Content-Type", "application/json")
        if self.token:
            req.add_header("Authorization", f"Bearer {self.token}")
        if self.lease:
            req.add_header("X-Piezoctl-Lease", self.lease)
        try:
            with urllib.request.urlopen(req, timeout=timeout or self.timeout) as resp:
                payload = resp.read()
        except urllib.error.HTTPError as exc:
            text = exc.read().decode("utf-8", "replace")
            try:
                err = json.loads(text)
                reason, code = err.get("error", text), err.get("code", "")
            except ValueError:
                reason, code = text.strip() or exc.reason, ""
            raise ServerRefused(exc.code, code, reason) from None
        return payload if raw else json.loads(payload)

    def _control(self, path: str, body: dict[str, Any] | None = None) -> Any:
        """A request that needs the lease: claimed when this client has none, claimed
        again once if it expired."""
        if self.lease is None:
            self.claim()
        try:
            return self._request("POST", path, body or {})
        except ServerRefused as exc:
            if exc.code != "no_lease":
                raise
            self.claim()
            return self._request("POST", path, body or {})

    # --- reading ------------------------------------------------------------------

    def state(self) -> dict[str, Any]:
        """The loop's own state: ``state`` (idle, starting, running, ramping, completed,
        stopped, faulted), ``flags`` (saturated, degraded), ``fault`` in words, samples,
        missed samples, the last command ``output_V``, the metrics of a run that ended."""
        return self._request("GET", "api/state")

    def params(self) -> dict[str, Any]:
        """The parameters the next run uses, as the server read them back:
        ``{"values": {KEY: value}, "overrides": {KEY: value}}``."""
        return self._request("GET", "api/params")

    def runs(self) -> list[dict[str, Any]]:
        """The server's runs: id, done, exit code."""
        return self._request("GET", "api/runs")

    def subscribe(self, seconds: float | None = None, frames: int | None = None,
                  history: bool = False) -> Iterator[dict[str, Any]]:
        """The stream's frames as they come (each: ``t``, ``r``, ``y``, ``e``, ``u``,
        ``Q``, ``Qdot``, ``status`` lists, min/max per bin; ``seq``, ``run``, and on the
        newest of a batch ``samples`` and ``missed``).

        Parameters
        ----------
        seconds : float, optional
            Stop after this many seconds.
        frames : int, optional
            Stop after this many frames.
        history : bool, optional
            Begin with the frames the server still keeps (about the last 30 s) instead
            of the next new one.

        Yields
        ------
        dict
        """
        after = -1 if history else int(self.state()["seq"])
        end = None if seconds is None else time.monotonic() + seconds
        n = 0
        while (end is None or time.monotonic() < end) and (frames is None or n < frames):
            got = self._request("GET", f"api/frames?after={after}&wait=0.5")
            for f in got["frames"]:
                after = max(after, f["seq"])
                yield f
                n += 1
                if frames is not None and n >= frames:
                    return
            after = max(after, got["seq"]) if not got["frames"] else after

    def download(self, run: int, path: str | Path, name: str = "log.parquet") -> Path:
        """Save a file of run ``run`` (``log.parquet``, ``metrics.json``,
        ``log.meta.json``, ``plot.png``) to ``path``.

        Parameters
        ----------
        run : int
            The run id (``state()["run"]``).
        path : str or Path
            Where to write it.
        name : str, optional
            Which file.
        """
        data = self._request("GET", f"api/runs/{int(run)}/{name}", raw=True)
        p = Path(path)
        p.write_bytes(data)
        return p

    # --- changing -----------------------------------------------------------------

    def claim(self) -> str:
        """Take the control lease (refused with the reason when another client holds it)."""
        self.lease = None
        self.lease = self._request("POST", "api/control/claim", {})["lease"]
        return self.lease

    def release(self) -> None:
        """Give the control lease back."""
        if self.lease is not None:
            try:
                self._request("POST", "api/control/release", {})
            finally:
                self.lease = None

    def set_params(self, changes: dict[str, Any]) -> dict[str, Any]:
        """Set parameters (``--set`` keys), validated by the files' rules; returns
        :meth:`params` as read back (a served target: also ``target``, read back from
        it; only between runs, the servo takes parameters only while idle). During a run
        only the live keys
        (:data:`piezoctl.serve.live.LIVE_KEYS`: the reference's amplitude, offset,
        frequency, ``controller.u_limit`` down, ``gains.lambda``, ``gains.delta_d``): the
        loop takes them at a sample boundary, and the answer's ``live`` says which
        (``sample``) and what the loop has then (``read_back``).

        Parameters
        ----------
        changes : dict
            e.g. ``{"reference.amplitude": 4e-6, "experiment.duration": 0.5}``.
        """
        return self._control("api/params", {"set": changes})

    def learning(self, action: str) -> dict[str, Any]:
        """Freeze, unfreeze or reset the running loop's learning feedforward
        (``[learning]``, docs/learning.md): taken by the loop at a sample boundary (a reset,
        table 0 and learning armed, at the table's next period boundary), recorded in the
        run's ``log.meta.json`` ``live_changes``. Returns ``learning`` (the loop's
        read-back: ``updates``, ``frozen`` -- "learning", "done", "error grew", "frozen by
        the loop" --, ``frozen_at_sample``, ``table_peak_m``) and ``live`` (``sample``).
        Refused (``invalid``) without ``[learning]``, (``running``, 409) without a run.

        Parameters
        ----------
        action : {"freeze", "unfreeze", "reset"}
        """
        return self._control("api/learning", {"do": action})

    def start(self) -> int:
        """Start a run with the current parameters; returns its id."""
        return int(self._control("api/start")["run"])

    def stop(self, wait: float = 10.0) -> dict[str, Any]:
        """Stop the run (the loop ramps to 0 V); wait at most ``wait`` seconds for it to
        end; returns the state.

        Parameters
        ----------
        wait : float, optional
            Seconds to wait for the loop (0: at once).
        """
        return self._request("POST", "api/stop", {"wait": wait},
                             timeout=self.timeout + wait)

    def wait(self, timeout: float = 60.0, poll: float = 0.1) -> dict[str, Any]:
        """Wait until no run is under way (its exit code known: a served target says
        ``faulted`` from the faulted record on, while its records still come); returns
        the state.

        Parameters
        ----------
        timeout : float, optional
            Seconds at most.
        poll : float, optional
            Seconds between two looks.
        """
        end = time.monotonic() + timeout
        while True:
            st = self.state()
            ended = st["state"] == "idle" or st.get("exit_code") is not None
            if (st["state"] not in ("starting", "running", "ramping") and ended) or \
                    time.monotonic() > end:
                return st
            time.sleep(poll)

    def close(self) -> None:
        """Release the lease (if held)."""
        try:
            self.release()
        except (ServerRefused, OSError):
            pass

    def __enter__(self) -> BenchClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def connect(url: str, token: str | None = None, timeout: float = 10.0) -> BenchClient:
    """A client of the server at ``url`` (checked: its state is read once).

    Parameters
    ----------
    url : str
        ``http://HOST:PORT/``.
    token : str, optional
        The control token (None: read only).
    timeout : float, optional
        Seconds to wait for an answer.

    Returns
    -------
    BenchClient
    """
    c = BenchClient(url, token, timeout)
    c.state()
    return c
