"""The paper's case studies (piezoctl.analysis.casestudies): every experiment file loads and runs,
and short runs show the physics each case is about. `piezoctl report --only` writes a
claims table. Durations are shortened with dataclasses.replace to keep CI time low."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from piezoctl.analysis import casestudies as cs
from piezoctl.analysis.casestudies import evaluate as cs_eval
from piezoctl.cli import main
from piezoctl.engines.sim import simulate
from piezoctl_core.config import config_dir
from piezoctl_core.experiment import Experiment

EXPERIMENTS = sorted(p.stem for p in (config_dir() / "experiments").glob("*.toml")
                     if p.stem.startswith(("fig", "hysteresis_")))


def short(name: str, duration: float, **changes) -> Experiment:
    return replace(Experiment.load(name), duration=duration, **changes)


def test_every_case_experiment_exists():
    for c in cs.CASES:
        for run in c.runs:
            assert run.experiment in EXPERIMENTS, run.experiment
    assert len(EXPERIMENTS) == 23


@pytest.mark.parametrize("name", EXPERIMENTS)
def test_experiment_loads_and_runs(name):
    exp = Experiment.load(name)
    if exp.analysis is not None:
        b = cs.bode_data(exp)
        assert np.all(np.isfinite(b["H_r"])) and np.all(np.isfinite(b["H_F"]))
        return
    res = simulate(replace(exp, duration=0.02))
    assert res.metrics["n_samples"] == 200
    assert res.metrics["n_faults"] == 0
    assert np.all(np.isfinite(res.log["y"]))


def test_open_loop_is_zero_output():
    res = simulate(short("fig15_initial_velocity_uncontrolled", 0.05))
    assert np.all(res.log["u"] == 0.0) and np.all(res.log["status"] == 0)


def test_free_vibration_decays_at_the_beam_frequency():
    """u = 0 after an initial tip velocity: rings at sqrt(k/m)/2pi = 36.7 Hz (coupled modes
    36.5/37.7 Hz) and decays (passive shunt damping, ~5 1/s measured)."""
    res = simulate(short("fig05_free_vibration", 0.5))
    osc = cs.oscillation(res.log["t"], res.log["y"])
    assert osc["freq_hz"] == pytest.approx(math.sqrt(24.520 / 4.6056e-4) / (2 * math.pi), rel=0.03)
    assert 2.0 < osc["decay_rate_1_s"] < 20.0
    # Table 1 at this amplitude: f(Q) is a straight line (no loop at all)
    f = cs.hysteresis_voltage("paper", res.log["Q"])
    assert cs.loop_width_at_zero(res.log["Q"], f) < 1e-6 * max(np.max(np.abs(f)), 1e-30) + 1e-12


def test_strong_hysteresis_loop_is_wide():
    """strong_pzt: loop width >= 10 % of the voltage a 10 um stroke needs (13.7 % designed);
    Table 1: no loop at that charge."""
    Q10, V10 = cs.stroke_charge_voltage("paper_strong")
    assert Q10 == pytest.approx(2.196e-6, rel=1e-3) and V10 == pytest.approx(8.867, rel=1e-3)
    strong = cs.quasi_static_loop("paper_strong", Q10)
    assert strong["width_V"] / V10 >= 0.10
    assert strong["width_V"] / V10 == pytest.approx(0.137, abs=0.005)
    assert cs.quasi_static_loop("paper", Q10)["width_V"] < 1e-9
    # and in free vibration the loop opens once the charge passes the slip charges
    res = simulate(short("fig05_free_vibration", 0.15, plant="paper_strong",
                         x0=(0.0, cs.FIG05_LARGE_QDOT, 0.0, 0.0)))
    f = cs.hysteresis_voltage("paper_strong", res.log["Q"])
    assert cs.loop_width_at_zero(res.log["Q"], f) > 0.1 * np.max(np.abs(f))


def test_paper_strong_has_the_paper_linear_part():
    from piezoctl_core.plant import PlantParams

    a, b = PlantParams.from_preset("paper"), PlantParams.from_preset("paper_strong")
    for k in ("m", "g", "k", "k1", "k2", "k3", "L", "R", "phi_l"):
        assert getattr(a, k) == getattr(b, k)
    assert b.hysteresis_preset == "strong_pzt"


def _step_dist(name: str, **changes) -> Experiment:
    """The Section 4.2 case compressed: step at 0.02 s, disturbance at 0.8 s, 1.6 s (the full
    5 s case is in the report: ICSMC -0.18 nm after, CSMC -120 nm)."""
    exp = Experiment.load(name)
    return replace(exp, duration=1.6, reference=replace(exp.reference, t0=0.02),
                   disturbance={"kind": "step", "t0": 0.8, "amplitude": 1e-5}, **changes)


def test_csmc_keeps_an_offset_under_the_step_disturbance_icsmc_does_not():
    cs_log = simulate(_step_dist("fig09_csmc_step_disturbance")).log
    ic_log = simulate(_step_dist("fig11_12_icsmc")).log
    csmc_after = cs_eval._mean_err(cs_log, 1.4, 1.6)
    icsmc_after = cs_eval._mean_err(ic_log, 1.4, 1.6)
    assert csmc_after == pytest.approx(-120e-9, rel=0.05)  # constant, tip past the reference
    assert abs(cs_eval._mean_err(cs_log, 0.6, 0.8)) < 10e-9
    # the ICSMC's integral removes it, with the slowest sliding pole (-4 rad/s): the error
    # shrinks ~exp(-4 * 0.4) = 0.2 between these windows, while the CSMC's stays put
    assert abs(icsmc_after) < 0.5 * abs(csmc_after)
    assert abs(cs_eval._mean_err(ic_log, 1.5, 1.6)) < 0.4 * abs(cs_eval._mean_err(ic_log, 1.1, 1.2))
    assert cs_eval._mean_err(cs_log, 1.5, 1.6) == pytest.approx(cs_eval._mean_err(cs_log, 1.1, 1.2),
                                                           rel=0.02)


def test_csmc_literal_step_saturates_briefly_without_chattering():
    """Fig. 10 is not reproduced: the paper-literal step is at the 80 V rail ~0.4 ms."""
    exp = short("fig10_csmc_saturated", 0.4)
    res = simulate(exp)
    assert 0 < res.metrics["time_at_limit_s"] < 2e-3
    assert cs.rail_switches(res.log["u"], 80.0) == 0
    late = cs.window(res.log, 0.2, 0.4)
    assert np.max(np.abs(np.diff(res.log["u"][late]))) < 1.0


def test_ivsc_and_icsmc_jump_alike_at_the_step():
    """Figs. 11-12 not reproduced with Table 4: both jump by ~3 V at the step."""
    d = {}
    for k in ("ivsc", "icsmc"):
        res = simulate(short(f"fig11_12_{k}", 0.2))
        d[k] = cs.du_metrics(res.log, 0.09, 0.2)[0]
    assert d["ivsc"] == pytest.approx(3.02, abs=0.05)
    assert d["icsmc"] == pytest.approx(3.27, abs=0.05)
    assert d["ivsc"] / d["icsmc"] < 2.0


def test_fhat_on_the_strong_preset():
    """What actually happens: fhat reduces the 1 Hz sine error on strong_pzt, but only by a
    few % (the -4 rad/s sliding lag dominates); on table1 it changes < 0.5 %."""
    rms = {}
    for name in ("hysteresis_strong_icsmc", "hysteresis_strong_icsmc_nofhat",
                 "hysteresis_paper_icsmc", "hysteresis_paper_icsmc_nofhat"):
        res = simulate(short(name, 2.0))
        rms[name] = cs.sine_errors(res)["rms_err_m"]
    strong = rms["hysteresis_strong_icsmc_nofhat"] / rms["hysteresis_strong_icsmc"]
    paper = rms["hysteresis_paper_icsmc_nofhat"] / rms["hysteresis_paper_icsmc"]
    assert 1.01 < strong < 1.05
    assert abs(paper - 1.0) < 0.005


def test_lqr_fig8_has_the_icsmc_peak_voltage():
    from piezoctl.analysis.design import lqr_design
    from piezoctl.laws.baselines import LqrParams
    from piezoctl_core.plant import PlantParams

    p = LqrParams.from_toml("lqr_fig8", 1e-4)
    K = lqr_design(PlantParams.from_preset("paper"), p.q, p.r)
    np.testing.assert_allclose(p.k, K, rtol=1e-6)
    peaks = [simulate(short(f"fig08_sine_lqr_vs_icsmc_{c}", 0.6)).metrics["peak_abs_u_V"]
             for c in ("icsmc", "lqr")]
    assert peaks[1] == pytest.approx(peaks[0], rel=0.02)


def test_bode_of_the_sliding_dynamics(tmp_path):
    assert main(["sim", "fig07_bode", "--out", str(tmp_path)]) == 0
    for f in ("bode.png", "bode.csv", "metrics.json"):
        assert (tmp_path / f).is_file()
    m = cs.bode_metrics(cs.bode_data(Experiment.load("fig07_bode")))
    assert abs(m["signal_gain_fmin_dB"]) < 0.01  # unit DC gain (integral action)
    assert m["signal_gain_fmax_dB"] < -100
    assert m["disturbance_lowf_slope_dB_per_dec"] == pytest.approx(20.0, abs=0.5)  # zero at 0
    assert m["slowest_pole_rad_s"] == pytest.approx(4.0, rel=1e-3)


def test_report_only_writes_a_claims_table(tmp_path, capsys):
    out = tmp_path / "rep"
    assert main(["report", "--out", str(out), "--quiet", "--only", "fig07_bode",
                 "robust_table5"]) == 0
    text = (out / "report.md").read_text()
    assert "| # | Figure | Claim (quoted from the paper) | Measured | Verdict | Why |" in text
    assert "low-pass" in text and "**not reproduced**" in text
    assert (out / "figures" / "fig07_bode.png").is_file()
    assert (out / "figures" / "robust_table5.png").is_file()
    assert "64 of 256 corners unstable" in text
    assert main(["report", "--out", str(out), "--only", "nope"]) == 2


def test_report_unknown_case_lists_names(capsys):
    with pytest.raises(KeyError):
        cs.case("nope")
    assert Path(cs.__file__).parent.name == "casestudies"
