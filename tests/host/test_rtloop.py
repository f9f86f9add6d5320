"""The C real-time host loop (host_py/csrc/pz_rtloop.c via piezoctl.engines.rtloop) against the
Python loop of piezoctl.engines.runner, which is its reference: the same lockstep log to the last
bit, the same real-time gap rule, and a ring buffer that never blocks the loop.

The safety paths (link loss, kill -9, NaN sensor, Fault frame, Ctrl-C) run through both
loops in test_run_transports.py. Nothing here asserts timing."""

from __future__ import annotations

import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from piezoctl.engines.runner import EXIT_OK, run_experiment
from piezoctl.link.transport import SerialTransport
from piezoctl.logs.recorder import read_log
from piezoctl_core.experiment import Experiment
from piezoctl_core.protocol import load_protocol

from tests.host.links import served

ROOT = Path(__file__).resolve().parents[2]
BIN = Path(sys.executable).parent
EXP = "config/experiments/paper_step_disturbance.toml"
WALL = ("t_wall", "latency")  # wall-clock columns: never equal between two runs


@contextmanager
def emulator_pty() -> Iterator[str]:
    proc = subprocess.Popen([str(BIN / "piezoctl-emulator"), EXP, "--serial", "pty",
                             "--watchdog-ms", "1000", "--exit-after-idle", "30"],
                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        yield proc.stdout.readline().split()[3]  # the pty path (4th field)
    finally:
        proc.terminate()
        proc.wait(timeout=10)


def assert_same_log(a: dict, b: dict) -> None:
    assert a.keys() == b.keys() and len(a["t"]) == len(b["t"])
    for col in a:
        if col not in WALL:
            assert np.array_equal(a[col], b[col], equal_nan=True), col


def _exp(duration: float, precision: str = "f64") -> Experiment:
    base = Experiment.load("paper_step_disturbance")
    return replace(base, observer="paper_kalman", duration=duration, precision=precision,
                   disturbance={**base.disturbance, "t0": duration / 2})


@pytest.mark.parametrize(("precision", "duration"), [("f64", 0.6), ("f32", 0.3)])
def test_c_loop_lockstep_log_is_bit_identical_to_the_python_loop(tmp_path, precision,
                                                                  duration):
    """Step and disturbance step through the emulator process over a pty, once per loop."""
    exp = _exp(duration, precision)
    logs, res = {}, {}
    for loop in ("c", "python"):
        with emulator_pty() as path:
            # a generous link timeout: what is tested is the log, not a loaded machine
            r = run_experiment(exp, SerialTransport(path), tmp_path / loop, "paper_kalman",
                               progress=False, loop=loop, read_timeout=10.0)
        assert r.exit_code == EXIT_OK, r.reason
        assert r.metrics["loop"] == loop
        logs[loop], res[loop] = read_log(tmp_path / loop / "log.csv"), r
    assert len(logs["c"]["t"]) == exp.n_steps
    assert_same_log(logs["c"], logs["python"])
    # the run did something: the tip followed the 10 um step
    y, r_ = logs["c"]["y"], logs["c"]["r"]
    assert np.max(np.abs(logs["c"]["u"])) > 1.0
    assert 0.3 * abs(r_[-1]) < abs(y[-1]) < 1.5 * abs(r_[-1])
    for key in ("commands_sent", "frames_dropped", "missed_samples", "stale_samples"):
        assert res["c"].metrics[key] == res["python"].metrics[key], key


class _EmulatedTime:
    """A lockstep bench that sees its own sample time as the wall clock, so that a loaded
    machine cannot trip its watchdog in a deterministic test."""

    def __init__(self, bench) -> None:
        self.bench = bench

    def __getattr__(self, name):
        return getattr(self.bench, name)

    def handle(self, msg, fields, seq, now):
        return self.bench.handle(msg, fields, seq, self.bench.t)

    def tick(self, now):
        return self.bench.tick(self.bench.t)


def lockstep_run(exp: Experiment, out: Path, observer: str, loop: str):
    """``piezoctl run``'s loop ``loop`` ("c" / "python") over a pty against the ideal emulated
    bench in lockstep (its own sample time as the wall clock); returns ``(log, RunResult)``
    after asserting a completed run on that loop."""
    from piezoctl_emulator.bench import EmulatedBench
    from piezoctl_emulator.devices import DeviceConfig

    bench = EmulatedBench(exp, DeviceConfig.ideal(), clock="lockstep", watchdog_ms=1000)
    with served(_EmulatedTime(bench)) as tr:
        # a generous link timeout: what is tested is the log, not a loaded machine
        res = run_experiment(exp, tr, out, observer, progress=False, loop=loop,
                             read_timeout=10.0)
    assert res.exit_code == EXIT_OK, res.reason
    assert res.metrics["loop"] == loop
    return read_log(out / "log.csv"), res


_CLOCK_MODE = next(p.id for p in load_protocol().params if p.name == "CLOCK_MODE")


class _Lossy:
    """A lockstep bench with a real-time amplifier that loses samples: command k acts from
    the next period boundary; after command k in `skip` the plant advances `skip[k]` more
    periods with it held and only the last Measurement is sent. Records what every
    Measurement it sent carried (float32, as on the wire), so the test can replay the
    host's rule independently."""

    def __init__(self, bench, skip: dict[int, int]) -> None:
        self.bench, self.skip = bench, skip
        self.sent: dict[int, tuple[float, float, float]] = {}
        self.prev = {"voltage": 0.0}

    def __getattr__(self, name):
        return getattr(self.bench, name)

    def _note(self, replies):
        for name, f, seq in replies:
            if name == "Measurement":
                self.sent[seq] = tuple(float(np.float32(f[c])) for c in
                                       ("tip_displacement", "charge", "current"))
        return replies

    def handle(self, msg, fields, seq, now):
        now = self.bench.t  # emulated time: the watchdog never trips on a loaded machine
        if msg == "ParamGet" and int(fields["param"]) == _CLOCK_MODE:
            # a real-time bench (on bench time): says so at connect
            return [("ParamValue", {"param": _CLOCK_MODE, "value": 1.0, "result": 0}, seq)]
        if msg != "VoltageCommand":
            return self._note(self.bench.handle(msg, fields, seq, now))
        # as a real-time amplifier: command k acts from the next period boundary, so the
        # period after sample k still gets the previous command
        held, self.prev = self.prev, dict(fields)
        out = self.bench.handle(msg, held, seq, now)
        for _ in range(self.skip.get(seq, 0)):
            out = [x for x in out if x[0] != "Measurement"]
            out += self.bench.handle(msg, self.prev, self.bench.k, now)
        return self._note(out)

    def tick(self, now):
        return self.bench.tick(self.bench.t)


def test_realtime_gap_rule_same_in_both_loops_and_as_stated(tmp_path):
    """Real-time rules: a command acts from the next period boundary (the observer predicts
    the period after sample k with the previous command) and for lost samples the observer
    is predicted once per missed period with the held command, the controller stepped once
    on the newest sample. Both loops
    give the same log; an independent replay of the rule gives the logged estimates; the
    closed loop rides through 3-sample gaps every 97 samples and one of 300."""
    from piezoctl.laws.controller import load_controller
    from piezoctl.observer import load_observer
    from piezoctl_emulator.bench import EmulatedBench
    from piezoctl_emulator.devices import DeviceConfig

    exp = _exp(0.5)
    skip = {k: 3 for k in range(50, exp.n_steps - 100, 97)}
    skip[1500] = 300
    logs, lossy = {}, {}
    for loop in ("c", "python"):
        bench = EmulatedBench(exp, DeviceConfig.ideal(), clock="lockstep", watchdog_ms=1000)
        lossy[loop] = _Lossy(bench, skip)
        with served(lossy[loop]) as tr:
            r = run_experiment(exp, tr, tmp_path / loop, "paper_kalman", clock="realtime",
                               read_timeout=5.0, progress=False, loop=loop, rt_priority=0,
                               lock_memory=False)
        assert r.exit_code == EXIT_OK, r.reason
        logs[loop] = read_log(tmp_path / loop / "log.csv")
        ks = np.rint(logs[loop]["t"] / exp.Ts).astype(int)
        # every sample is acted on or counted missed; what was lost is what the bench skipped
        assert len(ks) + r.metrics["missed_samples"] == exp.n_steps
        assert r.metrics["missed_samples"] == sum(skip[k] for k in ks if k in skip)
        assert 300 in np.diff(ks) - 1
    assert_same_log(logs["c"], logs["python"])
    log = logs["c"]
    # independent replay of the rule with the C observer and controller through Python
    obs = load_observer("paper_kalman", exp.Ts, exp.precision)
    obs.reset()
    ctrl = load_controller(exp.controller, exp.Ts, exp.precision, exp.controller_overrides)
    sent, u_last, k_prev = lossy["c"].sent, 0.0, -1
    for i, k in enumerate(ks):
        for _ in range(k - k_prev - 1):
            obs.predict(u_last)
        est = obs.correct(sent[k])
        o = ctrl.step(est.x, exp.reference(k * exp.Ts))
        assert (est.x[0], o.u) == (log["q"][i], log["u"][i]), k
        obs.predict(u_last)  # the period after sample k still had the previous command
        u_last, k_prev = o.u, k
    # against the loss-free closed loop: the 3-sample gaps barely show (< 1 % of the 10 um
    # step before the long gap at 0.15 s); the 30 ms hold mid-transient is a real
    # perturbation, and after it the deviation decays (no divergence)
    from piezoctl.engines.sim import simulate

    dev = np.abs(log["y"] - simulate(exp).log["y"][ks])
    t = log["t"]
    assert np.max(dev[t < 0.15]) < 0.01 * 1e-5
    peak = np.max(dev[t >= 0.15])
    assert np.max(dev[t >= 0.45]) < 0.5 * peak


def _ring_run(tmp_path, capacity: int, delay) -> tuple[dict, dict]:
    from piezoctl_emulator.bench import EmulatedBench
    from piezoctl_emulator.devices import DeviceConfig

    exp = _exp(0.3)
    bench = EmulatedBench(exp, DeviceConfig.ideal(), clock="lockstep", watchdog_ms=1000)
    with served(_EmulatedTime(bench)) as tr:
        r = run_experiment(exp, tr, tmp_path, "paper_kalman", progress=False, loop="c",
                           ring_capacity=capacity, consumer_delay=lambda: delay(bench))
    assert r.exit_code == EXIT_OK, r.reason
    return read_log(tmp_path / "log.csv"), r.metrics


def test_ring_never_blocks_the_loop_and_counts_what_it_drops(tmp_path):
    """A consumer that reads nothing until the loop has finished: the loop still runs to the
    end (a blocking push would hang here), the ring keeps the first `capacity` samples and
    counts every other one."""
    n = _exp(0.3).n_steps

    def wait_for_the_end(bench):
        while bench.k < n:
            time.sleep(0.01)

    log, m = _ring_run(tmp_path, 16, wait_for_the_end)
    assert m["ring_overruns"] == n - 16
    np.testing.assert_array_equal(np.rint(log["t"] / 1e-4), np.arange(16))


def test_ring_slow_consumer_loses_nothing_uncounted(tmp_path):
    """A consumer that sleeps 20 ms between drains of a 256-sample ring: every sample is
    either in the log, in order and equal to a full run's, or counted as dropped."""
    full, _ = _ring_run(tmp_path / "full", 4096, lambda bench: None)
    log, m = _ring_run(tmp_path / "slow", 256, lambda bench: time.sleep(0.02))
    ks = np.rint(log["t"] / 1e-4).astype(int)
    assert len(ks) + m["ring_overruns"] == len(full["t"])
    assert np.all(np.diff(ks) > 0)
    for col in full:
        if col not in WALL:
            assert np.array_equal(log[col], full[col][ks], equal_nan=True), col


def test_host_only_c_compiles_standalone_with_the_strict_flags(tmp_path):
    """host_py/csrc (pz_rtloop.c, pz_batch.c) alone, -Wall -Wextra -Werror, both precisions."""
    res = subprocess.run(["make", "-C", str(ROOT / "host_py" / "csrc"), "check",
                          f"BUILD={tmp_path}"], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    assert "-Werror" in res.stdout and "warning:" not in res.stderr.lower()
    for prec in ("f32", "f64"):
        for name in ("pz_rtloop.o", "pz_batch.o"):
            assert (tmp_path / prec / name).exists(), (prec, name)


def test_loop_c_where_it_cannot_run_is_refused(tmp_path, capsys):
    from piezoctl.cli import main

    out = tmp_path / "refused"
    code = main(["run", EXP, "--transport", "inproc", "--loop", "c", "--quiet",
                 "--out", str(out)])
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--loop" in err[0] and "serial" in err[0]
    assert not out.exists()  # nothing written
