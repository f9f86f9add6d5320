"""piezoctl identify on emulated runs of a plant it has not seen (euler_bernoulli,
noise-free): the identifiable combinations of eq. (8), the held-out fit, the plant file
accepted by sim/design/robust (docs/identification.md)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from piezoctl.analysis.identify import play, stop
from piezoctl.cli import main
from piezoctl_core.plant import load_plant_params

from tests.identification.drives import (
    drive_experiment,
    step_errors_on_the_true_plant,
    true_combinations,
)

DRIVES = {
    # 4 s log chirp 2 -> 200 Hz at 5 V (the fitting run)
    "fit": ('kind = "chirp"\nsweep = "log"\namplitude = 5.0\nf0 = 2.0\nf1 = 200.0\n'
            'sweep_time = 4.0\n', 4.0),
    # held out: a Schroeder multisine 1-150 Hz, never seen by the fit
    "held": ('kind = "multisine"\namplitude = 5.0\nf_min = 1.0\nf_max = 150.0\n'
             'period = 1.0\n', 2.0),
}


def _run(tmp: Path, name: str, plant: str) -> Path:
    exp = drive_experiment(tmp, name, plant, *DRIVES[name])
    out = tmp / f"run_{name}"
    assert main(["sim", str(exp), "--out", str(out), "-q"]) == 0
    return out


def test_stop_and_play_operators():
    D = np.array([0.0, 1.0, 3.0, 2.0, 0.0, -3.0, 0.0])
    np.testing.assert_allclose(stop(D, 1.0), [0, 1, 1, 0, -1, -1, 1])
    np.testing.assert_allclose(play(D, 1.0), D - stop(D, 1.0))


@pytest.fixture(scope="module")
def identified(tmp_path_factory) -> tuple[Path, dict]:
    tmp = tmp_path_factory.mktemp("ident")
    fit, held = _run(tmp, "fit", "euler_bernoulli"), _run(tmp, "held", "euler_bernoulli")
    out = tmp / "eb_id.toml"
    rc = main(["identify", str(fit), "--validate", str(held), "--out", str(out),
               "--report", str(tmp / "rep"), "--geometry", "euler_bernoulli"])
    assert rc == 0
    return out, json.loads((tmp / "rep" / "identify.json").read_text())


def test_identifiable_combinations_within_1_percent_noise_free(identified):
    _, summary = identified
    truth = true_combinations("euler_bernoulli")
    for k, want in truth.items():
        got = summary["combinations"][k]["value"]
        assert got == pytest.approx(want, rel=0.01), k


def test_held_out_fit_above_95_percent(identified):
    _, summary = identified
    assert summary["validation"]["fit_y"] >= 95.0
    assert summary["validation"]["fit_Q"] >= 95.0
    # an open-loop broadband chirp: nothing the data cannot identify (identify_checks)
    assert summary["warnings"] == []


def test_plant_file_is_accepted_and_full_set_matches_with_stated_inputs(identified):
    out, _ = identified
    p = load_plant_params(out)  # the one validating loader sim/design/robust use
    true = load_plant_params("euler_bernoulli")
    for k in ("m", "g", "k", "k1", "k3", "L", "R"):
        assert getattr(p, k) == pytest.approx(getattr(true, k), rel=0.01), k
    assert math.isfinite(p.natural_frequency_hz)


def test_bad_run_dir_is_one_line_exit_2(tmp_path: Path, capsys):
    (tmp_path / "r").mkdir()
    (tmp_path / "r" / "log.csv").write_text("t,u,y\n0,0,0\n")
    rc = main(["identify", str(tmp_path / "r"), "--out", str(tmp_path / "p.toml")])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1 and "missing" in err
    assert not (tmp_path / "p.toml").exists()


def test_design_on_identified_plant_tracks_on_the_true_plant(identified, tmp_path: Path):
    """design on the identified plant (its own 256-corner check must pass), then the paper's
    step on the TRUE euler_bernoulli plant: peak and rms error within 10 % of the design
    made from the true plant, |u| <= 80 V."""

    out, _ = identified
    ctrl = tmp_path / "ctrl_id.toml"
    rc = main(["design", "--plant", str(out), "--poles", "-40,-200,-1500,-2000",
               "--out", str(ctrl), "-q"])
    assert rc == 0
    errs = step_errors_on_the_true_plant(ctrl, skip=5000)
    assert errs["identified"][1] == pytest.approx(errs["true"][1], rel=0.10)
    assert errs["identified"][0] <= 1.10 * errs["true"][0] + 1e-9
