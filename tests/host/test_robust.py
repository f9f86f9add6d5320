"""Robustness over the ±10 % box: the paper's Table 5 design is fragile, the shipped
redesign is not, and it tracks a sinusoid better."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from piezoctl.analysis.robust import analyse
from piezoctl.cli import main
from piezoctl.engines.sim import simulate
from piezoctl_core.experiment import Experiment, Reference
from piezoctl_emulator.presets import load_plant

STEP = replace(Experiment.load("paper_step_disturbance"), duration=0.6,
               disturbance={"kind": "none"}, reference=Reference("step", 1e-5, 0.1))


def test_table5_design_is_unstable_at_some_corners():
    res = analyse("icsmc_paper", "paper", nonlinear=False)
    bad = {c.index for c in res.corners if not c.linear_stable}
    assert 0 < len(bad) < 256
    # docs/paper-notes.md §5: k -10 % alone or k1 +10 % alone destabilise; those corners are
    # among the unstable ones (corner bits: m g k k1 L R k2 k3, 1 = +10 %)
    by_label = {c.label(): c for c in res.corners}
    assert not by_label["m- g- k- k1+ L- R- k2- k3-"].linear_stable
    assert by_label["m+ g+ k+ k1- L+ R+ k2+ k3+"].linear_stable


def test_unstable_corner_limit_cycles_at_the_rails():
    """The nonlinear loop confirms the linear verdict: at k -10 %, k1 +10 % the loop
    oscillates (period ~1 s) between the rails with a tip error ~10x the step, while at the
    nominal plant it settles."""
    nominal, hyst = load_plant("paper")
    exp = replace(STEP, duration=3.0)
    bad = replace(nominal, k=0.9 * nominal.k, k1=1.1 * nominal.k1)
    tail = slice(-15000, None)  # the last 1.5 s
    for params, unstable in ((bad, True), (nominal, False)):
        log = simulate(exp, plant=(params, hyst.copy())).log
        u, e = log["u"][tail], (log["r"] - log["y"])[tail]
        if unstable:
            assert np.max(u) == pytest.approx(80.0) and np.min(u) == pytest.approx(-80.0)
            assert np.max(np.abs(e)) > 5e-5
        else:
            assert np.max(np.abs(u)) < 20.0 and np.max(np.abs(e)) < 2e-7


def test_robust_preset_stable_at_every_corner_linear_and_nonlinear():
    res = analyse("icsmc_robust", "paper", experiment=STEP, nonlinear=True)
    assert res.n_unstable == 0, res.table()
    assert max(c.spectral_radius for c in res.corners) < 0.9999
    assert all(c.nonlinear_stable for c in res.corners)


def test_euler_bernoulli_design_stable_at_every_corner():
    res = analyse("icsmc_euler_bernoulli", "euler_bernoulli", nonlinear=False)
    assert res.n_unstable == 0


def test_redesign_tracks_a_sine_clearly_better():
    """The Table 5 manifold's -4 rad/s pole lags a 1 Hz sine badly (error ~ omega/4);
    the redesign (slowest pole -40 rad/s) must cut the RMS error at least 3x."""
    errs = {}
    for c in ("icsmc_paper", "icsmc_robust"):
        log = simulate(Experiment.load(f"sine_{c}")).log
        last = log["t"] >= 2.0
        errs[c] = float(np.sqrt(np.mean((log["r"] - log["y"])[last] ** 2)))
        assert np.max(np.abs(log["u"])) <= 80.0
    assert errs["icsmc_robust"] < errs["icsmc_paper"] / 3, errs


def test_cli_exit_code_reflects_stability(tmp_path, capsys):
    assert main(["robust", "icsmc_paper", "--linear-only", "--quiet",
                 "--out", str(tmp_path / "a")]) == 6  # EXIT_UNSTABLE
    assert "unstable: #" in capsys.readouterr().out
    assert (tmp_path / "a" / "robust.png").exists()
    assert main(["robust", "icsmc_robust", "--linear-only", "--quiet",
                 "--out", str(tmp_path / "b")]) == 0
