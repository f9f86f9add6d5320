"""The host checks what it connects to (issue 18 point 3): before sample 0 it reads the
bench's SAMPLE_RATE, CLOCK_MODE and PROTOCOL_VERSION and refuses a mismatch in one line
(rate, clock: exit 2; protocol, a parameter not served: exit 3), nothing written; a run
says what came from the bench (plant, disturbance, x0 over a wire are the bench's)."""

from __future__ import annotations

import json
import subprocess
from dataclasses import replace

import pytest
from piezoctl.engines.runner import run_experiment
from piezoctl.exitcodes import EXIT_CONFIG, EXIT_LINK, EXIT_OK
from piezoctl.link.bench_check import BenchMismatch, query_bench
from piezoctl.link.transport import InprocTransport
from piezoctl_core.experiment import Experiment
from piezoctl_core.protocol import load_protocol

from tests.host.test_lost_samples import _served_path
from tests.host.test_run_transports import BIN, EXP, emulator

PARAM = {p.name: p.id for p in load_protocol().params}


def _run(tmp_path, transport: str, *extra: str) -> subprocess.CompletedProcess:
    return subprocess.run([str(BIN / "piezoctl"), "run", EXP, "--transport", transport,
                           "--duration", "0.05", "--out", str(tmp_path / "out"), "--quiet",
                           *extra], capture_output=True, text=True, timeout=120)


def test_bench_rate_and_clock_are_checked_over_a_pty(tmp_path):
    """A 10 kHz lockstep emulator process: --rate 5000 and --clock realtime are refused
    before sample 0 (the first diverged to a sensor fault, the second ran); the matching
    run records what the bench said."""
    with emulator("--serial", "pty") as (_, line):
        pty = line[3]
        r = _run(tmp_path, f"serial:{pty}", "--rate", "5000")
        assert r.returncode == EXIT_CONFIG, r.stdout + r.stderr
        assert r.stderr.count("\n") == 1 and "Traceback" not in r.stderr
        assert f"the bench on serial:{pty} samples at 10000 Hz" in r.stderr
        assert "runs at 5000 Hz" in r.stderr and "--rate 10000" in r.stderr
        assert not (tmp_path / "out").exists()

        r = _run(tmp_path, f"serial:{pty}@4000000", "--clock", "realtime")
        assert r.returncode == EXIT_CONFIG, r.stdout + r.stderr
        assert r.stderr.count("\n") == 1
        assert "--clock realtime, but the bench" in r.stderr and "in lockstep" in r.stderr
        assert not (tmp_path / "out").exists()

        r = _run(tmp_path, f"serial:{pty}")
        assert r.returncode == EXIT_OK, r.stdout + r.stderr
        assert "bench (read at connect): 10000 Hz, lockstep, protocol 1; plant, disturbance, " \
               "x0: the bench's own" in r.stdout
    m = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert m["bench"]["sample_rate_hz"] == 10000.0 and m["bench"]["clock"] == "lockstep"
    assert m["bench"]["protocol_version"] == load_protocol().version
    assert "not the experiment file's" in m["bench"]["plant_disturbance_x0"]
    meta = json.loads((tmp_path / "out" / "log.meta.json").read_text())
    assert meta["plant_disturbance_x0"] == m["bench"]["plant_disturbance_x0"]


def test_realtime_bench_refuses_a_lockstep_host(tmp_path):
    with emulator("--serial", "pty", "--clock", "realtime") as (_, line):
        r = _run(tmp_path, f"serial:{line[3]}")
    assert r.returncode == EXIT_CONFIG, r.stdout + r.stderr
    assert "--clock lockstep, but the bench" in r.stderr and "in real time" in r.stderr
    assert not (tmp_path / "out").exists()


class _Claims:
    """The lockstep emulated bench, but it answers one parameter as told (another
    protocol version, BAD_PARAM for a parameter it does not know)."""

    def __init__(self, bench, param: str, value: float, result: int = 0) -> None:
        self.bench, self.param, self.value, self.result = bench, PARAM[param], value, result

    def __getattr__(self, name):
        return getattr(self.bench, name)

    def handle(self, msg, fields, seq, now):
        if msg == "ParamGet" and int(fields["param"]) == self.param:
            return [("ParamValue", {"param": self.param, "value": self.value,
                                    "result": self.result}, seq)]
        return self.bench.handle(msg, fields, seq, now)


@pytest.mark.parametrize(("param", "value", "result", "words"), [
    ("PROTOCOL_VERSION", 2.0, 0, "speaks protocol version 2, this host 1"),
    ("CLOCK_MODE", 0.0, 10, "does not serve CLOCK_MODE (ParamValue result BAD_PARAM)"),
])
def test_protocol_mismatch_is_a_link_error(tmp_path, param, value, result, words):
    from piezoctl_emulator.bench import EmulatedBench

    bench = EmulatedBench(Experiment.load(EXP))
    with _served_path(_Claims(bench, param, value, result)) as pty:
        r = _run(tmp_path, f"serial:{pty}")
    assert r.returncode == EXIT_LINK, r.stdout + r.stderr
    assert r.stderr.count("\n") == 1 and words in r.stderr, r.stderr
    assert not (tmp_path / "out").exists()


def test_inproc_checks_the_same_and_says_the_experiment_is_the_bench(tmp_path):
    from piezoctl_emulator.bench import EmulatedBench

    exp = replace(Experiment.load(EXP), duration=0.05)
    info = query_bench(InprocTransport(EmulatedBench(exp)))
    assert (info.sample_rate_hz, info.clock, info.protocol_version) == (10000.0, "lockstep", 1)
    slow = replace(exp, rate_hz=5000.0)
    with pytest.raises(BenchMismatch) as exc:
        run_experiment(slow, InprocTransport(EmulatedBench(exp)), tmp_path / "x",
                       "paper_kalman", progress=False)
    assert exc.value.exit_code == EXIT_CONFIG and "samples at 10000 Hz" in str(exc.value)
    assert not (tmp_path / "x").exists()
    res = run_experiment(exp, InprocTransport(EmulatedBench(exp)), tmp_path / "ok",
                         "paper_kalman", progress=False)
    assert res.exit_code == EXIT_OK
    assert res.metrics["bench"]["plant_disturbance_x0"].startswith("the experiment's")


def test_a_param_request_does_not_start_a_realtime_bench():
    """The check at connect must not start the real-time stream (a host reading the rate
    would otherwise begin its run with samples already missed)."""
    from piezoctl_emulator.bench import EmulatedBench

    bench = EmulatedBench(Experiment.load(EXP), clock="realtime")
    out = bench.handle("ParamGet", {"target": 2, "param": PARAM["CLOCK_MODE"]}, 1, 5.0)
    assert out == [("ParamValue", {"param": PARAM["CLOCK_MODE"], "value": 1.0, "result": 0},
                    1)]
    assert bench.tick(10.0) == [] and bench.k == 0
