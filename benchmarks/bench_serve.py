"""Soak of ``piezoctl serve`` (issue 24): N viewers on the stream for a run of M minutes of
bench time on the emulator, with a misbehaving client every few seconds (one that drops
its connection, one that stalls, one that floods requests, one that sends garbage, one that
sends an oversized message, one that tries to change things without the token, a second
controller), side by side with the same run without the server (``piezoctl run``).

Both the server and ``piezoctl run`` run as their own processes (as a lab runs them); the
viewers and the misbehaving clients run here, in one asyncio loop. Reported per clock:
samples recorded, missed samples and the longest gap (served vs run), CPU per period of the
loop, whether the two records are the same (lockstep: bit for bit; real time: the served
record has no gap the loop did not report), frames each viewer got and the refusals logged.

    python benchmarks/bench_serve.py                      # 10 viewers x 10 min, both clocks
    python benchmarks/bench_serve.py --minutes 0.5 --clock lockstep --viewers 4

Not a test (tests/serve/test_soak.py runs a short one through :func:`soak`).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
PZ = str(ROOT / ".venv" / "bin" / "piezoctl")
EXP = "sine_icsmc_paper"
#: Columns of the record compared bit for bit in lockstep (t_wall, latency are wall clock).
SAME = ("t", "r", "y", "u", "u_unsat", "q", "qdot", "Q", "Qdot", "s", "z", "fhat", "status")
BAD_KINDS = ("drop", "stall", "flood", "garbage", "oversized", "no_token", "second_controller")


def _log(run_dir: Path) -> dict[str, np.ndarray]:
    import pyarrow.parquet as pq

    t = pq.read_table(run_dir / "log.parquet")
    return {c: t.column(c).to_numpy() for c in t.column_names}


#: Extra options of both ``run`` and ``serve`` (``--watchdog-ms``), set by :func:`main`.
EXTRA: list[str] = []


def _settings(seconds: float, rate_hz: float) -> list[str]:
    return ["--set", f"experiment.duration={seconds:g}", "--set",
            f"experiment.rate_hz={rate_hz:g}", *EXTRA]


def baseline(out: Path, seconds: float, rate_hz: float, clock: str) -> dict[str, Any]:
    """``piezoctl run`` of the same experiment (no server): its metrics.json."""
    subprocess.run([PZ, "run", EXP, "--transport", "inproc", "--clock", clock, "--format",
                    "parquet", "--out", str(out), "-q", *_settings(seconds, rate_hz)],
                   check=False, capture_output=True, text=True)
    return json.loads((out / "metrics.json").read_text())


async def _viewer(url: str, stats: dict[str, Any], done: asyncio.Event) -> None:
    import aiohttp

    ws_url = url.replace("http://", "ws://") + "api/stream"
    async with aiohttp.ClientSession() as s, s.ws_connect(ws_url, max_msg_size=0) as ws:
        last = None
        while not done.is_set():
            try:
                m = await ws.receive(timeout=0.5)
            except TimeoutError:
                continue
            if m.type != aiohttp.WSMsgType.TEXT:
                break
            msg = json.loads(m.data)
            if msg["type"] == "frame":
                stats["frames"] += 1
                if last is not None and msg["seq"] != last + 1:
                    stats["seq_gaps"] += 1
                last = msg["seq"]
                if "samples" in msg:
                    stats["samples"] = msg["samples"]
                    stats["missed"] = msg["missed"]
                stats["max_frame_bytes"] = max(stats["max_frame_bytes"], len(m.data))
                stats["spike_u_V"] = max(stats["spike_u_V"], max(
                    (abs(v) for v in msg["u"] if v is not None), default=0.0))
            elif msg["type"] == "state":
                stats["state"] = msg["state"]


async def _misbehave(kind: str, url: str, token: str) -> None:
    import aiohttp

    host, port = url.split("//")[1].rstrip("/").split(":")
    ws_url = url.replace("http://", "ws://") + "api/stream"
    timeout = aiohttp.ClientTimeout(total=10)
    async with aiohttp.ClientSession(timeout=timeout) as s:
        if kind == "drop":  # takes one message, then its connection is cut
            ws = await s.ws_connect(ws_url)
            await ws.receive(timeout=2)
            ws._response.connection.transport.abort()  # type: ignore[union-attr]
        elif kind == "stall":  # upgrades, then never reads
            r, w = await asyncio.open_connection(host, int(port))
            w.write(b"GET /api/stream HTTP/1.1\r\nHost: x\r\nUpgrade: websocket\r\n"
                    b"Connection: Upgrade\r\nSec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\n"
                    b"Sec-WebSocket-Version: 13\r\n\r\n")
            await w.drain()
            await asyncio.sleep(2.0)
            w.transport.abort()
        elif kind == "flood":  # 100 requests as fast as it can
            async def one() -> None:
                async with s.post(url + "api/params", json={"set": {"reference.amplitude": 1e-6}}) as r:
                    await r.read()
            await asyncio.gather(*(one() for _ in range(100)), return_exceptions=True)
        elif kind == "garbage":
            async with s.ws_connect(ws_url) as ws:
                for i in range(40):
                    await ws.send_str("{not json" if i % 2 else '{"type": "start"}')
                await asyncio.sleep(0.2)
        elif kind == "oversized":
            async with s.ws_connect(ws_url) as ws:
                await ws.send_str("x" * 100_000)
                await ws.receive(timeout=2)
        elif kind == "no_token":
            for path in ("api/start", "api/stop", "api/control/claim"):
                async with s.post(url + path, json={}) as r:
                    await r.read()
        elif kind == "second_controller":
            async with s.post(url + "api/control/claim", json={},
                              headers={"Authorization": f"Bearer {token}"}) as r:
                await r.read()
                assert r.status == 409, r.status


async def _one_bad(kind: str, url: str, token: str, bad: dict[str, int],
                   errors: list[str]) -> None:
    try:
        await _misbehave(kind, url, token)
        bad[kind] += 1
    except Exception as exc:  # noqa: BLE001 - reported, the soak goes on
        errors.append(f"{kind}: {type(exc).__name__}: {exc}")


async def _drive(url: str, token: str, viewers: int, every: float) -> dict[str, Any]:
    import aiohttp

    done = asyncio.Event()
    vstats = [{"frames": 0, "seq_gaps": 0, "samples": 0, "missed": 0, "state": None,
               "max_frame_bytes": 0, "spike_u_V": 0.0} for _ in range(viewers)]
    tasks = [asyncio.create_task(_viewer(url, st, done)) for st in vstats]
    await asyncio.sleep(0.5)
    h = {"Authorization": f"Bearer {token}"}
    bad: dict[str, int] = dict.fromkeys(BAD_KINDS, 0)
    errors: list[str] = []
    pending: list[asyncio.Task] = []
    async with aiohttp.ClientSession() as s:
        async with s.post(url + "api/control/claim", json={}, headers=h) as r:
            h["X-Piezoctl-Lease"] = (await r.json())["lease"]
        async with s.post(url + "api/start", json={}, headers=h) as r:
            assert r.status == 200, await r.text()
        t0 = time.monotonic()
        i = 0
        next_bad = t0 + every
        while True:
            async with s.get(url + "api/state") as r:
                st = await r.json()
            if st["state"] in ("completed", "stopped", "faulted"):
                break
            now = time.monotonic()
            if now >= next_bad:
                kind = BAD_KINDS[i % len(BAD_KINDS)]
                i += 1
                next_bad = now + every
                pending.append(asyncio.create_task(_one_bad(kind, url, token, bad, errors)))
            async with s.post(url + "api/control/renew", json={}, headers=h) as r:
                await r.read()
            await asyncio.sleep(0.1)
        wall = time.monotonic() - t0
    await asyncio.gather(*pending)
    await asyncio.sleep(1.0)  # the last frames
    done.set()
    await asyncio.gather(*tasks, return_exceptions=True)
    return {"state": st, "viewers": vstats, "bad": bad, "bad_errors": errors, "wall_s": wall}


def served(out: Path, seconds: float, rate_hz: float, clock: str, viewers: int,
           every: float) -> dict[str, Any]:
    """``piezoctl serve`` with ``viewers`` viewers and a misbehaving client every ``every``
    seconds of wall time; the run's metrics, the viewers' figures, the refusals logged."""
    out.mkdir(parents=True, exist_ok=True)
    err = (out / "serve.stderr").open("w")  # a pipe nobody reads would stall the server
    p = subprocess.Popen([PZ, "serve", EXP, "--transport", "inproc", "--clock", clock,
                          "--port", "0", "--out", str(out), "-q",
                          *_settings(seconds, rate_hz)],
                         stdout=subprocess.PIPE, stderr=err, text=True)
    try:
        p.stdout.readline()
        info = json.loads((out / "serve.json").read_text())
        token = (out / "serve.token").read_text().strip()
        got = asyncio.run(_drive(info["url"], token, viewers, every))
        rss = _rss_kb(p.pid)
        p.send_signal(signal.SIGINT)
        p.communicate(timeout=120)
    finally:
        if p.poll() is None:
            p.kill()
        err.close()
    got["server_exit"] = p.returncode
    got["server_peak_rss_MB"] = rss / 1024 if rss else None
    got["metrics"] = json.loads((out / "run001" / "metrics.json").read_text())
    logtext = (out / "run.log").read_text()
    got["refusals_logged"] = sum(("refused" in ln or "closed:" in ln)
                                 for ln in logtext.splitlines())
    got["refusals_counted_not_logged"] = sum(
        int(ln.split("... and ")[1].split()[0]) for ln in logtext.splitlines()
        if "more refusals in that second" in ln)
    return got


def _rss_kb(pid: int) -> int | None:
    try:
        for ln in Path(f"/proc/{pid}/status").read_text().splitlines():
            if ln.startswith("VmHWM:"):
                return int(ln.split()[1])
    except OSError:
        return None
    return None


def soak(out: Path, seconds: float, rate_hz: float = 2000.0, clock: str = "lockstep",
         viewers: int = 10, every: float = 3.0) -> dict[str, Any]:
    """The served run against ``piezoctl run``: figures and the record comparison.

    Parameters
    ----------
    out : Path
        Folder of both runs.
    seconds : float
        Bench time of the run [s].
    rate_hz : float, optional
        Control rate.
    clock : {"lockstep", "realtime"}, optional
        The bench's clock.
    viewers : int, optional
        Viewers on the stream.
    every : float, optional
        A misbehaving client every this many seconds of wall time.
    """
    out.mkdir(parents=True, exist_ok=True)
    base = baseline(out / "run", seconds, rate_hz, clock)
    srv = served(out / "served", seconds, rate_hz, clock, viewers, every)
    a, b = _log(out / "served" / "run001"), _log(out / "run")
    n = int(round(seconds * rate_hz))
    res: dict[str, Any] = {
        "clock": clock, "bench_s": seconds, "rate_hz": rate_hz, "viewers": viewers,
        "samples_planned": n, "served": {k: srv["metrics"].get(k) for k in (
            "exit_code", "reason", "missed_samples", "longest_gap_periods",
            "cpu_per_period_s", "loop_rate_hz", "deadline_misses", "verdict")},
        "run": {k: base.get(k) for k in ("exit_code", "reason", "missed_samples",
                                         "longest_gap_periods", "cpu_per_period_s",
                                         "loop_rate_hz", "deadline_misses", "verdict")},
        "served_rows": int(a["t"].size), "run_rows": int(b["t"].size),
        "served_wall_s": srv["wall_s"], "misbehaving_clients": srv["bad"],
        "misbehaving_errors": srv["bad_errors"], "refusals_logged": srv["refusals_logged"],
        "refusals_counted_not_logged": srv["refusals_counted_not_logged"],
        "server_exit": srv["server_exit"], "server_peak_rss_MB": srv["server_peak_rss_MB"],
        "viewer_frames": [v["frames"] for v in srv["viewers"]],
        "viewer_seq_gaps": [v["seq_gaps"] for v in srv["viewers"]],
        "viewer_last_samples": [v["samples"] for v in srv["viewers"]],
        "viewer_max_frame_bytes": max(v["max_frame_bytes"] for v in srv["viewers"]),
        "final_state": srv["state"]["state"],
    }
    # nothing lost: every sample the loop handled is a row; the rows' t have no gap that
    # the loop's own count does not have
    k = np.round(a["t"] * rate_hz).astype(np.int64)
    res["served_gaps_vs_count"] = int(k[-1] + 1 - k.size) - int(srv["metrics"]["missed_samples"])
    if clock == "lockstep":
        res["records_equal"] = a["t"].size == b["t"].size and all(
            np.array_equal(a[c], b[c], equal_nan=True) for c in SAME)
    return res


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=10.0, help="bench time per run")
    ap.add_argument("--rate", type=float, default=2000.0, help="control rate [Hz]")
    ap.add_argument("--viewers", type=int, default=10)
    ap.add_argument("--every", type=float, default=3.0,
                    help="a misbehaving client every S seconds of wall time")
    ap.add_argument("--clock", choices=("lockstep", "realtime", "both"), default="both")
    ap.add_argument("--out", default="runs/bench_serve")
    ap.add_argument("--experiment", default="sine_icsmc_paper",
                    help="experiment (default sine_icsmc_paper)")
    ap.add_argument("--watchdog-ms", type=float, default=None,
                    help="the inproc bench's amplifier watchdog, for both runs (a loaded "
                    "machine's real-time stalls trip the default 20 ms)")
    a = ap.parse_args()
    global EXP
    EXP = a.experiment
    if a.watchdog_ms is not None:
        EXTRA.extend(["--watchdog-ms", f"{a.watchdog_ms:g}"])
    clocks = ("lockstep", "realtime") if a.clock == "both" else (a.clock,)
    report: dict[str, Any] = {"load_average_start": os.getloadavg(), "experiment": EXP,
                              "extra": EXTRA}
    for clock in clocks:
        t0 = time.monotonic()
        r = soak(Path(a.out) / clock, a.minutes * 60, a.rate, clock, a.viewers, a.every)
        r["bench_wall_s"] = time.monotonic() - t0
        r["load_average"] = os.getloadavg()
        report[clock] = r
        print(json.dumps(r, indent=1, default=str), flush=True)
    Path(a.out).mkdir(parents=True, exist_ok=True)
    (Path(a.out) / "report.json").write_text(json.dumps(report, indent=1, default=str))
    sys.exit(0)


if __name__ == "__main__":
    main()
