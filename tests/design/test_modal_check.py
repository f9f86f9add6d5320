"""The design check and robust's linearized loop with the beam's higher modes (issue 22.3):
the law designed on mode 1, the plant with every mode (spillover), the filter stage in the
loop, the box scaling every mode; single-mode plants unchanged.

icsmc_euler_bernoulli (poles -40, -200, -1500, -2000 rad/s, checked ok on euler_bernoulli)
is unstable on euler_bernoulli_3modes: its closed loop has a pole outside the unit circle
at mode 2 (163 Hz at the worst corner, spectral radius 1.0137), and the nonlinear run rails at 80 V. Before
issue 22.3 both checks passed it (mode 1 only).
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from piezoctl.analysis.frf import FrfResult, model_response
from piezoctl.analysis.robust import (
    analyse,
    closed_loop_matrix,
    corner_plant,
    filter_state_space,
    modal_closed_loop_matrix,
)
from piezoctl.exitcodes import EXIT_OK, EXIT_UNSTABLE
from piezoctl.laws.filters import chain_response, lowpass, notch
from piezoctl.logs.frf_csv import write_frf_csv
from piezoctl_core.plant import PlantParams
from piezoctl_emulator.presets import load_plant

PIEZOCTL = str(Path(sys.executable).with_name("piezoctl"))
EB_POLES = "--poles=-40,-200,-1500,-2000"


def _cli(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([PIEZOCTL, *args], capture_output=True, text=True, timeout=300,
                          cwd=cwd)


def test_modal_matrix_is_the_one_mode_matrix_on_one_mode():
    p = PlantParams.from_preset("paper")
    A, B, _ = p.linear_model()
    Jx, Jz = np.array([-3e6, -2e3, 4e7, 5e2]), 7e3
    for d in (0, 1, 2):
        np.testing.assert_array_equal(
            modal_closed_loop_matrix(A, B, 1e-4, np.eye(4), p.phi_l, Jx, Jz, d),
            closed_loop_matrix(A, B, 1e-4, p.phi_l, Jx, Jz, d))


def test_filter_state_space_is_the_chain():
    fs = 1e4
    secs = [notch(226.5, fs, 45.3), lowpass(900.0, fs), notch(631.3, fs, 126.3)]
    Af, Bf, Cf, Df = filter_state_space(secs)
    f = np.array([10.0, 226.5, 400.0, 631.3, 2000.0])
    z = np.exp(2j * np.pi * f / fs)
    ss = np.array([Cf @ np.linalg.solve(zi * np.eye(len(Bf)) - Af, Bf) + Df for zi in z])
    np.testing.assert_allclose(ss, chain_response(secs, f, fs), rtol=1e-9, atol=1e-12)


def test_box_scales_every_mode():
    p = PlantParams.from_preset("euler_bernoulli_3modes")
    c = corner_plant(p, {"m": 0.9, "k": 1.1, "g": 1.1, "k1": 0.9, "k3": 1.1})
    for md, mc in zip(p.modes, c.modes, strict=True):
        assert mc.natural_frequency_hz == pytest.approx(
            md.natural_frequency_hz * math.sqrt(1.1 / 0.9), rel=1e-12)
        assert (mc.g, mc.k1, mc.k3, mc.phi_l) == pytest.approx(
            (md.g * 1.1, md.k1 * 0.9, md.k3 * 1.1, md.phi_l), rel=1e-12)


@pytest.mark.parametrize(("ctrl", "plant", "delay", "rho"), [
    ("icsmc_paper", "paper", 0, 1.005572283241839),
    ("icsmc_strong", "paper_strong", 0, 1.0055749315880542),
    ("icsmc_bench_strong_ff_notch", "paper_strong", 1, 0.9982943984872011),
])
def test_one_mode_plants_unchanged(ctrl, plant, delay, rho):
    # the worst spectral radii of 805d35d (before the modal loop), to the last digit
    res = analyse(ctrl, plant, 0.1, nonlinear=False, delay=delay,
                  levels=(1e-5, -1e-5) if delay else ())
    assert max(c.spectral_radius for c in res.corners) == rho
    assert res.n_modes == 1 and res.worst_modal() is None
    assert all(math.isnan(c.modal_spectral_radius) for c in res.corners)
    assert "modes" not in res.table()


def test_filter_stage_is_in_the_modal_loop():
    res = analyse("icsmc_bench_strong_ff_notch", "paper_strong_3modes", {"k": 0.1},
                  nonlinear=False)
    assert (res.n_modes, res.filter_sections) == (3, 2)
    assert all(c.modal_spectral_radius < 1.0 for c in res.corners)


def test_design_check_one_mode_unchanged_cli(tmp_path):
    r = _cli("design", "--plant", "euler_bernoulli", EB_POLES, "--out", "eb.toml",
             cwd=tmp_path)
    assert r.returncode == EXIT_OK, r.stderr
    line = next(s for s in r.stdout.splitlines() if s.startswith("check at"))
    assert line == ("check at 10000 Hz, ±0.1 box: ok (256/256 corners with spectral radius "
                    "<= 1; worst 0.999852 = slowest pole 1.48 rad/s at m+ g- k+ k1- L+ R- "
                    "k2+ k3-; nominal 10 um step: ok)")
    assert "modes" not in (tmp_path / "eb.toml").read_text()


def test_design_check_flags_spillover_cli(tmp_path):
    r = _cli("design", "--plant", "euler_bernoulli_3modes", EB_POLES, "--out", "eb3.toml",
             cwd=tmp_path)
    assert r.returncode == 1, r.stdout
    assert not (tmp_path / "eb3.toml").exists()
    line = next(s for s in r.stdout.splitlines() if s.startswith("check at"))
    assert ": FAILED (0/256 corners" in line
    assert "the beam's 3 modes, no filter stage, in the linearized loop: UNSTABLE at 256 " \
        "corners, worst spectral radius 1.01476" in line  # the law on the design model
    assert "a higher mode spills over" in r.stdout


def test_robust_flags_spillover_cli(tmp_path):
    r = _cli("robust", "icsmc_euler_bernoulli", "--plant", "euler_bernoulli_3modes",
             "--out", "rob", "-q", cwd=tmp_path)
    assert r.returncode == EXIT_UNSTABLE, r.stdout + r.stderr
    modes = json.loads((tmp_path / "rob" / "robust.json").read_text())["modes"]
    assert modes["n_modes"] == 3 and modes["unstable_corners"] == 256
    assert modes["worst_spectral_radius"] == pytest.approx(1.01370, abs=1e-5)
    assert 150 < modes["worst_pole_hz"] < 200  # mode 2 (180 Hz nominal) spills over


def test_shipped_3modes_design_passes_on_the_beam_cli(tmp_path):
    r = _cli("robust", "icsmc_bench_strong_3modes_ff", "--plant", "paper_strong_3modes",
             "--out", "rob", "-q", cwd=tmp_path)
    assert r.returncode == EXIT_OK, r.stdout + r.stderr
    assert "256 corners: 256 ok" in r.stdout
    modes = json.loads((tmp_path / "rob" / "robust.json").read_text())["modes"]
    assert modes["unstable_corners"] == 0 and modes["worst_spectral_radius"] < 1.0


def test_design_check_has_the_notches_on_the_beam_cli(tmp_path):
    params, hyst = load_plant("paper_strong_3modes")
    f = np.arange(2.0, 700.0, 0.5)
    tip, q = model_response(params, hyst, f, 1e-4)
    one = np.ones_like(f)
    write_frf_csv(tmp_path / "frf.csv", FrfResult(f, tip, q, one, one, 11, 3, 2.0))
    r = _cli("design", "--plant", "paper_strong_3modes", "--poles=-4,-80,-1500,-2000",
             "--force", "--notch-from", "frf.csv", "--out", "n.toml", cwd=tmp_path)
    line = next(s for s in r.stdout.splitlines() if s.startswith("check at"))
    assert "the beam's 3 modes and the 2-section filter stage in the linearized loop" in line
    assert "the checks above ran with it, on every mode" in (tmp_path / "n.toml").read_text()


def test_noise_gains_with_the_modes():
    from piezoctl.analysis.design.noise import controller_noise_gains, load_bench, loop_matrices
    from piezoctl.laws.controller import load_controller
    from piezoctl.observer import load_observer_design
    from piezoctl_core.plant_model import modal_linear_model

    Ts = 1e-4
    bench = load_bench("realistic", "lockstep", None, 1e4)
    # one mode: the figures of 805d35d, to the last digit
    g1 = controller_noise_gains(lambda: load_controller("icsmc_bench_strong_ff", Ts),
                                "paper_strong", Ts, "strong_kalman", bench)
    assert (g1.u_rms_V, g1.spectral_radius) == (0.03926685959516714, 0.9962710164724046)
    # the modal form of a one-mode plant is the one-mode loop, bit for bit
    p = PlantParams.from_preset("paper_strong")
    A, B, _ = p.linear_model()
    Am, Bm, _, C = modal_linear_model(p)
    obs = load_observer_design("strong_kalman", Ts)
    Jx, Jz = np.array([-3e6, -2e3, 4e7, 5e2]), 7e3
    for d in (0, 1):
        F1, G1, _ = loop_matrices(A, B, p.phi_l, Ts, Jx, Jz, obs, 0.0, bench.devices, d)
        F2, G2, _ = loop_matrices(Am, Bm, p.phi_l, Ts, Jx, Jz, obs, 0.0, bench.devices, d,
                                  Cp=np.vstack([C, np.eye(4)[-1]]))
        np.testing.assert_array_equal(F1, F2)
        np.testing.assert_array_equal(G1, G2)
    # the beam: every mode in the noise loop (its radius is mode 3's damping, not mode 1's)
    g3 = controller_noise_gains(lambda: load_controller("icsmc_bench_strong_3modes_ff", Ts),
                                "paper_strong_3modes", Ts, "strong_kalman_3modes", bench)
    assert 0.9999 < g3.spectral_radius < 1.0
    assert g3.u_rms_V == pytest.approx(0.0397875, rel=1e-4)


def test_chain_matrix_with_the_modes_and_a_stage():
    from piezoctl.analysis.chain_linear import chain_matrix
    from piezoctl_core.plant_model import modal_linear_model

    p = PlantParams.from_preset("paper_strong")
    A, B, _ = p.linear_model()
    Am, Bm, _, C = modal_linear_model(p)
    rng = np.random.default_rng(1)
    oj = (rng.normal(size=(4, 4)), rng.normal(size=(4, 3)), 0.1 * rng.normal(size=(4, 4)),
          rng.normal(size=(4, 3)), rng.normal(size=4))
    Cm = np.zeros((3, 4))
    Cm[0, 0], Cm[1, 2], Cm[2, 3] = p.phi_l, 1.01, 1.0
    Cp = np.vstack([C[0], 1.01 * C[1], np.eye(4)[-1]])
    Jx, Jz = np.array([-3e6, -2e3, 4e7, 5e2]), 7e3
    for d in (0, 1):
        one = chain_matrix(A, B, 1e-4, p.phi_l, Cm, Jx, Jz, oj, 0.3, 1.02, d)
        np.testing.assert_array_equal(
            one, chain_matrix(Am, Bm, 1e-4, p.phi_l, Cp, Jx, Jz, oj, 0.3, 1.02, d))
        # a pass-through section adds two poles at 0 and changes nothing else
        ev = np.sort_complex(np.linalg.eigvals(chain_matrix(
            A, B, 1e-4, p.phi_l, Cm, Jx, Jz, oj, 0.3, 1.02, d, [(1.0, 0, 0, 0, 0)])))
        np.testing.assert_allclose(
            ev, np.sort_complex(np.r_[np.linalg.eigvals(one), 0.0, 0.0]), atol=1e-9)


def test_shipped_3modes_design_passes_the_chain_on_the_beam_cli(tmp_path):
    r = _cli("robust", "icsmc_bench_strong_3modes_ff", "--plant", "paper_strong_3modes",
             "--bench", "realistic", "--observer", "strong_kalman_3modes", "--out", "rob",
             "-q", cwd=tmp_path)
    assert r.returncode == EXIT_OK, r.stdout + r.stderr
    corners = json.loads((tmp_path / "rob" / "robust.json").read_text())["corners"]
    assert len(corners) == 256 and all(c["verdict"] == "ok" for c in corners)
    # the chain's radius is the beam's (modes 2, 3 barely damped: 0.99989..0.99996)
    assert all(0.9998 < c["spectral_radius"] < 1.0 for c in corners)
