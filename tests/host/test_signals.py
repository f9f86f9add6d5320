"""Every signal stops a command the way Ctrl-C does (issue 18.7): SIGTERM and SIGHUP on
`run` ramp the output to 0 V, write log, metrics and plot and exit 143 / 129; SIGINT
works also when the command was started with SIGINT ignored (a background job of a
non-interactive shell, `bash .ci/run &`); `sim`, `sweep`, `identify` and `report` stop
with the signal's code, without a traceback or a process left behind.

The commands run as the README runs them (the `piezoctl` CLI in a subprocess). Every
signal is sent once the command has shown that it is working (its log has rows, its
output folder or first progress line appeared): no sleep stands for an assertion.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest
from piezoctl.logs.recorder import read_log
from piezoctl_core.experiment import Experiment

BIN = Path(sys.executable).parent
EXP = "config/experiments/paper_step_disturbance.toml"
#: `piezoctl run`'s default ramp (runner.run_experiment ramp_steps).
RAMP_STEPS = 20
#: Start the command with SIGINT ignored, as a shell starts a background job (`cmd &`).
IGNORE_INT = ["sh", "-c", 'trap "" INT; exec "$@"', "sh"]


def _cmd(*args: str, ignore_int: bool = False, session: bool = False) -> subprocess.Popen:
    """`piezoctl ARGS` (with ``session``: in a session of its own, whose id is its pid)."""
    return subprocess.Popen([*(IGNORE_INT if ignore_int else []), str(BIN / "piezoctl"),
                             *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=session)


def _wait_for(cond, what: str, proc: subprocess.Popen, timeout: float = 120.0) -> None:
    """Block until ``cond()`` (the command is really running), or fail with its output."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if cond():
            return
        if proc.poll() is not None:
            out, err = proc.communicate()
            pytest.fail(f"the command ended ({proc.returncode}) before {what}: {out}{err}")
        time.sleep(0.02)
    proc.kill()
    pytest.fail(f"{what} did not happen within {timeout} s")


def _rows(path: Path) -> int:
    return path.read_bytes().count(b"\n") - 1 if path.exists() else -1


class _Recording:
    """An emulated bench that records every VoltageCommand it is sent (the wire's view)."""

    def __init__(self, bench) -> None:
        self.bench = bench
        self.volts: list[float] = []

    def __getattr__(self, name):
        return getattr(self.bench, name)

    def handle(self, msg, fields, seq, now):
        if msg == "VoltageCommand":
            self.volts.append(float(fields["voltage"]))
        return self.bench.handle(msg, fields, seq, now)


@contextmanager
def _bench_on_pty() -> Iterator[tuple[str, _Recording]]:
    """The ideal lockstep bench of the paper experiment on a pty served from a thread of
    this process (as `piezoctl-emulator --serial pty` serves it), recording commands."""
    from piezoctl_emulator.bench import EmulatedBench
    from piezoctl_emulator.devices import DeviceConfig
    from piezoctl_emulator.servers import SerialServer

    bench = _Recording(EmulatedBench(Experiment.load(EXP), DeviceConfig.ideal(),
                                     clock="lockstep", watchdog_ms=1000))
    server = SerialServer(bench, "pty", exit_after_idle=60.0)
    th = threading.Thread(target=server.serve_forever, daemon=True)
    th.start()
    try:
        yield server.path, bench
    finally:
        server.stop()
        th.join(10)


RUN_CASES = [("SIGTERM", signal.SIGTERM, 143, "terminated (SIGTERM)", False),
             ("SIGHUP", signal.SIGHUP, 129, "hang-up (SIGHUP)", False),
             ("SIGINT-in-background", signal.SIGINT, 130, "interrupted (Ctrl-C)", True)]


@pytest.mark.parametrize("loop", ["c", "python"])
@pytest.mark.parametrize(("sig", "code", "reason", "ignore_int"),
                         [c[1:] for c in RUN_CASES], ids=[c[0] for c in RUN_CASES])
def test_run_stops_on_signal_with_ramp_files_and_code(tmp_path, loop, sig, code, reason,
                                                      ignore_int):
    """SIGTERM / SIGHUP / a background job's SIGINT on `run` (lockstep over a pty): the
    bench receives the 20-step ramp from the last logged command down to 0 V, then nothing;
    log.csv, metrics.json and plot.png are written; the exit code is the signal's (on
    6cf3520 SIGTERM / SIGHUP killed the process at once, -15 / -1, no ramp, no metrics;
    the background SIGINT was ignored and the run completed with exit 0)."""
    out = tmp_path / "run"
    with _bench_on_pty() as (path, bench):
        p = _cmd("run", EXP, "--transport", f"serial:{path}", "--out", str(out), "--quiet",
                 "--loop", loop, ignore_int=ignore_int)
        try:
            _wait_for(lambda: _rows(out / "log.csv") > 300, "300 logged samples", p)
            p.send_signal(sig)
            stdout, stderr = p.communicate(timeout=60)
        finally:
            p.kill()
    assert p.returncode == code, stdout + stderr
    assert f"exit {code}: {reason}" in stdout and "Traceback" not in stderr, stdout + stderr
    log = read_log(out / "log.csv")
    k = log["t"].size
    assert 300 < k < 50_000
    # the wire: command 0..k-1 as logged (float32), then the ramp u_last * (1 - i/20) to 0
    volts = np.array(bench.volts)
    assert volts.size == k + RAMP_STEPS
    np.testing.assert_allclose(volts[:k], log["u"], rtol=1e-6, atol=1e-6)
    u_last = log["u"][-1]
    assert np.max(np.abs(log["u"])) > 0.1  # the loop was really commanding the bench
    ramp = u_last * (1 - np.arange(1, RAMP_STEPS + 1) / RAMP_STEPS)
    np.testing.assert_allclose(volts[k:], ramp, rtol=1e-6, atol=1e-6)
    assert volts[-1] == 0.0
    m = json.loads((out / "metrics.json").read_text())
    assert (m["exit_code"], m["reason"], m["n_samples"]) == (code, reason, k)
    assert m["commands_sent"] == k + RAMP_STEPS
    assert (out / "plot.png").stat().st_size > 0
    assert "ramped to 0 V" in (out / "run.log").read_text()


def _stat(pid: int) -> list[str] | None:
    """The fields of /proc/PID/stat after the command name (None: no such process)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except (OSError, IndexError):
        return None


def _session(sid: int) -> set[int]:
    """The live (not zombie) processes of session ``sid``."""
    out = set()
    for d in Path("/proc").iterdir():
        if d.name.isdigit() and (st := _stat(int(d.name))) is not None:
            if int(st[3]) == sid and st[0] != "Z":
                out.add(int(d.name))
    return out


def _left_in_session(sid: int, timeout: float = 20.0) -> set[int]:
    """The processes of session ``sid`` still running once all have gone or ``timeout``
    has passed (the Dask workers shut down asynchronously)."""
    deadline = time.monotonic() + timeout
    while (left := _session(sid)) and time.monotonic() < deadline:
        time.sleep(0.1)
    return left


def _cpu_s(pid: int) -> float:
    """CPU time (user + system) ``pid`` has used so far [s]."""
    st = _stat(pid)
    return 0.0 if st is None else (int(st[11]) + int(st[12])) / os.sysconf("SC_CLK_TCK")


def test_sim_on_sigterm_writes_the_samples_done_as_interrupted(tmp_path):
    """`sim` stopped by SIGTERM writes log, metrics and plot of the samples done, the
    verdict "interrupted" and exits 143 (on 6cf3520: killed, -15, no metrics, no plot)."""
    out = tmp_path / "sim"
    p = _cmd("sim", EXP, "--duration", "30", "--out", str(out), "--quiet")
    try:
        _wait_for(lambda: _rows(out / "log.csv") > 0, "the first logged chunk", p)
        p.send_signal(signal.SIGTERM)
        stdout, stderr = p.communicate(timeout=60)
    finally:
        p.kill()
    assert p.returncode == 143, stdout + stderr
    assert "Traceback" not in stderr
    m = json.loads((out / "metrics.json").read_text())
    k = read_log(out / "log.csv")["t"].size
    assert 0 < k < 300_000 and m["n_samples"] == k and m["samples_planned"] == 300_000
    assert (m["verdict"], m["verdict_exit_code"], m["exit_code"]) == ("interrupted", 143, 143)
    assert f"verdict: interrupted (terminated (SIGTERM) at sample {k} of 300000)" in stdout
    assert (out / "plot.png").stat().st_size > 0


def _sweep_file(tmp_path: Path, n: int) -> Path:
    sweep = tmp_path / "sweep.toml"
    sweep.write_text("\n".join(
        ["[sweep]", 'name = "sig"', 'experiment = "paper_step_disturbance"',
         'controller = "icsmc_paper"', 'plant = "paper"', f"n = {n}", "seed = 7",
         "duration = 0.3", "[random]", 'g = { dist = "uniform", rel = 0.10 }']) + "\n")
    return sweep


def test_sweep_on_sighup_keeps_the_points_done_and_stops_its_workers(tmp_path):
    """`sweep` on a LocalCluster of 2 workers, SIGHUP after the first finished chunk:
    exit 129, no traceback, the finished points in results.parquet, and no worker
    process left behind (on 6cf3520: killed by the signal, -1)."""
    n = 2000
    out = tmp_path / "out"
    p = _cmd("sweep", str(_sweep_file(tmp_path, n)), "--out", str(out), "--workers", "2",
             "--quiet", session=True)
    try:
        # a part file: the cluster is up and a chunk of points is done
        _wait_for(lambda: any((out / "parts").glob("*.parquet")), "a finished chunk", p)
        assert len(_session(p.pid)) > 2  # the LocalCluster's processes
        p.send_signal(signal.SIGHUP)
        stdout, stderr = p.communicate(timeout=120)
    finally:
        p.kill()
    assert p.returncode == 129, stdout + stderr
    assert "Traceback" not in stderr and "piezoctl: hang-up (SIGHUP)" in stderr, stderr
    assert not _left_in_session(p.pid), "Dask processes left behind"
    import pyarrow.parquet as pq

    assert 0 < pq.read_table(out / "results.parquet").num_rows < n
    assert not any((out / "parts").glob("*.parquet"))  # merged into results.parquet


def test_sweep_on_sigterm_while_its_workers_start(tmp_path):
    """SIGTERM once the sweep's first worker process exists (its LocalCluster starts): exit
    143, one line, no traceback (a cluster cut half-way used to fail in Dask's exit hook
    with 'AssertionError: Status.init'), no process left."""
    out = tmp_path / "out"
    p = _cmd("sweep", str(_sweep_file(tmp_path, 2000)), "--out", str(out), "--workers", "2",
             "--quiet", session=True)
    try:
        # the folder, then the first worker process: the cluster is starting
        _wait_for(lambda: (out / "parts").is_dir() and len(_session(p.pid)) > 1,
                  "the sweep's folder and its first worker process", p)
        p.send_signal(signal.SIGTERM)
        stdout, stderr = p.communicate(timeout=120)
    finally:
        p.kill()
    assert p.returncode == 143, stdout + stderr
    assert "Traceback" not in stderr and stderr.strip().splitlines()[-1] == \
        "piezoctl: terminated (SIGTERM)", stderr
    assert not _left_in_session(p.pid), "Dask processes left behind"


@pytest.mark.parametrize("sig,code", [(signal.SIGTERM, 143), (signal.SIGHUP, 129)])
def test_report_stops_on_signal(tmp_path, sig, code):
    """`report` (in process) stops with the signal's code and one line, no traceback."""
    out = tmp_path / "report"
    p = _cmd("report", "--out", str(out), "--quiet")
    try:
        _wait_for(lambda: (out / "run.log").exists(), "the report's folder", p)
        p.send_signal(sig)
        stdout, stderr = p.communicate(timeout=60)
    finally:
        p.kill()
    assert p.returncode == code, stdout + stderr
    assert "Traceback" not in stderr
    assert stderr.strip().splitlines()[-1] in ("piezoctl: terminated (SIGTERM)",
                                                "piezoctl: hang-up (SIGHUP)")


def test_identify_stops_on_sigterm(tmp_path):
    """`identify` (docs/identification.md: a chirp run, then the fit) stops on SIGTERM with
    143 and one line, no traceback, no plant file (on 6cf3520: killed, -15)."""
    run = tmp_path / "chirp"
    r = subprocess.run([str(BIN / "piezoctl"), "sim", "identify_chirp", "--out", str(run),
                        "--quiet"], capture_output=True, text=True, timeout=300)
    assert r.returncode in (0, 7), r.stdout + r.stderr
    p = _cmd("identify", str(run), "--out", str(tmp_path / "plant.toml"))
    try:  # identify prints nothing before its result: it has started once it used CPU
        _wait_for(lambda: _cpu_s(p.pid) > 1.0, "1 s of identify's CPU", p)
        p.send_signal(signal.SIGTERM)
        stdout, stderr = p.communicate(timeout=60)
    finally:
        p.kill()
    assert p.returncode == 143, stdout + stderr
    assert "Traceback" not in stderr
    assert not (tmp_path / "plant.toml").exists()
    assert stderr.strip().splitlines()[-1] == "piezoctl: terminated (SIGTERM)"


def test_identify_stopped_during_validation_leaves_no_plant(tmp_path):
    """`identify --report` stopped by SIGTERM while it validates the fitted plant (the
    plant's partial file exists, nothing is in place yet) exits 143 and leaves no plant,
    no hysteresis, no report and no partial file: the outputs are put in place only when
    complete (on 6cf3520 the plant file was written before the validation and stayed)."""
    run = tmp_path / "chirp"
    r = subprocess.run([str(BIN / "piezoctl"), "sim", "identify_chirp", "--out", str(run),
                        "--quiet"], capture_output=True, text=True, timeout=300)
    assert r.returncode in (0, 7), r.stdout + r.stderr
    out = tmp_path / "ident"
    p = _cmd("identify", str(run), "--out", str(out / "plant.toml"), "--report",
             str(out / "report"))

    def validating() -> bool:  # the partial plant (now) or the plant itself (6cf3520)
        return (out / "plant.toml").exists() or any(out.glob(".plant.partial-*.toml"))

    try:
        _wait_for(validating, "the fitted plant file", p)
        p.send_signal(signal.SIGTERM)
        stdout, stderr = p.communicate(timeout=60)
    finally:
        p.kill()
    assert p.returncode == 143, stdout + stderr
    assert "Traceback" not in stderr
    assert stderr.strip().splitlines()[-1] == "piezoctl: terminated (SIGTERM)"
    assert sorted(f.name for f in out.iterdir()) == [], stdout + stderr
    # run to completion, the same command writes the plant, its report and identify.json
    r = subprocess.run([str(BIN / "piezoctl"), "identify", str(run), "--out",
                        str(out / "plant.toml"), "--report", str(out / "report")],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    assert sorted(f.name for f in out.iterdir()) == ["plant.toml", "report"]
    assert {"identify.json", "identify.md"} <= {f.name for f in (out / "report").iterdir()}
    assert f"plant written: `{out / 'plant.toml'}`" in (out / "report" / "identify.md").read_text()
    from piezoctl_emulator.presets import load_plant

    params, _ = load_plant(str(out / "plant.toml"))
    assert params.m > 0


def test_handled_restores_the_handlers_and_maps_codes():
    """In process: inside `handled()` SIGTERM raises a KeyboardInterrupt that carries the
    code; a started-ignored SIGINT raises too; outside, the previous handlers are back."""
    from piezoctl import signals

    prev_int = signal.signal(signal.SIGINT, signal.SIG_IGN)
    prev_term = signal.getsignal(signal.SIGTERM)
    try:
        for sig, code in ((signal.SIGTERM, 143), (signal.SIGINT, 130)):
            with signals.handled():
                with pytest.raises(KeyboardInterrupt) as info:
                    os.kill(os.getpid(), sig)
                    time.sleep(5)  # the handler raises before this ends
            assert signals.exit_code(info.value) == code
        assert signal.getsignal(signal.SIGINT) == signal.SIG_IGN
        assert signal.getsignal(signal.SIGTERM) == prev_term
    finally:
        signal.signal(signal.SIGINT, prev_int)
