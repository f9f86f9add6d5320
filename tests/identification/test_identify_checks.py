"""``piezoctl identify`` says when the data cannot identify (issue 18, point 9): large
standard errors, a closed-loop run, a narrowband excitation give one warning line each (in
the output, identify.md and identify.json), ``--strict`` refuses (exit 2, no plant file),
and the validation fit is always printed. ``--set controller.drive.*`` reaches the drive.
On 6cf3520 the closed-loop step run below gave a plant file and no word."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from piezoctl.analysis.identify_checks import BAND_DB, REL_SE_MAX, data_warnings, excitation_band
from piezoctl.cli import main
from piezoctl.logs.recorder import read_log

from tests.identification.drives import drive_experiment

BIN = Path(sys.executable).parent


def _piezoctl(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([str(BIN / "piezoctl"), *args], cwd=cwd, capture_output=True,
                          text=True, timeout=300)


@pytest.fixture(scope="module")
def step_run(tmp_path_factory) -> Path:
    """The paper's closed-loop step (ICSMC, noise-free sim), 2 s."""
    cwd = tmp_path_factory.mktemp("step")
    r = _piezoctl("sim", "paper_step_disturbance", "--duration", "2", "--out", "step", "-q",
                  cwd=cwd)
    assert r.returncode == 0, r.stderr
    return cwd


def test_closed_loop_step_run_warns_one_line_per_problem(step_run):
    cwd = step_run
    r = _piezoctl("identify", "step", "--out", "step.toml", "--report", "rep", cwd=cwd)
    assert r.returncode == 0, r.stderr
    warn = [ln for ln in r.stdout.splitlines() if ln.startswith("warning: ")]
    se = [w for w in warn if "standard error" in w and f"(above {100 * REL_SE_MAX:g} %)" in w]
    assert se, r.stdout  # at least one combination the data do not determine
    assert any("recorded in closed loop (controller 'icsmc_paper', kind icsmc)" in w
               for w in warn), r.stdout
    assert any(w.startswith("warning: narrowband excitation:") for w in warn), r.stdout
    # the validation fit is printed even without --validate, and says it is not held out
    assert "validation fit y " in r.stdout and "(a fitting run, not held out" in r.stdout
    summary = json.loads((cwd / "rep" / "identify.json").read_text())
    assert [f"warning: {w}" for w in summary["warnings"]] == warn
    md = (cwd / "rep" / "identify.md").read_text()
    for w in summary["warnings"]:
        assert f"- {w}" in md
    assert (cwd / "step.toml").is_file()  # warnings only: the plant is written


def test_strict_refuses_with_exit_2_and_writes_nothing(step_run):
    cwd = step_run
    r = _piezoctl("identify", "step", "--out", "strict.toml", "--strict", cwd=cwd)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert lines and all(ln.startswith("piezoctl identify: refused (--strict): ") for ln in lines)
    assert "Traceback" not in r.stderr
    assert not (cwd / "strict.toml").exists()


def test_broadband_open_loop_chirp_warns_nothing_also_under_strict(tmp_path):
    exp = drive_experiment(tmp_path, "chirp", "euler_bernoulli",
                           'kind = "chirp"\nsweep = "log"\namplitude = 2.0\nf0 = 2.0\n'
                           'f1 = 200.0\nsweep_time = 3.0\n', 3.0)
    assert main(["sim", str(exp), "--out", str(tmp_path / "run"), "-q"]) == 0
    r = _piezoctl("identify", "run", "--out", "b.toml", "--strict", "--no-hysteresis",
                  cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "warning" not in r.stdout and "validation fit y 9" in r.stdout


def test_narrowband_open_loop_drive_is_flagged(tmp_path):
    """A 20 Hz sine drive in open loop: no closed-loop warning, but narrowband."""
    exp = drive_experiment(tmp_path, "sine", "euler_bernoulli",
                           'kind = "multisine"\namplitude = 2.0\nf_min = 20.0\nf_max = 20.0\n'
                           'period = 0.05\n', 1.0)
    assert main(["sim", str(exp), "--out", str(tmp_path / "run"), "-q"]) == 0
    log = read_log(tmp_path / "run" / "log.csv")
    lo, hi = excitation_band(log["u"], 1e-4)
    assert (lo, hi) == (19.0, 21.0)  # the 20 Hz line and the Hann window's leakage
    combos = {"g/m": (2.0, 0.0), "k/m": (3.0e4, 0.0), "phi*k1/m": (-2e5, 0.0), "L": (76.0, 0.0),
              "R": (3e3, 0.0), "k2": (4e6, 0.0), "k3/phi": (-6e3, 0.0)}
    run = {"t": log["t"], "u": log["u"], "source": str(tmp_path / "run" / "log.csv")}
    w = data_warnings(combos, [run])
    assert len(w) == 1 and w[0].startswith(f"narrowband excitation: u is within {BAND_DB:g} dB")
    assert "over 19-21 Hz only" in w[0]
    # no excitation at all
    assert data_warnings(combos, [{**run, "u": np.zeros_like(log["u"])}]) == [
        "no excitation: u does not vary in any run"]


def test_relative_standard_error_threshold():
    base = {"g/m": (2.0, 0.0), "k/m": (3.0e4, 0.0), "phi*k1/m": (-2e5, 0.0), "L": (76.0, 0.0),
            "R": (3e3, 0.0), "k2": (4e6, 0.0), "k3/phi": (-6e3, 0.0)}
    t = np.arange(20000) * 1e-4
    run = {"t": t, "u": np.sin(2 * np.pi * 2 * (10 ** (t / 2)) * t), "source": "x/log.csv"}
    ok = {**base, "R": (3e3, 0.049 * 3e3)}
    bad = {**base, "R": (3e3, 0.051 * 3e3)}
    assert not any("standard error" in w for w in data_warnings(ok, [run]))
    assert [w for w in data_warnings(bad, [run]) if "standard error" in w] == [
        "R: standard error 5.1 % of the value (above 5 %): the data do not determine it"]


# ------------------------------------------------------------- --set reaches the drive


def test_set_reaches_the_drive_amplitude_and_is_validated(tmp_path):
    base = _piezoctl("sim", "identify_chirp", "--duration", "0.3", "--out", "a", "-q",
                     cwd=tmp_path)
    half = _piezoctl("sim", "identify_chirp", "--duration", "0.3", "--out", "b", "-q", "--set",
                     "controller.drive.amplitude=1.0", cwd=tmp_path)
    assert base.returncode == 0 and half.returncode == 0, (base.stderr, half.stderr)
    ua, ub = read_log(tmp_path / "a" / "log.csv")["u"], read_log(tmp_path / "b" / "log.csv")["u"]
    assert np.max(np.abs(ua)) > 1.0
    np.testing.assert_array_equal(2.0 * ub, ua)  # A sin(phi): halving A is exact
    # the same through the host loop (inproc bench)
    run = _piezoctl("run", "identify_chirp", "--transport", "inproc", "--duration", "0.3",
                    "--out", "c", "-q", "--set", "controller.drive.amplitude=1.0", cwd=tmp_path)
    assert run.returncode == 0, run.stderr
    np.testing.assert_array_equal(read_log(tmp_path / "c" / "log.csv")["u"], ub)
    for setting, field in (("controller.drive.amplitud=1", "controller.drive.amplitud"),
                           ("controller.drive.amplitude=200", "controller.drive.amplitude"),
                           ("controller.drive.amplitude=big", "controller.drive.amplitude")):
        r = _piezoctl("sim", "identify_chirp", "--duration", "0.1", "--out", "x", "-q",
                      "--set", setting, cwd=tmp_path)
        assert r.returncode == 2, (setting, r.stdout, r.stderr)
        err = r.stderr.strip().splitlines()
        assert len(err) == 1 and field in err[0] and "drive_chirp.toml" in err[0], err
    r = _piezoctl("sim", "paper_step_disturbance", "--duration", "0.1", "--out", "x", "-q",
                  "--set", "controller.drive.amplitude=1", cwd=tmp_path)
    assert r.returncode == 2 and "has no drive" in r.stderr, r.stderr
