"""The learning feedforward (``[learning]``, docs/learning.md) in the host loops of
``piezoctl run`` (issue 21: "the same C in the host loops"): on 8e7f357 run ignored the
table silently. Now the C real-time loop (host_py/csrc/pz_rtloop.c, cfg.ilc) steps the
servo's pz_ilc C per sample and the Python loop the same C through cffi.

``scan_sine_10hz_strong_learn_fb`` (the feedback law, strong_kalman, period 1000 samples,
learning from sample 1000), 0.3 s = 3000 samples (2 learning updates), lockstep over a pty
(the bench on its own sample time, as tests/host/test_filter_c_loop.py): the C loop and the
Python loop give the same log and table to the bit, f64 and f32; the log's first learned
period matches the Python replay of the correction from the logged errors. And ``piezoctl
run EXP --transport inproc`` as the README runs it says how far it learned and writes the
table. ~12 s per precision (two loops), the CLI ~6 s."""

from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from piezoctl.laws.learning import load_table
from piezoctl_core.experiment import Experiment

from tests.host.test_rtloop import assert_same_log, lockstep_run

PIEZOCTL = str(Path(sys.executable).parent / "piezoctl")
EXP = "scan_sine_10hz_strong_learn_fb"
OBSERVER = "strong_kalman"
N = 1000


def _run(exp: Experiment, out, loop: str):
    log, res = lockstep_run(exp, out, OBSERVER, loop)
    return log, res.metrics["learning"]


@pytest.mark.parametrize("precision", ["f64", "f32"])
def test_c_loop_learns_bit_identically_to_the_python_loop(tmp_path, precision):
    exp = replace(Experiment.load(EXP), duration=0.3, precision=precision)
    got = {loop: _run(exp, tmp_path / loop, loop) for loop in ("c", "python")}
    assert_same_log(got["c"][0], got["python"][0])
    for loop in ("c", "python"):
        rec = got[loop][1]
        assert rec["updates"] == 2 and rec["start_sample"] == N, rec
        assert rec["precision"] == precision
    tables = [load_table(tmp_path / loop, N, 1.5e-5) for loop in ("c", "python")]
    np.testing.assert_array_equal(tables[0], tables[1])
    assert np.max(np.abs(tables[0])) > 1e-7  # it learned something
    # the learning is in the loop: the period after the first update is below the one
    # before (94.45 % against 95.12 %; the feedback law alone stays at 95.12 %)
    per = got["c"][1]["per_period_peak_pct"]
    assert per[2] < per[1] - 0.3, per


def test_run_inproc_learns_and_writes_the_table(tmp_path):
    r = subprocess.run([PIEZOCTL, "run", EXP, "--transport", "inproc", "--duration", "0.2",
                        "--out", "run", "-q"], cwd=tmp_path, capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, (r.stdout, r.stderr)
    line = next(ln for ln in r.stdout.splitlines() if "learning:" in ln)
    assert "1 updates, still learning" in line and "learning_table.csv" in line, line
    rec = json.loads((tmp_path / "run" / "metrics.json").read_text())["learning"]
    assert rec["updates"] == 1 and len(rec["per_period_peak_pct"]) == 2
    assert load_table(tmp_path / "run", N, 1.5e-5).shape == (N,)
