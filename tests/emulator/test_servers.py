"""Wire servers (pty, TCP, slcan over pty with python-can's real slcan interface) and
the ``piezoctl-emulator`` CLI. Every wait has a timeout: a hung server fails a test."""

from __future__ import annotations

import contextlib
import os
import random
import re
import select
import signal
import socket
import struct
import subprocess
import sys
import threading
import time

import pytest
from piezoctl_core.experiment import Experiment
from piezoctl_core.protocol import (
    CanAssembler,
    CanCodec,
    FrameDecoder,
    decode_message,
    encode_message,
    load_protocol,
)
from piezoctl_emulator.bench import EmulatedBench
from piezoctl_emulator.devices import DeviceConfig
from piezoctl_emulator.servers import SerialServer, SlcanServer

from tests.emulator.wire import frames_until_eof

serial = pytest.importorskip("serial")

PROTO = load_protocol()
BIT = {b.name: b.value for b in PROTO.status_bits}
HB = {"uptime": 0, "protocol_version": PROTO.version, "state": 0}
TIMEOUT = 5.0


@pytest.fixture(scope="module")
def exp() -> Experiment:
    return Experiment.load("paper_step_disturbance")


@contextlib.contextmanager
def running(server):
    """Serve in a thread; always stop it and check that it ends."""
    th = threading.Thread(target=server.serve_forever, daemon=True)
    th.start()
    try:
        yield server
    finally:
        server.stop()
        th.join(TIMEOUT)
        assert not th.is_alive(), "server did not stop"


def f32(x: float) -> float:
    return struct.unpack("<f", struct.pack("<f", x))[0]


class Reader:
    """Frames from a byte source with a deadline."""

    def __init__(self, read):
        self.read = read
        self.dec = FrameDecoder(PROTO)
        self.queue: list = []

    def next(self, name: str | None = None, timeout: float = TIMEOUT):
        deadline = time.monotonic() + timeout
        while True:
            while self.queue:
                m, fields, seq = self.queue.pop(0)
                if name is None or m == name:
                    return m, fields, seq
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError(f"no {name or 'frame'} within {timeout} s")
            for fr in self.dec.feed(self.read(left)):
                m, fields = decode_message(fr, PROTO)
                self.queue.append((m.name, fields, fr.seq))


def serial_client(path: str):
    port = serial.Serial(path, 921600, timeout=0.05)

    def read(left):
        port.timeout = min(left, 0.05)
        b = port.read(1)
        return b + port.read(port.in_waiting) if b else b""

    return port, Reader(read)


@contextlib.contextmanager
def pty_session(server):
    """Serve ``server`` (a pty) in a thread and open its port: yields ``(port, reader)``;
    the port is closed, then the server stopped."""
    with running(server):
        port, rd = serial_client(server.path)
        try:
            yield port, rd
        finally:
            port.close()


def command(k: int, v: float) -> bytes:
    return encode_message("VoltageCommand", {"voltage": v}, k, PROTO)


def corrupted_stream(rng: random.Random) -> bytes:
    good = command(0, 1.0)
    bad_crc = bytearray(good)
    bad_crc[3] ^= 0x40
    return b"".join([
        bytes(rng.randrange(1, 256) for _ in range(37)) + b"\x00",  # random garbage
        bytes(bad_crc),                                          # CRC mismatch
        good[:5] + b"\x00",                                      # truncated frame
        b"\x55" * 300 + b"\x00",                                 # overlong
        b"\x00\x00\x00",                                         # idle fill
        encode_message("Heartbeat", HB, 1, PROTO)[:-1] + b"\x01\x00",  # trailing junk
    ])


# ----------------------------------------------------------------------- serial pty
def test_pty_lockstep_matches_inprocess_bench(exp):
    server = SerialServer(EmulatedBench(exp, DeviceConfig.realistic(seed=2)), "pty",
                          exit_after_idle=30)
    ref = EmulatedBench(exp, DeviceConfig.realistic(seed=2))
    with pty_session(server) as (port, rd):
        port.write(encode_message("Heartbeat", HB, 1, PROTO))
        assert rd.next("Heartbeat")[1]["protocol_version"] == PROTO.version
        m, fields, seq = rd.next("Measurement")
        assert seq == 0
        for k in range(200):
            v = 50.0 if k % 40 < 20 else -30.0
            port.write(command(k, v))
            _, fields, seq = rd.next("Measurement")
            (want,) = ref.handle("VoltageCommand", {"voltage": f32(v)}, k, 0.0)
            assert seq == k + 1 == want[2]
            assert fields == {n: (f32(x) if n != "status" else x)
                              for n, x in want[1].items()}
    assert server.bench.k == 200 and server.decoder.counters.dropped == 0


def test_pty_garbage_is_counted_dropped_and_serving_continues(exp):
    server = SerialServer(EmulatedBench(exp), "pty", exit_after_idle=30)
    rng = random.Random(1)
    with pty_session(server) as (port, rd):
        for k in range(3):
            port.write(corrupted_stream(rng))
            port.write(command(k, 10.0))
            _, fields, seq = rd.next("Measurement")
            assert seq == k + 1 and fields["amp_voltage"] == 10.0
            assert fields["status"] & BIT["STATUS_LINK_ERR"]
        port.write(command(3, 10.0))
        assert rd.next("Measurement")[1]["status"] == 0  # reported once, then cleared
    c = server.decoder.counters
    assert c.garbage >= 3 and c.bad_crc >= 3 and c.overlong == 3 and c.frames_ok >= 4
    assert server.bench.k == 4


def test_pty_reply_latency(exp):
    server = SerialServer(EmulatedBench(exp), "pty", latency=0.03, exit_after_idle=30)
    with pty_session(server) as (port, rd):
        t0 = time.monotonic()
        port.write(command(0, 1.0))
        rd.next("Measurement")
        assert time.monotonic() - t0 >= 0.029


def test_baud_pacing(exp):
    # 26-byte Measurement at 2600 baud = 0.1 s on the wire
    server = SerialServer(EmulatedBench(exp), "pty", baud=2600, exit_after_idle=30)
    with pty_session(server) as (port, rd):
        t0 = time.monotonic()
        for k in range(3):
            port.write(command(k, 1.0))
        for k in range(3):
            assert rd.next("Measurement")[2] == k + 1
        assert time.monotonic() - t0 >= 0.29


def test_pty_unread_output_does_not_block(exp):
    server = SerialServer(EmulatedBench(exp, clock="realtime"), "pty", exit_after_idle=30)
    with pty_session(server) as (port, rd):
        port.write(encode_message("Heartbeat", HB, 1, PROTO))
        time.sleep(1.0)  # 10 kHz of Measurements nobody reads: the TX buffer overflows
        port.reset_input_buffer()
        # the server still serves; replies queued while the buffer was full are
        # dropped, so ask until the answer comes through
        deadline = time.monotonic() + 10.0
        while True:
            assert time.monotonic() < deadline, "no ParamValue"
            port.write(encode_message("ParamGet", {"target": 1, "param": 3}, 9, PROTO))
            try:
                _, fields, seq = rd.next("ParamValue", timeout=0.3)
                break
            except TimeoutError:
                continue
        assert seq == 9 and fields["value"] == exp.rate_hz
        # read while the session is open: when the client leaves, the bench resets to 0
        served = server.bench.counters["measurements"]
    assert server.stats["tx_overflow"] > 0 and served > server.stats["tx_overflow"]


# ----------------------------------------------------------------------- serial tcp
def _tcp_reader(s: socket.socket) -> Reader:
    def read(left):
        r, _, _ = select.select([s], [], [], min(left, 0.05))
        return s.recv(4096) if r else b""

    return Reader(read)


def _fault_then_eof(sock: socket.socket) -> list[tuple[str, dict]]:
    """Everything a refused/dropped connection receives until EOF, decoded."""
    return frames_until_eof(sock, TIMEOUT)


def test_tcp_garbage_second_client_refused_and_server_outlives_client(exp):
    server = SerialServer(EmulatedBench(exp), "tcp", 0, exit_after_idle=30)
    assert server.port > 0
    err = {e.name: e.code for e in PROTO.errors}
    with running(server):
        s = socket.create_connection(("127.0.0.1", server.port), timeout=TIMEOUT)
        rd = _tcp_reader(s)
        s.sendall(command(0, 5.0))
        assert rd.next("Measurement")[2] == 1
        other = socket.create_connection(("127.0.0.1", server.port), timeout=TIMEOUT)
        other.sendall(command(0, 1.0))  # must not reach the bench
        got = _fault_then_eof(other)    # one Fault BUSY, then closed
        assert [(n, f["code"]) for n, f in got] == [("Fault", err["BUSY"])]
        other.close()
        s.sendall(corrupted_stream(random.Random(2)) + command(1, 5.0))
        _, fields, seq = rd.next("Measurement")
        assert seq == 2 and fields["status"] & BIT["STATUS_LINK_ERR"]
        s.sendall(command(2, 5.0)[:6])  # leaves mid-frame
        s.close()
        # the server keeps listening; the next client starts from a reset bench
        s = socket.create_connection(("127.0.0.1", server.port), timeout=TIMEOUT)
        rd = _tcp_reader(s)
        s.sendall(command(0, 5.0))
        _, fields, seq = rd.next("Measurement")
        assert seq == 1 and fields["status"] == 0 and fields["amp_voltage"] == 5.0
        s.close()
    assert server.stats["rejected_clients"] == 1 and server.decoder.counters.dropped >= 4
    assert server.stats["sessions"] == 2 and server.bench.counters["commands"] == 3


def test_tcp_bench_is_claimed_by_a_valid_frame_not_by_a_connect(exp):
    """Issue 18.8: connections that have sent no valid frame (one silent, one garbage only)
    hold nothing. A later client's first frame claims the bench (garbage before it on the
    same connection is not the bench's input: no LINK_ERR); the waiting ones get BUSY and
    are closed; with the bench free again, a candidate without a valid frame gets LINK_LOST
    after the client timeout. On 6cf3520 the silent connection held the bench: the client
    got BUSY."""
    server = SerialServer(EmulatedBench(exp), "tcp", 0, exit_after_idle=30, client_timeout=2.0)
    err = {e.name: e.code for e in PROTO.errors}
    addr = ("127.0.0.1", server.port)
    with running(server):
        silent = socket.create_connection(addr, timeout=TIMEOUT)
        noisy = socket.create_connection(addr, timeout=TIMEOUT)
        noisy.sendall(corrupted_stream(random.Random(3)))  # garbage: claims nothing
        s = socket.create_connection(addr, timeout=TIMEOUT)
        rd = _tcp_reader(s)
        s.sendall(b"\x17\x42garbage\x00" + command(0, 5.0))
        _, fields, seq = rd.next("Measurement")
        assert (seq, fields["status"], fields["amp_voltage"]) == (1, 0, 5.0)
        for other in (silent, noisy):  # refused once the bench was claimed
            assert [(n, f["code"]) for n, f in _fault_then_eof(other)] == \
                [("Fault", err["BUSY"])]
            other.close()
        s.sendall(command(1, 4.0))
        assert rd.next("Measurement")[2] == 2  # the holder is unaffected
        s.close()
        late = socket.create_connection(addr, timeout=TIMEOUT)  # the bench is free: waits
        got = _fault_then_eof(late)  # no valid frame within the 2 s client timeout
        assert [(n, f["code"]) for n, f in got] == [("Fault", err["LINK_LOST"])]
        late.close()
    assert server.stats["sessions"] == 1 and server.stats["rejected_clients"] == 2
    assert server.stats["unclaimed_drops"] == 1 and server.bench.counters["commands"] == 2
    assert server.bench.counters["link_errors"] == 0


def test_exit_after_idle_waits_for_the_first_client(exp):
    server = SerialServer(EmulatedBench(exp), "pty", exit_after_idle=0.3)
    with running(server):
        time.sleep(1.0)  # far beyond 0.3 s with no client: still serving
        assert not server.exit_reason
        fd = os.open(server.path, os.O_RDWR | os.O_NOCTTY)
        os.write(fd, command(0, 1.0))
        deadline = time.monotonic() + TIMEOUT
        while server.bench.k == 0 and time.monotonic() < deadline:
            time.sleep(0.01)
        os.close(fd)  # the client leaves: the idle exit counts from here
        t_left = time.monotonic()
        while not server.exit_reason and time.monotonic() < deadline:
            time.sleep(0.02)
    assert server.exit_reason == "idle" and time.monotonic() - t_left >= 0.3
    assert server.stats["sessions"] == 1


# ----------------------------------------------------------------------- slcan
def test_slcan_with_python_can(exp):
    can = pytest.importorskip("can")
    server = SlcanServer(EmulatedBench(exp, DeviceConfig.ideal(), seq_bits=8),
                         exit_after_idle=30)
    ref = EmulatedBench(exp, seq_bits=8)
    codec = CanCodec()
    asm = CanAssembler(codec)
    with running(server):
        bus = can.Bus(interface="slcan", channel=server.path, bitrate=1_000_000,
                      sleep_after_open=0)
        try:
            assert bus.get_version(timeout=TIMEOUT) == (10, 10)
            assert bus.get_serial_number(timeout=TIMEOUT) == "PZ01"
            assert server.is_open and server.bitrate == 1_000_000

            def receive(name):
                deadline = time.monotonic() + TIMEOUT
                frames = []
                while time.monotonic() < deadline:
                    msg = bus.recv(timeout=0.1)
                    if msg is None:
                        continue
                    frames.append(msg)
                    done = asm.feed(msg.arbitration_id, bytes(msg.data))
                    if done is not None and done[0] == name:
                        return done, frames
                raise TimeoutError(name)

            for k in range(300):  # crosses the 8-bit seq wrap
                v = 70.0 if k % 50 < 25 else -20.0
                for fr in codec.encode("VoltageCommand", {"voltage": v}, k, "host"):
                    bus.send(fr.to_python_can())
                (name, node, seq, fields), frames = receive("Measurement")
                assert [f.arbitration_id for f in frames[-2:]] == [0x032, 0x042]
                (want,) = ref.handle("VoltageCommand", {"voltage": v}, k % 256, 0.0)
                assert node == 2 and seq == (k + 1) % 256 == want[2]
                for n, x in want[1].items():
                    sig = PROTO.message("Measurement").field(n).can
                    assert fields[n] == pytest.approx(sig.saturate(x), abs=sig.scale * 1e-3)
            # garbage on the adapter's serial line: answered with BEL, serving continues
            bus.serialPortOrig.write(b"t12\rXYZ\rt0209ZZ\r" + b"q" * 200 + b"\rd0201AA\r")
            for fr in codec.encode("Heartbeat", HB, 5, "host"):
                bus.send(fr.to_python_can())
            (name, node, seq, fields), _ = receive("Heartbeat")
            assert node == 1 and fields["protocol_version"] == PROTO.version
            (name, node, seq, fields), _ = receive("Measurement")
            assert seq == 300 % 256
            # every line sent is answered, so counted: the session's figures, read now
            assert server.stats["cmd_errors"] == 5 and server.stats["messages_rx"] == 301
            assert server.bench.k == 300 and server.is_open
        finally:
            bus.shutdown()
        # the adapter's close ("C") and the port's hang-up reach the server thread after
        # shutdown() returns: wait until it has seen the client leave (stopping it at once
        # raced them: is_open stayed True on a loaded machine). The session ends: the
        # adapter is closed and the bench reset for the next client.
        deadline = time.monotonic() + TIMEOUT
        while server.in_session and time.monotonic() < deadline:
            time.sleep(0.01)
        assert not server.in_session, "the server did not see python-can close the port"
    assert not server.is_open and server.bench.k == 0
    assert server.stats["sessions"] == 1 and server.stats["idle_drops"] == 0


def test_slcan_protocol_details(exp):
    server = SlcanServer(EmulatedBench(exp, seq_bits=8), exit_after_idle=30)
    with running(server):
        fd = os.open(server.path, os.O_RDWR | os.O_NOCTTY)
        try:
            def talk(cmd: bytes, n_cr: int = 1) -> bytes:
                os.write(fd, cmd)
                out = b""
                deadline = time.monotonic() + TIMEOUT
                while out.count(b"\r") + out.count(b"\a") < n_cr:
                    r, _, _ = select.select([fd], [], [], max(0.0, deadline - time.monotonic()))
                    if not r:
                        raise TimeoutError(repr(out))
                    out += os.read(fd, 4096)
                return out

            assert talk(b"t0204000000\r") == b"\a"     # channel closed
            assert talk(b"S8\r") == b"\r"
            assert talk(b"S\r") == b"\a"
            assert talk(b"O\r") == b"\r"
            assert talk(b"O\r") == b"\r"              # idempotent (python-can sends it twice)
            assert talk(b"L\r") == b"\a"              # already open in the other mode
            assert talk(b"S6\r") == b"\a"             # bitrate only while closed
            assert talk(b"F\r") == b"F00\r"
            assert talk(b"Z1\r") == b"\r"
            frames = CanCodec().encode("VoltageCommand", {"voltage": 1.5}, 0, "host")
            cmd = f"t{frames[0].arbitration_id:03X}{len(frames[0].data)}" \
                  f"{frames[0].data.hex().upper()}\r".encode()
            out = talk(cmd, 3)
            lines = out.split(b"\r")
            assert lines[0] == b"z"
            assert re.fullmatch(rb"t0327[0-9A-F]{14}[0-9A-F]{4}", lines[1])  # timestamped
            assert re.fullmatch(rb"t0428[0-9A-F]{16}[0-9A-F]{4}", lines[2])
            assert talk(b"T123456781AA\r") == b"Z\r"  # extended: acked, not ours
            assert talk(b"C\r") == b"\r"
        finally:
            os.close(fd)
    assert server.stats["ignored_frames"] == 1 and server.bench.k == 1


# ----------------------------------------------------------------------- CLI
def _cli(*args: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "piezoctl_emulator.cli", *args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _line(p: subprocess.Popen) -> str:
    r, _, _ = select.select([p.stdout], [], [], 20.0)
    if not r:
        p.kill()
        p.communicate(timeout=TIMEOUT)
        pytest.fail("no listening line within 20 s")
    return p.stdout.readline().strip()


POLICY = (r" policy: one client at a time; a silent client is dropped after 30 s; each "
          r"session starts from a reset bench; exit {}")


def test_cli_pty_line_and_idle_exit():
    p = _cli("paper_step_disturbance", "--serial", "pty", "--exit-after-idle", "0.5")
    try:
        line = _line(p)
        assert re.fullmatch(r"PIEZOCTL-EMULATOR serial pty /dev/\S+" + POLICY.format(
            r"0\.5 s after the last client left \(never before the first\)"), line), line
        port, rd = serial_client(line.split()[3])
        port.write(command(0, 3.0))
        assert rd.next("Measurement")[2] == 1
        port.close()
        _, err = p.communicate(timeout=20)
    finally:
        p.kill()
    assert p.returncode == 0
    assert "exit=idle" in err and "bench_commands=1" in err


def test_cli_tcp_serves_client_after_client():
    p = _cli("paper_step_disturbance", "--serial", "tcp:0", "--bench", "realistic")
    try:
        line = _line(p)
        m = re.fullmatch(r"PIEZOCTL-EMULATOR serial tcp 127\.0\.0\.1 (\d+)" + POLICY.format(
            r"never \(stop with Ctrl-C / SIGTERM\)"), line)
        assert m, line
        for _ in range(2):
            s = socket.create_connection(("127.0.0.1", int(m.group(1))), timeout=TIMEOUT)
            s.sendall(command(0, 3.0))
            s.settimeout(TIMEOUT)
            assert s.recv(4096)
            s.close()
        time.sleep(0.3)
        assert p.poll() is None  # still serving
        p.send_signal(signal.SIGTERM)
        _, err = p.communicate(timeout=20)
    finally:
        p.kill()
    assert p.returncode == 143 and "exit=stopped" in err and "sessions=2" in err  # SIGTERM
    assert "bench_commands=2" in err


def test_cli_slcan_line_and_sigterm(tmp_path):
    bench = tmp_path / "bench.toml"
    bench.write_text('[bench]\npreset = "realistic"\nsensor_noise_m = 0.0\n')
    p = _cli("paper_step_disturbance", "--can", "slcan-pty", "--bench", str(bench),
             "--exit-after-idle", "60")
    try:
        line = _line(p)
        assert re.fullmatch(r"PIEZOCTL-EMULATOR can slcan /dev/\S+ policy: .*", line), line
        p.send_signal(signal.SIGTERM)
        _, err = p.communicate(timeout=20)
    finally:
        p.kill()
    assert p.returncode == 143 and "exit=stopped" in err  # 128 + SIGTERM, as piezoctl's table


@pytest.mark.parametrize(("sig", "code"), [(signal.SIGINT, 130), (signal.SIGTERM, 143),
                                           (signal.SIGHUP, 129)])
def test_cli_signal_exit_codes_are_the_readme_table(sig, code):
    """Ctrl-C, SIGTERM and SIGHUP stop the emulator cleanly (summary line, no traceback)
    with the codes of the README's table (130, 143, 129; it returned 0 for the first two
    and died of SIGHUP), also when started with SIGINT ignored, as a background job is."""
    p = subprocess.Popen(["sh", "-c", 'trap "" INT; exec "$@"', "sh", sys.executable, "-m",
                          "piezoctl_emulator.cli", "paper_step_disturbance", "--serial", "pty"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert _line(p).startswith("PIEZOCTL-EMULATOR serial pty ")
        p.send_signal(sig)
        _, err = p.communicate(timeout=20)
    finally:
        p.kill()
    assert p.returncode == code, err
    assert "exit=stopped" in err and "Traceback" not in err


def test_cli_errors(tmp_path):
    bad = tmp_path / "bench.toml"
    bad.write_text("[bench]\nsensor_nois_m = 1.0\n")
    for args, needle in (
        (["paper_step_disturbance", "--serial", "pty", "--bench", str(bad)],
         "bench.sensor_nois_m"),
        (["paper_step_disturbance", "--serial", "udp:3"], "--serial"),
        (["no_such_experiment", "--serial", "pty"], "no_such_experiment"),
        (["paper_step_disturbance", "--serial", "pty", "--watchdog-ms", "0"], "watchdog_ms"),
    ):
        r = subprocess.run([sys.executable, "-m", "piezoctl_emulator.cli", *args],
                           capture_output=True, text=True, timeout=30)
        assert r.returncode == 2, (args, r.stderr)
        assert needle in r.stderr and r.stdout == ""
    r = subprocess.run([sys.executable, "-m", "piezoctl_emulator.cli", "--help"],
                       capture_output=True, text=True, timeout=30)
    assert r.returncode == 0 and "PIEZOCTL-EMULATOR serial pty PATH" in r.stdout


def test_slcan_pacing_follows_the_bus_bit_rate(exp):
    """With pace=True the two Measurement frames (125 + 135 worst-case bits) leave at the
    adapter's bit rate: at 10 kbit/s (S0) each reply takes >= 26 ms on the bus."""
    can = pytest.importorskip("can")
    from piezoctl_core.protocol import can_classic_frame_bits

    server = SlcanServer(EmulatedBench(exp, DeviceConfig.ideal(), seq_bits=8),
                         exit_after_idle=30, pace=True)
    codec = CanCodec()
    bits = sum(can_classic_frame_bits(n) for n in (7, 8))
    with running(server):
        bus = can.Bus(interface="slcan", channel=server.path, bitrate=10_000, sleep_after_open=0)
        try:
            assert bus.get_version(timeout=TIMEOUT) is not None  # S0 and O were processed
            assert server.bitrate == 10_000
            t0 = time.monotonic()
            for k in range(3):
                for fr in codec.encode("VoltageCommand", {"voltage": 1.0}, k, "host"):
                    bus.send(fr.to_python_can())
            got = 0
            deadline = time.monotonic() + TIMEOUT
            while got < 6 and time.monotonic() < deadline:
                got += bus.recv(timeout=0.2) is not None
            assert got == 6
            assert time.monotonic() - t0 >= 3 * bits / 10_000 * 0.99
        finally:
            bus.shutdown()
