"""``piezoctl learn`` as the README tells users to run it (issue 21, docs/learning.md): the
convergence check, a learning run that writes the table into its folder, a later run that
starts from it, and the one-line refusals. Ideal bench, short runs (robust = 0: the model
only, 3 learning periods)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np

PIEZOCTL = str(Path(sys.executable).parent / "piezoctl")
EXP = "scan_sine_10hz_strong_learn"
FAST = ["--set", "learning.robust=0", "--set", "learning.periods=3"]


def _learn(*args, cwd):
    return subprocess.run([PIEZOCTL, "learn", EXP, *args],
                          capture_output=True, text=True, timeout=300, cwd=cwd)


def test_check_prints_the_convergence_condition(tmp_path):
    r = _learn("--check", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    line = next(ln for ln in r.stdout.splitlines() if ln.startswith("convergence"))
    values = [float(w.rstrip(",")) for w in line.split(":", 1)[1].split()
              if w.rstrip(",").replace(".", "", 1).isdigit()]
    assert len(values) == 3 and max(values) < 1, line  # model, +10 %, -10 %
    assert "converges" in line and not list(tmp_path.iterdir())  # nothing written


def test_a_gain_that_cannot_converge_is_refused_with_exit_6(tmp_path):
    r = _learn("--check", *FAST, "--set", "learning.gain=2", cwd=tmp_path)
    assert r.returncode == 6, (r.stdout, r.stderr)
    assert "model 1.000" in r.stdout and "not met" in r.stdout


def test_run_writes_the_table_and_a_later_run_starts_learned(tmp_path):
    out = tmp_path / "first"
    r = _learn(*FAST, "--out", str(out), "--periods", "4", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "learning done" in r.stdout
    rec = json.loads((out / "learning.json").read_text())
    assert rec["updates"] == 3 and rec["frozen"] == "done"
    first = rec["per_period_pct"]
    warm = len(first) - 4
    assert first[-1] < 0.6 * first[warm]  # learned: below the feedforward alone's period
    rows = (out / "learning_table.csv").read_text().splitlines()
    assert rows[1] == "sample,correction_m" and len(rows) == 2 + 1000
    # a later run from the saved table: it starts below the feedforward alone (its first
    # period after the warm one runs the saved table, with the switch-on transient) and
    # is at the first run's last error one period later
    r2 = _learn(*FAST, "--set", f"learning.table={out}", "--out", str(tmp_path / "later"),
                "--periods", "2", cwd=tmp_path)
    assert r2.returncode == 0, r2.stderr
    later = json.loads((tmp_path / "later" / "learning.json").read_text())["per_period_pct"]
    assert np.isfinite(later).all()
    assert later[warm] < 0.8 * first[warm] and later[warm + 1] < first[-1], (later, first)


def test_an_experiment_without_learning_is_one_line_exit_2(tmp_path):
    r = subprocess.run([PIEZOCTL, "learn", "track_sine_5hz_strong",
                        "--check"], capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert r.returncode == 2
    assert r.stderr.count("\n") == 1 and "field learning.kind: no learning" in r.stderr
