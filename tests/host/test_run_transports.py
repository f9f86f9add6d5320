"""`piezoctl run` through the emulator process: serial (pty) and CAN (slcan on a pty) in
lockstep against the in-process `sim`, safety (watchdog, link loss, sensor faults,
kill -9), malformed frames, and the link-capacity check. The host code is the real code;
only the far end of the wire is emulated."""

from __future__ import annotations

import os
import pty
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from piezoctl.cli import main
from piezoctl.engines.runner import EXIT_LINK, EXIT_OK, EXIT_SENSOR, run_experiment
from piezoctl.engines.sim import simulate
from piezoctl.link.transport import CanTransport, InprocTransport, SerialTransport
from piezoctl.logs.recorder import read_log
from piezoctl_core.experiment import Experiment, Reference
from piezoctl_core.protocol import encode_message

from tests.host.links import served

BIN = Path(sys.executable).parent
EXP = "config/experiments/paper_step_disturbance.toml"


@contextmanager
def emulator(*args: str, exp: str = EXP, idle: float = 10.0) -> Iterator[tuple[subprocess.Popen, list[str]]]:
    """Start `piezoctl-emulator`, yield (process, its listening line split)."""
    proc = subprocess.Popen([str(BIN / "piezoctl-emulator"), exp, *args, "--exit-after-idle",
                             str(idle)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        line = proc.stdout.readline().split()
        assert line[:1] == ["PIEZOCTL-EMULATOR"], (line, proc.stderr.read())
        yield proc, line
    finally:
        if proc.poll() is None:
            proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()


def l1_gains(exp: Experiment) -> list[float]:
    """l1 norms of the closed loop's impulse responses from each measurement channel
    (tip, Q, dQ/dt) to the tip, measured on the real loop (observer + C controller +
    plant) with `sim`'s perturbation hook, at the 10 um operating point."""
    base = replace(exp, duration=4.0, disturbance={"kind": "none"},
                   reference=Reference("step", 1e-5, 0.0))
    y0 = simulate(base).log["y"]
    k0, gains = 10_000, []
    for ch, d in enumerate((1e-9, 1e-10, 1e-6)):
        def pert(k: int, ch=ch, d=d) -> tuple[float, float, float]:
            v = [0.0, 0.0, 0.0]
            if k == k0:
                v[ch] = d
            return tuple(v)

        gains.append(float(np.sum(np.abs(simulate(base, perturb=pert).log["y"] - y0))) / d)
    return gains


@pytest.fixture(scope="module")
def quantisation_bound(paper_exp):
    """Worst-case |Δy| when every measurement carries an error of at most half an LSB per
    sample: sum over channels of l1 gain x half LSB (exact for the linearized loop)."""
    gains = l1_gains(paper_exp)
    return lambda half_lsb: sum(g * h for g, h in zip(gains, half_lsb, strict=True))


@pytest.fixture(scope="module")
def paper_exp() -> Experiment:
    return replace(Experiment.load("paper_step_disturbance"), observer="paper_kalman")


@pytest.fixture(scope="module")
def sim_log(paper_exp):
    return simulate(paper_exp).log


def compare(sim_log, run_dir: Path) -> tuple[float, float]:
    log = read_log(run_dir / "log.csv")
    assert len(log["t"]) == len(sim_log["t"])
    return (float(np.max(np.abs(log["y"] - sim_log["y"]))),
            float(np.max(np.abs(log["u"] - sim_log["u"]))))


def test_serial_pty_lockstep_matches_sim(tmp_path, paper_exp, sim_log, quantisation_bound):
    """Serial carries float32: half an ulp of |tip| <= 11 um, |Q| <= 3 uC, |I| <= 0.1 mA.
    Voltage commands are float32 too (half ulp ~5e-7 V): a factor 2 covers them."""
    ulp = 2.0**-24
    bound = 2 * quantisation_bound((ulp * 1.1e-5, ulp * 3e-6, ulp * 1e-4))
    with emulator("--serial", "pty", "--watchdog-ms", "1000") as (_, line):
        res = run_experiment(paper_exp, SerialTransport(line[3]), tmp_path, "paper_kalman",
                             progress=False)
    assert res.exit_code == EXIT_OK, res.reason
    dy, du = compare(sim_log, tmp_path)
    assert dy <= bound, (dy, bound)
    assert bound < 1e-9  # i.e. a sub-nm agreement
    assert res.metrics["frames_dropped"] == 0


def test_can_slcan_lockstep_matches_sim(tmp_path, paper_exp, sim_log, quantisation_bound):
    """CAN carries scaled integers (DBC): 1 nm tip, 0.1 nC charge, 1 uA current. The bound
    is the l1 bound of that quantisation; 20 % is left for the loop's nonlinearity and the
    0.1 mV voltage resolution."""
    bound = 1.2 * quantisation_bound((0.5e-9, 0.05e-9, 0.5e-6))
    with emulator("--can", "slcan-pty", "--watchdog-ms", "1000") as (_, line):
        res = run_experiment(paper_exp, CanTransport("slcan", line[3]), tmp_path,
                             "paper_kalman", progress=False)
    assert res.exit_code == EXIT_OK, res.reason
    dy, du = compare(sim_log, tmp_path)
    assert dy <= bound, (dy, bound)
    assert 1e-9 < bound < 2e-7  # dominated by the 1 uA current LSB (l1 gain 0.11 m/A)
    # tracking survives the quantisation: steady state within a few LSB before and after
    log = read_log(tmp_path / "log.csv")
    for t0, t1 in ((2.3, 2.5), (4.5, 5.0)):
        sel = (log["t"] >= t0) & (log["t"] < t1)
        assert np.max(np.abs(log["r"][sel] - log["y"][sel])) < 1e-8


def test_dead_peer_drops_amplifier_to_zero_and_recovers():
    """Lockstep: the only wall-clock check is the dead-peer timeout (here 0.2 s)."""
    with emulator("--serial", "pty", "--link-timeout", "0.2") as (_, line):
        tr = SerialTransport(line[3])
        tr.request_sample()
        assert tr.read_measurement(2.0).seq == 0
        for k in range(5):
            tr.write_command(k, 50.0)
            m = tr.read_measurement(2.0)
        assert m.amp_voltage == pytest.approx(50.0)
        time.sleep(0.6)  # commands stop for 3 link timeouts
        tr.request_sample()
        m = tr.read_measurement(2.0)
        # in lockstep the bench has not advanced, so amp_voltage still reports the last
        # period; the trip shows in the status word and as a Fault frame
        assert m.status & 0x1000
        assert [f.name for f in tr.faults] == ["LINK_LOST"]
        tr.write_command(m.seq, 10.0)  # the next valid command resumes output
        m = tr.read_measurement(2.0)
        assert m.amp_voltage == pytest.approx(10.0) and not m.status & 0x1000
        tr.close()


def _wait_for_rows(log: Path, rows: int, timeout: float = 30.0) -> None:
    """Block until the host's log has `rows` data rows (the loop is really running)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if log.exists() and log.read_bytes().count(b"\n") > rows:
            return
        time.sleep(0.05)
    raise AssertionError(f"{log} did not reach {rows} rows in {timeout} s")


LOOPS = ("c", "python")


def _host(out: Path, line: list[str], loop: str = "auto") -> subprocess.Popen:
    return subprocess.Popen([str(BIN / "piezoctl"), "run", EXP, "--transport",
                             f"serial:{line[3]}", "--out", str(out), "--quiet",
                             "--loop", loop],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


@contextmanager
def host_running(out: Path, loop: str, rows: int) -> Iterator[tuple[subprocess.Popen, subprocess.Popen]]:
    """The emulator (serial pty, 1 s watchdog) and `piezoctl run` through it into `out`;
    yields (emulator, host) once the host's log has `rows` rows."""
    with emulator("--serial", "pty", "--watchdog-ms", "1000") as (proc, line):
        host = _host(out, line, loop)
        _wait_for_rows(out / "log.csv", rows)
        yield proc, host


@pytest.mark.parametrize("loop", LOOPS)
def test_link_loss_stops_with_exit_code_and_keeps_the_log(tmp_path, loop):
    out = tmp_path / "run"
    with host_running(out, loop, 200) as (proc, host):
        proc.kill()  # the far end dies mid-run
        t0 = time.monotonic()
        stdout, _ = host.communicate(timeout=30)
    assert host.returncode == EXIT_LINK, stdout
    assert time.monotonic() - t0 < 10  # a timeout, not a hang
    assert len(read_log(out / "log.csv")["t"]) > 200
    assert "link" in (out / "run.log").read_text()


@pytest.mark.parametrize("loop", LOOPS)
def test_kill_9_leaves_a_readable_log(tmp_path, loop):
    out = tmp_path / "run"
    with host_running(out, loop, 600) as (_, host):
        os.kill(host.pid, signal.SIGKILL)
        host.wait(timeout=10)
    log = read_log(out / "log.csv")  # tolerates a torn last line
    assert len(log["t"]) > 500
    np.testing.assert_allclose(np.diff(log["t"]), 1e-4, rtol=1e-6)  # nothing lost in between


class _Wrapped:
    """An emulated bench with some behaviour changed; everything else is the bench's."""

    def __init__(self, bench) -> None:
        self.bench = bench

    def __getattr__(self, name):
        return getattr(self.bench, name)


@contextmanager
def bench_link(bench, loop: str) -> Iterator:
    """The transport a loop reaches `bench` through: in process for the Python loop (no
    wire), a pty served from a thread of this process for the C loop (it needs an fd)."""
    if loop == "python":
        yield InprocTransport(bench)
        return
    with served(bench) as tr:
        yield tr


class _NanAt(_Wrapped):
    """An emulated bench whose displacement sensor returns NaN from sample `k_bad` on."""

    def __init__(self, bench, k_bad: int) -> None:
        super().__init__(bench)
        self.k_bad = k_bad

    def handle(self, msg, fields, seq, now):
        out = []
        for name, f, s in self.bench.handle(msg, fields, seq, now):
            if name == "Measurement" and s >= self.k_bad:
                f = {**f, "tip_displacement": float("nan")}
            out.append((name, f, s))
        return out

    def tick(self, now):
        return self.bench.tick(now)


@pytest.mark.parametrize("loop", LOOPS)
def test_nan_sensor_stops_and_ramps_to_zero(tmp_path, paper_exp, loop):
    from piezoctl_emulator.bench import EmulatedBench
    from piezoctl_emulator.devices import DeviceConfig

    bench = EmulatedBench(paper_exp, DeviceConfig.ideal(), clock="lockstep", watchdog_ms=1000)
    with bench_link(_NanAt(bench, 3000), loop) as tr:
        res = run_experiment(paper_exp, tr, tmp_path, "paper_kalman", progress=False,
                             loop=loop)
    assert res.metrics["loop"] == loop
    assert res.exit_code == EXIT_SENSOR and "tip_displacement = nan" in res.reason
    assert res.steps == 3000  # every good sample was recorded
    assert bench.amplifier.output == 0.0  # the ramp ended at 0 V


def test_host_drops_malformed_frames_and_keeps_reading():
    master, slave = pty.openpty()
    tr = SerialTransport(os.ttyname(slave))
    good = encode_message("Measurement", {"tip_displacement": 1e-6, "charge": 1e-7,
                                          "current": 0.0, "amp_voltage": 1.0, "status": 0}, 7)
    bad_crc = bytearray(good)
    bad_crc[3] ^= 0x55
    os.write(master, b"\x00garbage\x00" + bytes(bad_crc) + good[:5] + b"\x00" + good)
    m = tr.read_measurement(2.0)
    assert m is not None and m.seq == 7 and m.tip == pytest.approx(1e-6)
    assert tr.counters.dropped >= 3
    assert tr.read_measurement(0.05) is None  # nothing else, and no hang
    tr.close()
    os.close(master)
    os.close(slave)


def test_rate_the_link_cannot_carry_is_refused(capsys):
    code = main(["run", EXP, "--transport", "can:slcan:/dev/null", "--clock", "realtime",
                 "--quiet", "--out", "/tmp/piezoctl-refused"])
    err = capsys.readouterr().err
    assert code == 2
    assert "10000 Hz does not fit" in err and "max rate 2817 Hz" in err


def test_device_layer_over_the_wire():
    """Amplifier parameters through ParamGet/ParamSet against the emulator process."""
    from piezoctl.link.devices import Bench, DeviceError

    with emulator("--serial", "pty", "--watchdog-ms", "20") as (_, line):
        bench = Bench(SerialTransport(line[3]))
        amp = bench.amplifier
        assert amp.watchdog_ms == pytest.approx(20.0)
        amp.watchdog_ms = 250
        assert amp.watchdog_ms == pytest.approx(250.0)
        amp.voltage_limit = 40.0
        with pytest.raises(DeviceError, match="BAD_PARAM"):
            amp.voltage_limit = 100.0  # never above the 80 V rails
        bench.transport.request_sample()
        m = bench.transport.read_measurement(2.0)
        amp.command(m.seq, 75.0)
        m = bench.transport.read_measurement(2.0)
        assert amp.monitor(m) == pytest.approx(40.0)  # the lowered limit applies
        assert bench.sensor.tip(m) == m.tip and bench.charge_amp.charge(m) == m.charge
        bench.transport.close()


def test_a_host_stall_changes_nothing_in_lockstep(tmp_path, paper_exp):
    """Lockstep counts bench time: a 50 ms host stall against a 5 ms watchdog is not a
    trip (it was one when the watchdog counted wall time)."""
    from piezoctl_emulator.bench import EmulatedBench
    from piezoctl_emulator.devices import DeviceConfig

    bench = EmulatedBench(paper_exp, DeviceConfig.ideal(), clock="lockstep", watchdog_ms=5)

    class Stall(InprocTransport):
        def write_command(self, seq, voltage):
            if seq == 2000:
                time.sleep(0.05)
            super().write_command(seq, voltage)

    res = run_experiment(paper_exp, Stall(bench), tmp_path, "paper_kalman", progress=False)
    assert res.exit_code == EXIT_OK, res.reason
    assert bench.counters["watchdog_trips"] == 0 and bench.counters["faults_tx"] == 0


class _CorruptAt(_Wrapped):
    """The link turns command `k_bad` into NaN on its way to the bench."""

    def __init__(self, bench, k_bad: int) -> None:
        super().__init__(bench)
        self.k_bad = k_bad

    def handle(self, msg, fields, seq, now):
        if msg == "VoltageCommand" and seq == self.k_bad:
            fields = {**fields, "voltage": float("nan")}
        return self.bench.handle(msg, fields, seq, now)


@pytest.mark.parametrize("loop", LOOPS)
def test_fault_frame_stops_the_run_through_either_loop(tmp_path, paper_exp, loop):
    """A Fault from the bench (BAD_PARAM: command 2000 arrived as NaN) ends the run with
    exit code 5 and a ramp to 0 V, through both loops."""
    from piezoctl.engines.runner import EXIT_DEVICE
    from piezoctl_emulator.bench import EmulatedBench
    from piezoctl_emulator.devices import DeviceConfig

    bench = EmulatedBench(paper_exp, DeviceConfig.ideal(), clock="lockstep")
    with bench_link(_CorruptAt(bench, 2000), loop) as tr:
        res = run_experiment(paper_exp, tr, tmp_path, "paper_kalman", progress=False,
                             loop=loop)
    assert res.exit_code == EXIT_DEVICE and "BAD_PARAM" in res.reason, res.reason
    # the Fault arrives with Measurement 2001, before it is used
    assert res.steps == 2001 and "at sample 2001" in res.reason and res.metrics["loop"] == loop
    assert bench.amplifier.output == 0.0


@pytest.mark.parametrize("loop", LOOPS)
def test_ctrl_c_ramps_and_exits_130(tmp_path, loop):
    out = tmp_path / "run"
    with host_running(out, loop, 200) as (_, host):
        host.send_signal(signal.SIGINT)
        stdout, _ = host.communicate(timeout=20)
    assert host.returncode == 130
    assert "interrupted" in stdout
    log = read_log(out / "log.csv")
    assert len(log["t"]) > 100
    assert "ramped to 0 V" in (out / "run.log").read_text()


def test_can_transport_from_python_can_config_puts_dbc_frames_on_the_bus(monkeypatch):
    """`--transport can` takes python-can's own configuration (here the environment);
    what it sends decodes with cantools and the project's DBC."""
    import can
    import cantools

    monkeypatch.setenv("CAN_INTERFACE", "virtual")
    monkeypatch.setenv("CAN_CHANNEL", "piezoctl-test")
    from piezoctl.link.transport import open_transport

    tr = open_transport("can")
    peer = can.Bus(interface="virtual", channel="piezoctl-test")
    try:
        tr.write_command(300, 12.3456)
        rx = peer.recv(timeout=2.0)
        db = cantools.database.load_file("config/can/piezoctl.dbc")
        msg = db.get_message_by_frame_id(rx.arbitration_id)
        fields = msg.decode(rx.data)
        assert rx.arbitration_id == (0x02 << 4) | 0  # VoltageCommand from the host node
        assert fields["voltage"] == pytest.approx(12.3456, abs=1e-4)
        assert fields["seq"] == 300 % 256
    finally:
        tr.close()
        peer.shutdown()


def test_second_host_on_a_pty_is_refused(tmp_path):
    """The first host holds the pty's lock: a second one exits 3 with one clear line."""
    with emulator("--serial", "pty") as (_, line):
        first = SerialTransport(line[3])
        try:
            r = subprocess.run([str(BIN / "piezoctl"), "run", EXP, "--transport",
                                f"serial:{line[3]}", "--out", str(tmp_path / "b"), "--quiet"],
                               capture_output=True, text=True, timeout=120)
            assert r.returncode == EXIT_LINK, r.stderr
            assert r.stderr.count("\n") == 1 and "in use by another host" in r.stderr
            assert "Traceback" not in r.stderr + r.stdout and "sequence gap" not in r.stdout
            first.request_sample()  # the first host is unaffected
            assert first.read_measurement(2.0).seq == 0
        finally:
            first.close()


def test_second_host_on_tcp_is_refused(tmp_path):
    with emulator("--serial", "tcp:0") as (_, line):
        first = SerialTransport(f"socket://127.0.0.1:{line[4]}")
        try:
            first.request_sample()
            assert first.read_measurement(5.0).seq == 0
            for loop in ("python", "c"):
                r = subprocess.run([str(BIN / "piezoctl"), "run", EXP, "--transport",
                                    f"serial:socket://127.0.0.1:{line[4]}", "--out",
                                    str(tmp_path / loop), "--quiet", "--loop", loop],
                                   capture_output=True, text=True, timeout=120)
                assert r.returncode == EXIT_LINK, r.stdout + r.stderr
                assert "Traceback" not in r.stderr + r.stdout
                # refused at connect (the bench check before sample 0): one line, nothing
                # written
                assert r.stderr.count("\n") == 1, r.stderr
                assert "refused this connection (BUSY: another client controls it)" in r.stderr
                assert not (tmp_path / loop).exists()
            first.write_command(0, 1.0)  # the first host is unaffected
            assert first.read_measurement(5.0).seq == 1
        finally:
            first.close()


def test_inproc_takes_the_emulator_bench_options(tmp_path):
    """The same --bench file stops both the emulator process and inproc the same way."""
    bench = tmp_path / "bench.toml"
    bench.write_text('[bench]\npreset = "ideal"\nsensor_range_m = 2e-6\n')
    outs = []
    with emulator("--serial", "pty", "--bench", str(bench)) as (_, line):
        for spec, extra in ((f"serial:{line[3]}", []), ("inproc", ["--bench", str(bench)])):
            r = subprocess.run([str(BIN / "piezoctl"), "run", EXP, "--transport", spec,
                                "--out", str(tmp_path / spec.replace("/", "_")), "--quiet",
                                *extra], capture_output=True, text=True, timeout=200)
            assert r.returncode == 5 and "SENSOR_RANGE" in r.stdout, r.stdout + r.stderr
            outs.append(r.stdout.split("samples")[0].split()[-1])
    assert outs[0] == outs[1]  # stopped at the same sample
    r = subprocess.run([str(BIN / "piezoctl"), "run", EXP, "--transport", "serial:/dev/null",
                        "--seed", "3", "--out", str(tmp_path / "x")],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "--transport inproc only" in r.stderr
    r = subprocess.run([str(BIN / "piezoctl"), "run", EXP, "--transport", "inproc",
                        "--bench", "realstic", "--out", str(tmp_path / "y")],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "--bench" in r.stderr and "Traceback" not in r.stderr
