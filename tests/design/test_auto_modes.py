"""``design --auto`` on a beam with higher modes (issue 22 point 1): the search designs on
the beam's design model (mode 1 with the residual modes' static compliance) and keeps only
candidates whose loop with every mode is stable at every corner (and at the rest states
of +-10 um), so what it writes passes the modal check.

Before (8e7f357) the search saw mode 1 alone: on euler_bernoulli_3modes every candidate it
liked spilled over on mode 2, and ``design --auto`` found nothing (exit 1; 0 of 288
candidates feasible with the default budget).
"""

from __future__ import annotations

import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest
from piezoctl.laws.controller import load_controller
from piezoctl.observer import load_observer_design
from piezoctl_core.plant import PlantParams
from piezoctl_core.plant_model import residual_design_params

PIEZOCTL = str(Path(sys.executable).with_name("piezoctl"))


@pytest.fixture(scope="module")
def eb3_auto(tmp_path_factory):
    """One short search: 4 corners (m, k ±10 %), 2 generations of 4 x 5 (96 candidates)."""
    tmp = tmp_path_factory.mktemp("auto_modes")
    res = subprocess.run([PIEZOCTL, "design", "--auto", "--plant", "euler_bernoulli_3modes",
                          "--box", "m=0.1,k=0.1", "--budget", "2", "--popsize", "4",
                          "--seed", "1", "--out", "eb3.toml"], capture_output=True, text=True,
                         timeout=600, cwd=tmp)
    return res, tmp / "eb3.toml"


def test_auto_on_3_modes_writes_a_design_stable_with_every_mode(eb3_auto):
    res, out = eb3_auto
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr
    assert "design model of euler_bernoulli_3modes (3 modes): mode 1 with the static " \
        "compliance of modes 2..3 (k1 x 0.93395, k3 x 1.22889" in res.stdout
    assert "the loop with every mode of the beam < 1 at every corner" in res.stdout
    line = next(s for s in res.stdout.splitlines() if s.startswith("check at"))
    assert ": ok (4/4 corners" in line and "in the linearized loop: stable" in line
    checked = tomllib.loads(out.read_text())["checked"]
    assert checked["modes"] == 3 and checked["plant"] == "euler_bernoulli_3modes"
    assert checked["worst_modal_spectral_radius"] < 1.0
    assert checked["verdict"] == "ok"
    # the file loads ([checked] modes was refused by the preset reader before)
    ctrl = load_controller(out, 1e-4)
    design = residual_design_params(PlantParams.from_preset("euler_bernoulli_3modes"))
    assert ctrl.params.phi_l == design.phi_l


def test_auto_search_table_has_the_modal_radius(eb3_auto):
    res, _ = eb3_auto
    head = next(s for s in res.stdout.splitlines() if s.lstrip().startswith("bandwidth"))
    assert "rho modes" in head
    chosen = next(s for s in res.stdout.splitlines() if s.endswith("<- chosen"))
    assert float(chosen.split()[-3]) < 1.0  # its loop with every mode


def test_feedforward_and_observer_on_a_modes_plant_use_its_design_model(tmp_path):
    """A feedforward model or an observer plant with [modes]: the one-mode inverse and the
    observer of its design model (what config/plants/paper_strong_3modes_design.toml holds),
    so ``design --auto --plant paper_strong_3modes --feedforward`` writes a usable file."""
    shipped = Path(__file__).resolve().parents[2] / "config/controllers/icsmc_bench_strong_3modes_ff.toml"
    text = shipped.read_text().replace('model = "paper_strong_3modes_design"',
                                       'model = "paper_strong_3modes"')
    f = tmp_path / "ff.toml"
    f.write_text(text)
    got = load_controller(f, 1e-4).params.model
    want = load_controller(shipped, 1e-4).params.model
    assert (got.k1, got.k3, got.k, got.m) == pytest.approx((want.k1, want.k3, want.k, want.m),
                                                           rel=1e-9)
    obs = tmp_path / "obs.toml"
    base = shipped.parents[1] / "observers/strong_kalman_3modes.toml"
    obs.write_text(base.read_text().replace('plant = "paper_strong_3modes_design"',
                                            'plant = "paper_strong_3modes"'))
    np.testing.assert_allclose(load_observer_design(obs, 1e-4).L,
                               load_observer_design("strong_kalman_3modes", 1e-4).L, rtol=1e-9)
