"""``piezoctl serve`` (issue 24): the loop runs as ``run`` does, nothing a client does
reaches it, every change is validated and read back, refusals say why and are logged,
stopping ramps to 0 V. Lockstep inproc runs are deterministic, so "changes nothing in the
loop" is tested as "the same record, bit for bit"."""

from __future__ import annotations

import asyncio
import json
import logging
import os
import signal
import socket
import subprocess
import sys
import threading
import time
import urllib.request
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from piezoctl.client import BenchClient, ServerRefused, connect
from piezoctl.logs.recorder import COLUMNS
from piezoctl.serve import serve_in_thread
from piezoctl.serve.stream import decimate

EXP = "sine_icsmc_paper"
ROOT = Path(__file__).resolve().parents[2]
PZ = str(ROOT / ".venv" / "bin" / "piezoctl")


def _log(run_dir: Path) -> dict[str, np.ndarray]:
    t = pq.read_table(run_dir / "log.parquet")
    return {c: t.column(c).to_numpy() for c in t.column_names}


def _raw(url: str, method: str, path: str, body: bytes | None, headers: dict | None = None):
    req = urllib.request.Request(url + path, data=body, method=method, headers=headers or {})
    try:
        with urllib.request.urlopen(req, timeout=10) as r:
            return r.status, json.loads(r.read())
    except urllib.error.HTTPError as exc:
        return exc.code, json.loads(exc.read())


def test_a_one_sample_spike_stays_in_the_frame():
    n = 1000
    block = np.zeros((n, len(COLUMNS)))
    block[:, 0] = np.arange(n) * 1e-4
    block[:, COLUMNS.index("u")] = 1.0
    block[437, COLUMNS.index("u")] = 55.0  # one sample
    block[800, COLUMNS.index("y")] = -3e-6
    block[:, COLUMNS.index("Q")] = np.nan  # a column not logged
    f = decimate(block)
    assert len(f["t"]) <= 128 and len(f["u"]) == len(f["t"])
    assert max(f["u"]) == 55.0 and min(f["u"]) == 1.0
    assert min(f["y"]) == -3e-6 and max(f["e"]) == 3e-6
    assert all(v is None for v in f["Q"])
    assert f["t"][0] == 0.0 and f["t"][-1] == block[-1, 0]


def test_params_validated_by_the_file_rules_and_read_back(tmp_path):
    with serve_in_thread(EXP, tmp_path, overrides=["experiment.duration=0.2"]) as srv:
        c = connect(srv.url, srv.token)
        got = c.set_params({"reference.amplitude": 3e-6, "controller.u_limit": 40.0})
        assert got["values"]["reference.amplitude"] == 3e-6
        assert got["values"]["controller.u_limit"] == 40.0
        with pytest.raises(ServerRefused) as e:
            c.set_params({"experiment.rate_hz": 1e9})
        assert e.value.code == "invalid" and "experiment.rate_hz" in e.value.reason
        assert "100..100000 Hz" in e.value.reason
        with pytest.raises(ServerRefused) as e:
            c.set_params({"reference.amplitude": 2e-3})  # beyond the tip range
        assert e.value.code == "invalid"
        with pytest.raises(ServerRefused) as e:
            c.set_params({"experiment.rat_hz": 5000})
        assert "unknown field" in e.value.reason
        # nothing of the refused ones was kept; the run uses what was read back
        assert c.params()["values"]["reference.amplitude"] == 3e-6
        rid = c.start()
        st = c.wait()
        assert st["state"] == "completed" and st["exit_code"] == 0
        meta = json.loads((tmp_path / f"run{rid:03d}" / "log.meta.json").read_text())
        assert meta["experiment"]["reference"]["amplitude"] == 3e-6
        assert meta["experiment"]["controller_overrides"] == {"u_limit": 40.0}
        r = _log(tmp_path / f"run{rid:03d}")["r"]
        assert np.max(np.abs(r)) == pytest.approx(3e-6 * np.sin(2 * np.pi * 0.2), rel=0.02)


def test_without_the_token_nothing_changes(tmp_path, caplog):
    caplog.set_level(logging.WARNING, "piezoctl.serve")
    with serve_in_thread(EXP, tmp_path, overrides=["experiment.duration=0.2"]) as srv:
        before = connect(srv.url).params()
        for tok in (None, "x" * 32):
            c = BenchClient(srv.url, tok)
            for call in (lambda: c.set_params({"reference.amplitude": 1e-6}), c.start,
                         c.stop, c.claim):
                with pytest.raises(ServerRefused) as e:
                    call()
                assert e.value.status == 401 and e.value.code == "token"
        st = connect(srv.url).state()
        assert st["state"] == "idle" and st["run"] is None
        assert connect(srv.url).params() == before
        assert not list(tmp_path.glob("run*"))
    assert sum("no valid token" in r.getMessage() for r in caplog.records) == 8


def test_a_second_controller_is_refused_with_a_reason(tmp_path):
    with serve_in_thread(EXP, tmp_path, overrides=["experiment.duration=0.2"]) as srv:
        a, b = connect(srv.url, srv.token), connect(srv.url, srv.token)
        a.claim()
        with pytest.raises(ServerRefused) as e:
            b.claim()
        assert e.value.status == 409 and e.value.code == "busy"
        assert "another client controls the bench (127.0.0.1, since" in e.value.reason
        with pytest.raises(ServerRefused):
            b.set_params({"reference.amplitude": 1e-6})
        with pytest.raises(ServerRefused):
            b.start()
        a.release()
        b.claim()  # free again
        assert b.set_params({"reference.amplitude": 1e-6})["values"][
            "reference.amplitude"] == 1e-6


def test_malformed_and_oversized_messages_are_refused_and_logged(tmp_path, caplog):
    caplog.set_level(logging.WARNING, "piezoctl.serve")
    with serve_in_thread(EXP, tmp_path, overrides=["experiment.duration=0.2"]) as srv:
        c = connect(srv.url, srv.token)
        lease = c.claim()
        h = {"Authorization": f"Bearer {srv.token}", "X-Piezoctl-Lease": lease,
             "Content-Type": "application/json"}
        url = srv.url.rstrip("/")
        assert _raw(url, "POST", "/api/params", b"{not json", h)[0] == 400
        assert _raw(url, "POST", "/api/params", b"[1, 2]", h)[0] == 400
        code, body = _raw(url, "POST", "/api/start", b'{"go": 1}', h)
        assert code == 400 and "unknown key(s) 'go'" in body["error"]
        code, body = _raw(url, "POST", "/api/params", json.dumps(
            {"set": {"reference.amplitude": "x" * 5000}}).encode(), h)
        assert code == 413 and body["code"] == "oversized"
        code, body = _raw(url, "POST", "/api/params", b'{"set": {"a b": 1}}', h)
        assert code == 400 and body["code"] == "malformed"
        code, body = _raw(url, "POST", "/api/stop", b'{"wait": "forever"}', h)
        assert code == 400
        # a viewer: a malformed message gets a refusal, an oversized one closes it
        import aiohttp

        async def viewer() -> tuple[str, int | None]:
            async with aiohttp.ClientSession() as s, s.ws_connect(url + "/api/stream") as ws:
                await ws.send_str('{"type": "start"}')
                while True:
                    m = await ws.receive(5)
                    if m.type == aiohttp.WSMsgType.TEXT and '"error"' in m.data:
                        err = json.loads(m.data)["error"]
                        break
                await ws.send_str("x" * 5000)
                while not ws.closed:
                    m = await ws.receive(5)
                    if m.type in (aiohttp.WSMsgType.CLOSE, aiohttp.WSMsgType.CLOSED):
                        break
                return err, ws.close_code

        err, close_code = asyncio.run(viewer())
        assert "refused" in err and close_code == 1009
        assert c.state()["state"] == "idle" and c.params()["overrides"] == {
            "experiment.duration": 0.2}
    msgs = [r.getMessage() for r in caplog.records]
    assert sum(m.startswith("refused POST") for m in msgs) == 6
    assert any("refused message" in m for m in msgs)
    assert any("larger than 4096 bytes" in m for m in msgs)


def test_stop_ramps_to_0_V(tmp_path):
    with serve_in_thread(EXP, tmp_path, overrides=["experiment.duration=20"]) as srv:
        c = connect(srv.url, srv.token)
        rid = c.start()
        while c.state()["samples"] < 3000:
            time.sleep(0.05)
        st = c.stop(wait=20)
        assert st["state"] == "stopped" and st["reason"] == "stopped by the controlling client"
        assert st["ramped_to_0V"] is True and st["output_V"] == 0.0
        ramp = srv.session._transport.after_stop
        assert len(ramp) == 20 and ramp[-1] == 0.0
        assert np.all(np.diff(np.abs(ramp)) <= 0)
        m = json.loads((tmp_path / f"run{rid:03d}" / "metrics.json").read_text())
        assert m["exit_code"] == 130 and m["reason"] == "stopped by the controlling client"
        log = _log(tmp_path / f"run{rid:03d}")
        assert log["t"].size == st["samples"] == m["missed_samples"] * 0 + log["t"].size
        assert np.array_equal(np.round(log["t"] / 1e-4), np.arange(log["t"].size))
        assert abs(ramp[0]) <= abs(log["u"][-1]) + 1e-12


def _runs_the_same(tmp_path, misbehave) -> None:
    """The served record with ``misbehave(srv)`` going on equals ``piezoctl run``'s."""
    ref = tmp_path / "run"
    subprocess.run([PZ, "run", EXP, "--transport", "inproc", "--duration", "1", "--format",
                    "parquet", "--out", str(ref), "-q"], check=True, capture_output=True)
    with serve_in_thread(EXP, tmp_path / "srv", overrides=["experiment.duration=1"]) as srv:
        c = connect(srv.url, srv.token)
        c.claim()
        stop = threading.Event()
        th = threading.Thread(target=misbehave, args=(srv, stop), daemon=True)
        th.start()
        time.sleep(0.3)
        try:
            rid = c.start()
            st = c.wait(60)
        finally:
            stop.set()
            th.join(20)
        assert st["state"] == "completed" and st["missed"] == 0
        got = _log(tmp_path / "srv" / f"run{rid:03d}")
    want = _log(ref)
    assert list(got) == list(want) == list(COLUMNS)
    assert got["t"].size == want["t"].size == 10_000
    for col in ("t", "r", "y", "u", "u_unsat", "q", "qdot", "Q", "Qdot", "s", "z", "fhat",
                "status"):
        assert np.array_equal(got[col], want[col], equal_nan=True), col
    want_schema = pq.read_schema(ref / "log.parquet")
    got_schema = pq.read_schema(tmp_path / "srv" / f"run{rid:03d}" / "log.parquet")
    assert got_schema.equals(want_schema, check_metadata=True)


def test_clients_that_disconnect_stall_or_flood_change_nothing_in_the_loop(tmp_path):
    def misbehave(srv, stop):
        host, port = "127.0.0.1", srv.server.port
        stalled = []
        i = 0
        while not stop.is_set():
            i += 1
            # a viewer that connects and never reads (its socket fills up)
            s = socket.create_connection((host, port))
            s.sendall(b"GET /api/stream HTTP/1.1\r\nHost: x\r\nUpgrade: websocket\r\n"
                      b"Connection: Upgrade\r\nSec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\n"
                      b"Sec-WebSocket-Version: 13\r\n\r\n")
            stalled.append(s)
            # a viewer that disconnects mid-handshake
            s2 = socket.create_connection((host, port))
            s2.sendall(b"GET /api/stream HTTP/1.1\r\nHost: x\r\n")
            s2.close()
            # a flood of requests without and with the token (the lease is the other's)
            b = BenchClient(srv.url, srv.token if i % 2 else None, timeout=2)
            for _ in range(30):
                try:
                    b.set_params({"reference.amplitude": 1e-6})
                except (ServerRefused, OSError):
                    pass
            for _ in range(60):  # and of reads
                try:
                    b.state()
                except (ServerRefused, OSError):
                    pass
            time.sleep(0.05)
        for s in stalled:
            s.close()

    _runs_the_same(tmp_path, misbehave)


def test_serve_cli_sigint_ramps_and_exits_130(tmp_path):
    out = tmp_path / "srv"
    p = subprocess.Popen([PZ, "serve", EXP, "--transport", "inproc", "--port", "0", "--out",
                          str(out), "--duration", "30"], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True)
    try:
        line = p.stdout.readline()
        assert line.startswith(f"serving {EXP} (inproc, lockstep) on http://127.0.0.1:")
        info = json.loads((out / "serve.json").read_text())
        assert oct((out / "serve.token").stat().st_mode & 0o777) == "0o600"
        c = connect(info["url"], (out / "serve.token").read_text())
        c.start()
        while c.state()["samples"] < 2000:
            time.sleep(0.05)
        p.send_signal(signal.SIGINT)
        rest, err = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 130, err
    m = json.loads((out / "run001" / "metrics.json").read_text())
    assert m["exit_code"] == 130 and m["reason"] == "server interrupted (Ctrl-C)"
    assert "output ramped to 0 V" in (out / "run.log").read_text()
    assert "last: stopped (server interrupted (Ctrl-C))" in rest
    assert (out / "run001" / "log.parquet").is_file()


@pytest.mark.parametrize("argv, needle", [
    (["--host", "0.0.0.0"], "--host: '0.0.0.0' is not a loopback address: add --allow-remote"),
    (["--host", "0.0.0.0", "--allow-remote"], "--token-file: listening on '0.0.0.0' needs"),
    (["--port", "70000"], "--port: 70000: not a port number"),
    (["--target", "4321"], "--transport: give --transport SPEC|inproc (a bench) or "
     "--target PORT (the target servo), one of them: got --target '4321' too"),
    (["--set", "experiment.rate_hz=1e9"], "1e+09 Hz is outside 100..100000 Hz"),
])
def test_serve_cli_refuses_with_one_line(tmp_path, argv, needle):
    r = subprocess.run([PZ, "serve", EXP, "--transport", "inproc", "--out",
                        str(tmp_path / "o"), *argv], capture_output=True, text=True,
                       timeout=60, env={**os.environ, "PYTHONWARNINGS": "ignore"})
    assert r.returncode == 2
    assert needle in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr


def test_api_doc_mentions_the_client():
    text = (ROOT / "docs" / "api.md").read_text()
    assert "piezoctl.client" in text and "serve_in_thread" in text
    assert sys.modules.get("piezoctl.client") is not None


def test_saturated_is_the_loops_own_flag(tmp_path):
    with serve_in_thread(EXP, tmp_path, overrides=["experiment.duration=0.3",
                                                   "controller.u_limit=0.5"]) as srv:
        c = connect(srv.url, srv.token)
        c.start()
        st = c.wait()
        assert st["state"] == "completed" and "saturated" in st["flags"]
        log = _log(tmp_path / "run001")
        sat = int(np.count_nonzero(log["status"].astype(np.int64) & 0x100))
        assert sat > 0 and st["saturated_samples"] == sat


def test_missed_samples_and_gaps_are_counted_from_the_rows():
    from piezoctl.serve.stream import ScopeFeed

    feed = ScopeFeed(1e-3)
    rows = np.zeros((100, len(COLUMNS)))
    k = np.r_[0:40, 52:100]  # 12 samples without a row: one gap of 12 periods
    rows = rows[:k.size]
    rows[:, 0] = k * 1e-3
    feed.push(rows[:50])
    feed.push(rows[50:])
    frames = feed.pump()
    assert feed.missed == 12 and feed.longest_gap == 12 and feed.rows == 88
    assert frames[-1]["samples"] == 88 and frames[-1]["missed"] == 12


def test_a_flood_of_refusals_does_not_flood_the_log(tmp_path, caplog):
    from piezoctl.serve.guard import LOG_PER_S

    caplog.set_level(logging.WARNING, "piezoctl.serve")
    with serve_in_thread(EXP, tmp_path) as srv:
        s = srv.server
        s._log_t0 = time.monotonic()
        for i in range(100):
            s._log_refusal("refused %d", i)
        s._log_t0 -= 1.0  # the next second
        s._log_refusal("refused %d", 100)
    lines = [r.getMessage() for r in caplog.records]
    assert lines[:LOG_PER_S] == [f"refused {i}" for i in range(LOG_PER_S)]
    assert lines[LOG_PER_S:] == [f"... and {100 - LOG_PER_S} more refusals in that second "
                                 "(not logged one by one)", "refused 100"]


def test_beyond_loopback_reading_needs_the_token_too(tmp_path):
    import aiohttp

    with serve_in_thread(EXP, tmp_path, public=True) as srv:
        with pytest.raises(ServerRefused) as e:
            BenchClient(srv.url).state()
        assert e.value.status == 401
        with pytest.raises(ServerRefused):
            BenchClient(srv.url, "y" * 32).params()
        assert connect(srv.url, srv.token).state()["state"] == "idle"

        async def ws(q: str) -> int:
            async with aiohttp.ClientSession() as s:
                try:
                    async with s.ws_connect(srv.url.replace("http", "ws") + "api/stream" + q):
                        return 101
                except aiohttp.WSServerHandshakeError as exc:
                    return exc.status

        assert asyncio.run(ws("")) == 401
        assert asyncio.run(ws(f"?token={srv.token}")) == 101
