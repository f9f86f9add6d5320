"""The law's filter stage ([filter] of a controller preset, issue 22.3) in the C real-time
loop (host_py/csrc/pz_rtloop.c, cfg.filt_u): on 5d8412b `run` with such a preset fell back
to the Python loop (CLoopUnavailable, "not yet in the C real-time loop") and `--loop c`
was refused.

Lockstep over a pty (the emulated bench served from this process on its own sample time,
so a loaded machine cannot trip its watchdog), the C loop and the Python loop give the
same log to the last bit with the notches on; the logged u is the preset's chain of the
law's command, clipped (replayed here from the logged state with a fresh controller); and
`piezoctl run EXP --transport serial:PTY` takes the C loop by default."""

from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from piezoctl.engines.runner import feedforward_table
from piezoctl.laws.controller import load_controller
from piezoctl.logs.recorder import read_log
from piezoctl_core.experiment import Experiment

from tests.host.test_rtloop import assert_same_log, lockstep_run
from tests.host.test_run_transports import emulator

BIN = Path(sys.executable).parent
NOTCH = "icsmc_bench_strong_ff_notch"
OBSERVER = "strong_kalman"


def _exp(precision: str = "f64") -> Experiment:
    return replace(Experiment.load("track_sine_1hz_strong"), plant="paper_strong_3modes",
                   controller=NOTCH, observer=OBSERVER, duration=0.3, precision=precision)


def _run(exp: Experiment, out, loop: str):
    return lockstep_run(exp, out, OBSERVER, loop)[0]


@pytest.mark.parametrize("precision", ["f64", "f32"])
def test_c_loop_with_the_filter_stage_is_bit_identical_to_the_python_loop(tmp_path, precision):
    exp = _exp(precision)
    logs = {loop: _run(exp, tmp_path / loop, loop) for loop in ("c", "python")}
    assert len(logs["c"]["t"]) == exp.n_steps
    assert_same_log(logs["c"], logs["python"])
    # the stage is in the C loop: replay the law + chain from the logged state
    ctrl = load_controller(NOTCH, exp.Ts, precision=precision)
    bare = load_controller("icsmc_bench_strong_ff", exp.Ts, precision=precision)
    ctrl.reset()
    bare.reset()
    ff = feedforward_table(ctrl, exp)
    lg = logs["c"]
    x = np.column_stack([lg[c] for c in ("q", "qdot", "Q", "Qdot")])
    u, u_bare = [], []
    for k in range(exp.n_steps):
        u.append(ctrl.step_ff(x[k], ff[k, 0], ff[k, 1:]).u)
        u_bare.append(bare.step_ff(x[k], ff[k, 0], ff[k, 1:]).u)
    np.testing.assert_array_equal(lg["u"], np.array(u))
    assert np.max(np.abs(np.array(u_bare) - lg["u"])) > 1e-4  # not the law's bare command
    assert np.max(np.abs(lg["y"] - lg["r"])[-500:]) < 0.2 * np.max(np.abs(lg["r"]))


def test_run_over_a_pty_takes_the_c_loop_with_a_filter(tmp_path):
    """What the README says users run: the emulator on a pty and `piezoctl run` on it."""
    exp = tmp_path / "notch.toml"
    exp.write_text('[experiment]\nname = "notch"\nplant = "paper_strong_3modes"\n'
                   f'controller = "{NOTCH}"\nobserver = "{OBSERVER}"\nduration = 3.0\n'
                   'rate_hz = 10000.0\n[reference]\nkind = "sine"\namplitude = 1.0e-5\n'
                   'frequency = 1.0\n[disturbance]\nkind = "none"\n')
    logs = {}
    with emulator("--serial", "pty", "--watchdog-ms", "1000", exp=str(exp),
                  idle=30.0) as (_, line):
        pty = next(w for w in line if w.startswith("/dev/"))
        for loop in ("auto", "python"):
            r = subprocess.run([str(BIN / "piezoctl"), "run", str(exp), "--transport",
                                f"serial:{pty}", "--loop", loop, "--duration", "0.2",
                                "--out", loop, "-q"], cwd=tmp_path, capture_output=True,
                               text=True, timeout=120)
            assert r.returncode == 0, (loop, r.stdout, r.stderr)
            logs[loop] = read_log(tmp_path / loop / "log.csv")
    metrics = json.loads((tmp_path / "auto" / "metrics.json").read_text())
    assert metrics["loop"] == "c"
    assert_same_log(logs["auto"], logs["python"])
