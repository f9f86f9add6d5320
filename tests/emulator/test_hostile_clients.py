"""The emulator outlives hostile clients (issue 8.2): garbage, 70 kB without a
delimiter, connect-and-close, an idle held connection and 50 concurrent connects, then
a real paper run (as the README runs it) completes with the metrics of ``sim``. Over TCP
the bench is claimed by a valid frame, not by a connection (issue 18.8): a silent
connection never locks a real run out.

TCP and pty, each against one ``piezoctl-emulator`` process with a 1 s client timeout.
A silent client is told it lost the bench (``Fault LINK_LOST``, on a pty too): the tests
wait for that frame, never for a time, before they count the drops.
"""

from __future__ import annotations

import json
import os
import random
import select
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from piezoctl_core.protocol import FrameDecoder, decode_message, encode_message, load_protocol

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
            _leave(socket.create_connection(addr, timeout=TIMEOUT), blob)
        for _ in range(5):  # connect and close
            _leave(socket.create_connection(addr, timeout=TIMEOUT))
        silent = socket.create_connection(addr, timeout=TIMEOUT)  # holds nothing
        idle = socket.create_connection(addr, timeout=TIMEOUT)
        idle.sendall(_heartbeat())  # its valid frame claims the bench; then it is silent
        assert ("Heartbeat", 1) in [(n, s) for n, s, _ in _replies(idle)]
        crowd = [socket.create_connection(addr, timeout=TIMEOUT) for _ in range(50)]
        for c in [silent, *crowd]:  # every one refused: one Fault BUSY, then closed
            assert [(n, f["code"]) for n, f in _frames(c)] == [("Fault", ERR["BUSY"])]
            c.close()
        got = _frames(idle)  # dropped after the 1 s client timeout, with the reason
        assert [(n, f["code"]) for n, f in got if n == "Fault"] == [("Fault", ERR["LINK_LOST"])]
        idle.close()
        _paper_run(f"serial:socket://{addr[0]}:{addr[1]}", tmp_path / "run", sim_metrics)
    finally:
        err = _stop(p)
    stats = dict(kv.split("=", 1) for kv in err.split() if "=" in kv)
    assert (stats.get("rejected_clients"), stats.get("idle_drops")) == ("51", "1"), stats


def _leave(sock: socket.socket, blob: bytes = b"") -> None:
    """Send ``blob``, close our side and wait until the server has closed its side (it
    read up to our end): the connection has left before the next client comes, so the
    server cannot count it as a candidate refused when a client claims the bench (under
    load it did: rejected_clients 53 instead of 51)."""
    sock.sendall(blob)
    sock.shutdown(socket.SHUT_WR)
    sock.settimeout(TIMEOUT)
    while sock.recv(4096):
        pass
    sock.close()


def _heartbeat() -> bytes:
    fields = {"uptime": 0, "protocol_version": PROTO.version, "state": 0}
    return encode_message("Heartbeat", fields, 1, PROTO)


def _replies(sock: socket.socket) -> list[tuple[str, int, dict]]:
    """The frames that arrive on ``sock`` until the Heartbeat reply (at most TIMEOUT s)."""
    dec, out = FrameDecoder(PROTO), []
    sock.settimeout(TIMEOUT)
    while not any(n == "Heartbeat" for n, _, _ in out):
        chunk = sock.recv(4096)
        assert chunk, "closed before the Heartbeat reply"
        out += [(decode_message(f, PROTO)[0].name, f.seq, decode_message(f, PROTO)[1])
                for f in dec.feed(chunk)]
    return out


def test_a_silent_tcp_connection_does_not_lock_out_a_run(tmp_path):
    """Issue 18.8, as a user meets it: the emulator on TCP with its default 30 s client
    timeout, a connection that never sends a byte, then `piezoctl run` over TCP (as the
    README runs it): the run completes (exit 0) and the silent connection is refused (BUSY)
    and closed. A run refused because a client that did send a frame holds the bench exits
    3 and writes nothing. On 6cf3520 the silent connection held the bench: the run got
    BUSY, exit 3, for 30 s."""
    p = subprocess.Popen([str(BIN / "piezoctl-emulator"), EXP, "--serial", "tcp:0"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        line = p.stdout.readline().split()
        assert line[:1] == ["PIEZOCTL-EMULATOR"] and "after 30 s" in " ".join(line)
        addr = ("127.0.0.1", int(line[4]))
        spec = f"serial:socket://{addr[0]}:{addr[1]}"
        silent = socket.create_connection(addr, timeout=TIMEOUT)
        r = subprocess.run([str(BIN / "piezoctl"), "run", EXP, "--transport", spec, "--out",
                            str(tmp_path / "run"), "--quiet", "--duration", "0.5"],
                           capture_output=True, text=True, timeout=300)
        assert r.returncode == 0 and "5000 samples, exit 0: completed" in r.stdout, \
            r.stdout + r.stderr
        assert [(n, f["code"]) for n, f in _frames(silent)] == [("Fault", ERR["BUSY"])]
        silent.close()
        holder = socket.create_connection(addr, timeout=TIMEOUT)
        holder.sendall(_heartbeat())
        _replies(holder)  # the bench is the holder's
        r = subprocess.run([str(BIN / "piezoctl"), "run", EXP, "--transport", spec, "--out",
                            str(tmp_path / "refused"), "--quiet", "--duration", "0.5"],
                           capture_output=True, text=True, timeout=300)
        assert r.returncode == 3 and "BUSY" in r.stderr and "Traceback" not in r.stderr, \
            r.stdout + r.stderr
        assert not (tmp_path / "refused").exists()  # no log, no plot, no folder
        holder.close()
    finally:
        err = _stop(p)
    assert "rejected_clients=2" in err, err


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
            # its session ends at the 1 s client timeout: the server says so on the pty
            assert _pty_link_lost(idle) >= 1000
            _paper_run(f"serial:{path}", tmp_path / "run", sim_metrics)
            # the idle holder still holds the pty after the host left: the run's session
            # ends by silence, not by hang-up, and the holder reads why
            assert _pty_link_lost(idle) >= 1000
        finally:
            os.close(idle)
    finally:
        err = _stop(p)
    # exactly the two sessions dropped for silence that the holder was told of (it waited
    # for each Fault, not for a time: the count does not depend on when the stop came)
    stats = dict(kv.split("=", 1) for kv in err.split() if "=" in kv)
    assert stats.get("idle_drops") == "2", err


def _pty_link_lost(fd: int) -> int:
    """Read the pty as a silent holder until the server's ``Fault LINK_LOST`` (its session
    was dropped for silence; at most TIMEOUT s); the Fault's detail, the ms of silence.
    Other frames (replies a client left unread) are skipped."""
    dec = FrameDecoder(PROTO)
    deadline = time.monotonic() + TIMEOUT
    while time.monotonic() < deadline:
        r, _, _ = select.select([fd], [], [], 0.1)
        if not r:
            continue
        for frame in dec.feed(os.read(fd, 4096)):
            msg, fields = decode_message(frame, PROTO)
            if msg.name == "Fault" and fields["code"] == ERR["LINK_LOST"]:
                return int(fields["detail"])
    pytest.fail(f"no Fault LINK_LOST on the pty within {TIMEOUT} s")
