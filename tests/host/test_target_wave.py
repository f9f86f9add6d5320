"""The target's wave generator plays every reference kind or says why not (issue 13.1):
the generated kinds as parameters, the excitations sampled into the wave table."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from piezoctl.engines.target import WAVE_KINDS, WAVE_TABLE_POINTS, wave_config
from piezoctl_core.experiment import Experiment

from tests.experiments import PAPER, paper_variant

BIN = Path(sys.executable).parent
TRIANGLE = ('[reference]\nkind = "triangle"\namplitude = 2.0e-6\nfrequency = 20.0\n'
            'levels = 3')


def _experiment(tmp_path: Path, duration: float, reference: str | None = TRIANGLE) -> Path:
    return paper_variant(tmp_path, duration, reference)


def test_excitation_is_sampled_into_the_table(tmp_path):
    exp = Experiment.load(_experiment(tmp_path, 0.1))
    wave, table = wave_config(exp)
    assert wave["WAVE_KIND"] == WAVE_KINDS["table"] and wave["WAVE_TABLE_LEN"] == 1000
    assert wave["WAVE_AMPLITUDE"] == 1.0 and wave["WAVE_OFFSET"] == 0.0
    assert table == [exp.reference(k * exp.Ts) for k in range(1000)]
    assert max(table) > 1e-6  # the triangles are in it


def test_generated_kinds_need_no_table():
    exp = Experiment.load(PAPER)
    wave, table = wave_config(exp)
    assert table is None and wave["WAVE_KIND"] == WAVE_KINDS[exp.reference.kind]


def test_an_excitation_longer_than_the_table_is_refused(tmp_path):
    exp = Experiment.load(_experiment(tmp_path, 1.0))
    assert exp.n_steps > WAVE_TABLE_POINTS
    with pytest.raises(ValueError, match=rf"holds {WAVE_TABLE_POINTS} samples; this run "
                                         rf"needs {exp.n_steps}"):
        wave_config(exp)


def test_target_run_refuses_it_before_opening_the_port(tmp_path):
    r = subprocess.run([str(BIN / "piezoctl"), "target", "run", str(_experiment(tmp_path, 1.0)),
                        "--port", str(tmp_path / "no-such-port"), "--out", str(tmp_path / "out")],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2, r.stderr
    assert r.stderr.count("\n") == 1 and "wave table" in r.stderr, r.stderr
    assert "Traceback" not in r.stderr and not (tmp_path / "out").exists()
