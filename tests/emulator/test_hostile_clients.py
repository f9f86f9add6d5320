"""The emulator outlives hostile clients (issue 8.2): garbage, 70 kB without a
delimiter, connect-and-close, an idle held connection and 50 concurrent connects, then
a real paper run (as the README runs it) completes with the metrics of ``sim``.

TCP and pty, each against one ``piezoctl-emulator`` process with a 1 s client timeout.
"""

from __future__ import annotations

import json
import os
import random
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from piezoctl_core.protocol import load_protocol

from tests.emulator.wire import frames_until_eof

BIN = Path(sys.executable).parent
EXP = "config/experiments/paper_step_disturbance.toml"
PROTO = load_protocol()
ERR = {e.name: e.code for e in PROTO.errors}
TIMEOUT = 30.0


@pytest.fixture(scope="module")
def sim_metrics(tmp_path_factory):
    out = tmp_path_factory.mktemp("sim")
    r = subprocess.run([str(BIN / "piezoctl"), "sim", EXP, "--out", str(out), "--quiet"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    return json.loads((out / "metrics.json").read_text())


def _emulator(*link: str) -> tuple[subprocess.Popen, list[str]]:
    p = subprocess.Popen([str(BIN / "piezoctl-emulator"), EXP, *link, "--client-timeout", "1"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    line = p.stdout.readline().split()
    assert line[:1] == ["PIEZOCTL-EMULATOR"], (line, p.stderr.read())
    assert "dropped after 1 s" in " ".join(line)
    return p, line


def _hostile_bytes() -> list[bytes]:
    rng = random.Random(8)
    return [bytes(rng.randrange(256) for _ in range(5000)),           # garbage, with zeros
            bytes(rng.randrange(1, 256) for _ in range(70_000))]      # 70 kB, no delimiter


def _frames(sock: socket.socket) -> list[tuple[str, dict]]:
    """Everything until EOF, decoded."""
    return frames_until_eof(sock, TIMEOUT)


def _paper_run(spec: str, out: Path, sim_metrics: dict) -> None:
    r = subprocess.run([str(BIN / "piezoctl"), "run", EXP, "--transport", spec, "--out",
                        str(out), "--quiet"], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0 and "50000 samples, exit 0: completed" in r.stdout, \
        r.stdout + r.stderr
    m = json.loads((out / "metrics.json").read_text())
    for key in ("rms_error_m", "peak_abs_u_V", "peak_abs_error_m"):
        assert m[key] == pytest.approx(sim_metrics[key], rel=2e-3), key
    assert m["frames_dropped"] == 0 and m["fault_frames"] == 0


def _stop(p: subprocess.Popen) -> str:
    assert p.poll() is None, "the emulator died"
    p.terminate()
    _, err = p.communicate(timeout=TIMEOUT)
    assert p.returncode == 143 and "Traceback" not in err, err  # SIGTERM: 128 + 15
    return err


def test_tcp_hostile_session_then_paper_run(tmp_path, sim_metrics):
    p, line = _emulator("--serial", "tcp:0")
    addr = ("127.0.0.1", int(line[4]))
    try:
        for blob in _hostile_bytes():
            s = socket.create_connection(addr, timeout=TIMEOUT)
            s.sendall(blob)
            s.close()
        for _ in range(5):  # connect and close
            socket.create_connection(addr, timeout=TIMEOUT).close()
        idle = socket.create_connection(addr, timeout=TIMEOUT)  # holds the bench, silent
        time.sleep(0.2)
        crowd = [socket.create_connection(addr, timeout=TIMEOUT) for _ in range(50)]
        for c in crowd:  # every one refused: one Fault BUSY, then closed
            assert [(n, f["code"]) for n, f in _frames(c)] == [("Fault", ERR["BUSY"])]
            c.close()
        got = _frames(idle)  # dropped after the 1 s client timeout, with the reason
        assert [(n, f["code"]) for n, f in got] == [("Fault", ERR["LINK_LOST"])]
        idle.close()
        _paper_run(f"serial:socket://{addr[0]}:{addr[1]}", tmp_path / "run", sim_metrics)
    finally:
        err = _stop(p)
    stats = dict(kv.split("=", 1) for kv in err.split() if "=" in kv)
    assert (stats.get("rejected_clients"), stats.get("idle_drops")) == ("50", "1"), stats


def test_pty_hostile_session_then_paper_run(tmp_path, sim_metrics):
    p, line = _emulator("--serial", "pty")
    path = line[3]
    try:
        for blob in _hostile_bytes():
            fd = os.open(path, os.O_RDWR | os.O_NOCTTY)
            os.write(fd, blob)
            time.sleep(0.2)
            os.close(fd)
        for _ in range(5):  # open and close
            os.close(os.open(path, os.O_RDWR | os.O_NOCTTY))
        idle = os.open(path, os.O_RDWR | os.O_NOCTTY)  # held silent (no lock) during the run
        try:
            time.sleep(1.5)  # its session ends at the 1 s client timeout
            _paper_run(f"serial:{path}", tmp_path / "run", sim_metrics)
        finally:
            os.close(idle)
    finally:
        err = _stop(p)
    # the idle holder's session, then the run's (the idle holder still holds the pty
    # after the host left, so that session ends by silence, not by hang-up)
    assert "idle_drops=2" in err, err
