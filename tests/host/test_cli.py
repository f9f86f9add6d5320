"""`piezoctl sim` end to end: files written, units, metrics, and clear config errors."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from piezoctl.cli import main
from piezoctl.exitcodes import EXIT_BROKEN_PIPE
from piezoctl.logs.recorder import read_log

SHORT = """
[experiment]
name = "short"
plant = "paper"
controller = "icsmc_paper"
duration = 0.3
rate_hz = 10000.0
[reference]
kind = "{kind}"
amplitude = 2.0e-6
t0 = 0.05
{extra}
[disturbance]
kind = "none"
"""


def write(tmp_path: Path, text: str, name: str = "exp.toml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


@pytest.mark.parametrize("kind,extra", [("step", ""), ("sine", "frequency = 5.0"),
                                        ("square", "frequency = 5.0")])
def test_sim_writes_log_metrics_plot(tmp_path, kind, extra, capsys):
    exp = write(tmp_path, SHORT.format(kind=kind, extra=extra))
    out = tmp_path / "out"
    assert main(["sim", str(exp), "--out", str(out), "--quiet"]) == 0
    log = read_log(out / "log.csv")
    for col in ("t", "r", "y", "u", "q", "qdot", "Q", "Qdot"):
        assert col in log
    assert len(log["t"]) == 3000
    assert log["t"][1] - log["t"][0] == pytest.approx(1e-4)
    assert np.max(np.abs(log["r"])) == pytest.approx(2e-6)  # metres, not micrometres
    np.testing.assert_allclose(log["y"], 0.09 * log["q"])
    m = json.loads((out / "metrics.json").read_text())
    for key in ("peak_abs_u_V", "max_abs_du_V", "total_variation_u_V", "rms_error_m",
                "peak_abs_error_m", "final_error_m", "time_at_limit_s"):
        assert key in m
    assert m["peak_abs_u_V"] == pytest.approx(np.max(np.abs(log["u"])))
    assert (out / "plot.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (out / "run.log").exists()
    assert "plot.png" in capsys.readouterr().out


@pytest.mark.parametrize("text,needle", [
    (SHORT.format(kind="sqare", extra=""),
     "field reference.kind: 'sqare' is not one of step, square, sine, zero"),
    (SHORT.format(kind="sine", extra=""), "field reference.frequency: missing"),
    (SHORT.format(kind="step", extra="").replace("duration = 0.3", "duration = -1"),
     "field experiment.duration: must be > 0, got -1.0"),
    (SHORT.format(kind="step", extra="").replace('plant = "paper"', 'plant = "papr"'),
     "field experiment.plant: no plants preset named 'papr' (available:"),
    (SHORT.format(kind="step", extra="").replace("rate_hz = 10000.0", 'rate_hz = "fast"'),
     "field experiment.rate_hz: must be a number, got 'fast'"),
    (SHORT.format(kind="step", extra="").replace('kind = "none"', 'kind = "gaussian"\nsigma = 1'),
     "field disturbance.sigma: unknown field"),
    ("[experiment\n", "invalid TOML"),
])
def test_invalid_experiment_names_file_field_and_allowed(tmp_path, capsys, text, needle):
    exp = write(tmp_path, text, "bad.toml")
    assert main(["sim", str(exp), "--out", str(tmp_path / "o"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert str(exp) in err and needle in err, err


def test_help_explains(tmp_path):
    out = subprocess.run([sys.executable, "-m", "piezoctl.cli", "sim", "--help"],
                         capture_output=True, text=True, check=True).stdout
    assert "log.csv" in out and "--out" in out and "--precision" in out


def test_output_into_a_closed_pipe_exits_quietly(tmp_path):
    # the reader has gone before the first byte is written (``piezoctl design ... | head``):
    # no traceback, exit 141 (argparse itself swallows the error for --help)
    r, w = os.pipe()
    os.close(r)
    try:
        proc = subprocess.run([sys.executable, "-m", "piezoctl.cli", "design", "--plant", "paper",
                               "--force", "--out", str(tmp_path / "c.toml")], stdout=w,
                              stderr=subprocess.PIPE, text=True, timeout=300)
    finally:
        os.close(w)
    assert "Traceback" not in proc.stderr and "BrokenPipeError" not in proc.stderr, proc.stderr
    assert proc.returncode == EXIT_BROKEN_PIPE
