"""The design model of the 3-mode beam (issue 22): mode 1 with the higher modes' static
(residual) compliance, and the design made on it, shipped and run through the CLI.

The one-mode design on paper_strong_3modes missed the tracking goals (0.760 % at 1 Hz,
5.74 % at 10 Hz, docs/frf.md): the higher modes add +5.8 % / +0.8 % of static tip (of the
opposite sign) that the one-mode inverse lacks. The design model
(config/plants/paper_strong_3modes_design.toml) has the beam's static gains; the design on
it (icsmc_bench_strong_3modes_ff, observer strong_kalman_3modes) meets the goals.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from piezoctl.analysis.design.residual import design_plant_toml
from piezoctl_core.config import resolve_preset
from piezoctl_core.plant import PlantParams
from piezoctl_core.plant_model import linear_model, modal_linear_model, residual_design_params

PIEZOCTL = str(Path(sys.executable).with_name("piezoctl"))


def _dc(A: np.ndarray, B: np.ndarray, C: np.ndarray) -> np.ndarray:
    return (-C @ np.linalg.solve(A, B)).ravel()


def test_design_model_has_the_beams_static_gains():
    p = PlantParams.from_preset("paper_strong_3modes")
    d = residual_design_params(p)
    assert d.modes == () and (d.m, d.g, d.k, d.k2, d.L, d.R, d.phi_l) == (
        p.m, p.g, p.k, p.k2, p.L, p.R, p.phi_l)
    A, B, _, C = modal_linear_model(p)
    Ad, Bd, _ = linear_model(d)
    Cd = np.zeros((2, 4))
    Cd[0, 0], Cd[1, 2] = d.phi_l, 1.0
    beam, model = _dc(A, B, C), _dc(Ad, Bd, Cd)
    np.testing.assert_allclose(model, beam, rtol=1e-12)  # tip/V and Q/V at DC
    A1, B1, _ = linear_model(p)  # mode 1 alone: 6.6 % too much static tip per volt
    assert _dc(A1, B1, Cd)[0] / beam[0] == pytest.approx(1.0706, abs=1e-3)
    assert d.k1 / p.k1 == pytest.approx(0.93395, abs=1e-5)


def test_one_mode_plant_is_its_own_design_model():
    p = PlantParams.from_preset("paper_strong")
    assert residual_design_params(p) is p
    with pytest.raises(ValueError, match="no \\[modes\\]"):
        design_plant_toml("paper_strong", "x")


def test_shipped_design_model_is_generated():
    text = design_plant_toml("paper_strong_3modes", "paper_strong_3modes_design")
    shipped = resolve_preset("plants", "paper_strong_3modes_design").read_text()
    assert shipped == text


def test_residual_command_refuses_a_one_mode_plant(tmp_path):
    out = tmp_path / "x.toml"
    res = subprocess.run([sys.executable, "-m", "piezoctl.analysis.design.residual",
                          "paper_strong", "--out", str(out)], capture_output=True, text=True,
                         timeout=60)
    assert res.returncode == 2 and not out.exists()
    assert res.stderr.count("\n") == 1 and "paper_strong" in res.stderr


def _last_period_error(run_dir: Path, f: float) -> float:
    log = np.genfromtxt(run_dir / "log.csv", delimiter=",", names=True)
    tail = log["t"] >= log["t"][-1] - 1.0 / f + 1e-9
    return float(np.max(np.abs((log["r"] - log["y"])[tail]))) / 1e-5


@pytest.mark.parametrize(("f", "goal", "measured"), [(1, 0.002, 0.00110),
                                                     (10, 0.005, 0.00182)])
def test_shipped_tracking_meets_the_goal_on_the_realistic_bench(tmp_path, f, goal, measured):
    """piezoctl run track_sine_{1,10}hz_strong_3modes --transport inproc --bench realistic
    (the experiment's observer strong_kalman_3modes): the goal met (measured 0.110 % and
    0.182 %); the one-mode design on the same beam and bench misses it (0.760 %, 5.74 %)."""
    out = tmp_path / "run"
    res = subprocess.run([PIEZOCTL, "run", f"track_sine_{f}hz_strong_3modes", "--transport",
                          "inproc", "--bench", "realistic", "--out", str(out)],
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    err = _last_period_error(out, f)
    assert err <= goal
    assert err == pytest.approx(measured, abs=1e-5)
    old = tmp_path / "old"
    res = subprocess.run([PIEZOCTL, "run", f"track_sine_{f}hz_strong_3modes", "--transport",
                          "inproc", "--bench", "realistic", "--observer", "strong_kalman",
                          "--set", "experiment.controller=icsmc_bench_strong_ff",
                          "--out", str(old)], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    assert _last_period_error(old, f) > 3 * goal
