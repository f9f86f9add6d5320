"""The commands say what they do (issue 18, point 10): a ``--set`` typo is ``--set``'s, a
path is shown as the user gave it, ``design --rate`` has the experiments' limits, poles are
printed as plain numbers, an onset after the end of the run is refused, and a controller
file's ``[checked] plant`` is relative to that file's folder.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest
from piezoctl.cli import main
from piezoctl_core.config import config_dir

PIEZOCTL = str(Path(sys.executable).parent / "piezoctl")
CFG = config_dir()


def test_set_typo_blames_set_and_a_file_typo_shows_the_path_as_given(tmp_path):
    """The quickstart's case, run from a lab folder: the preset is found in ./config."""
    shutil.copytree(CFG, tmp_path / "config", ignore=shutil.ignore_patterns("protocol", "can"))
    exp = tmp_path / "config" / "experiments" / "typo.toml"
    exp.write_text((CFG / "experiments" / "paper_step_disturbance.toml").read_text()
                   .replace("rate_hz = ", "rate = "))
    r = subprocess.run([PIEZOCTL, "sim", "paper_step_disturbance", "--out", "o", "-q",
                        "--set", "experiment.rat_hz=5000"], cwd=tmp_path,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2
    assert r.stderr.startswith("piezoctl: error: --set: field experiment.rat_hz: unknown field "
                               "(allowed: controller, "), r.stderr
    assert ".toml" not in r.stderr and len(r.stderr.splitlines()) == 1
    r = subprocess.run([PIEZOCTL, "sim", "typo", "--out", "o", "-q"], cwd=tmp_path,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2
    assert r.stderr.startswith("piezoctl: error: config/experiments/typo.toml: field "
                               "experiment.rate: unknown field (allowed: "), r.stderr
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("rate,ok", [(50, False), (99, False), (100_001, False), (100, True)])
def test_design_rate_has_the_experiment_limits(capsys, rate, ok):
    from piezoctl.commands.design import _rate_and_box
    from piezoctl_core.config import ConfigError

    args = type("A", (), {"rate": float(rate), "experiment": None, "box": "0.1",
                          "margin": 1e-4})()
    if ok:
        assert _rate_and_box(args)[0] == rate
        return
    assert main(["design", "--plant", "paper", "--rate", str(rate)]) == 2
    err = capsys.readouterr().err.strip()
    assert err == (f"piezoctl design: error: --rate: {rate:g} Hz is outside 100..100000 Hz "
                   "(the limits of an experiment's rate_hz)"), err
    with pytest.raises(ConfigError):
        _rate_and_box(args)


@pytest.mark.parametrize("poles,needle", [
    ("4,-80,-1500,-2000", "poles must have negative real parts, got {4, -80, -1500, -2000} rad/s"),
    ("-4,-80,-1500+3j,-2000", "complex poles must come in conjugate pairs, got "
                              "{-4, -80, -1500+3j, -2000} rad/s"),
])
def test_poles_are_printed_as_plain_numbers(capsys, poles, needle):
    assert main(["design", "--plant", "paper", "--poles", poles]) == 2
    err = capsys.readouterr().err
    assert needle in err and "np." not in err and "complex128" not in err, err


@pytest.mark.parametrize("setting,field,value", [
    ("reference.t0=10", "reference.t0", "10"),
    ("disturbance.t0=5", "disturbance.t0", "5"),
])
def test_an_onset_after_the_end_of_the_run_is_refused(tmp_path, capsys, setting, field, value):
    out = tmp_path / "o"
    assert main(["sim", "paper_step_disturbance", "--out", str(out), "-q",
                 "--set", setting]) == 2
    err = capsys.readouterr().err.strip()
    assert err == (f"piezoctl: error: --set: field {field}: {value} s is not before the end "
                   "of the run (experiment.duration = 5 s)"), err
    assert not out.exists()


def test_checked_plant_is_relative_to_the_controller_file(tmp_path, monkeypatch, capsys):
    from piezoctl.laws.controller import design_record

    (tmp_path / "plants").mkdir()
    shutil.copy(CFG / "plants" / "paper.toml", tmp_path / "plants" / "mine.toml")
    monkeypatch.chdir(tmp_path)
    assert main(["design", "--plant", "plants/mine.toml", "--out", "ctrl/c.toml",
                 "--force"]) == 0  # the paper poles fail the box check: written anyway
    capsys.readouterr()
    doc = tomllib.loads((tmp_path / "ctrl" / "c.toml").read_text())
    assert doc["controller"]["nominal_plant"] == "../plants/mine.toml"
    assert doc["checked"]["plant"] == "../plants/mine.toml"
    monkeypatch.chdir(tmp_path / "plants")  # from elsewhere it names the same file
    rec = design_record(tmp_path / "ctrl" / "c.toml")
    assert Path(rec["plant"]).resolve() == (tmp_path / "plants" / "mine.toml").resolve()
