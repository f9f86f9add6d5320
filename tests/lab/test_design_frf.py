"""``design --frf DIR/frf.csv`` (issue 22.2): design reads a measured frequency response
directly: identify --frf's frequency-domain fit (piezoctl.analysis.frf_fit.fit_frf_file,
started from --plant) gives the plant, written beside --out as <stem>_plant.toml, the
design and its checks run on it and the preset names it; --notch-from still places the
notches. On 8e7f357 design had no --frf (only through identify --frf's plant file).

The measurements are the linear model of a known plant (``paper`` with k +10 %, g x1.5;
``paper_strong_3modes`` with every k +5 % for the notches), written by write_frf_csv with
coherence 1: the fit must find that plant, so the design differs from the one on
``paper``."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import tomllib
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

PIEZOCTL = str(Path(sys.executable).parent / "piezoctl")


def _write(dirname: Path, plant: str, scale, f_max: float) -> None:
    from piezoctl.analysis import frf
    from piezoctl.logs.frf_csv import write_frf_csv
    from piezoctl_emulator.presets import load_plant

    p, h = load_plant(plant)
    true = scale(p)
    f = np.arange(4, int(2 * f_max) + 1) / 2.0
    tip, q = frf.model_response(true, h, f, 1e-4)
    one = np.ones_like(f)
    dirname.mkdir()
    write_frf_csv(dirname / "frf.csv", frf.FrfResult(f, tip, q, one, one, 11, 3, 2.0))
    (dirname / "frf.json").write_text(json.dumps({"command_delay": 0, "bench": "ideal",
                                                  "rate_hz": 10000.0}))


@pytest.fixture(scope="module")
def designed(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("design_frf")
    _write(tmp / "m1", "paper", lambda p: replace(p, k=p.k * 1.10, g=p.g * 1.5), 500.0)
    _write(tmp / "m3", "paper_strong_3modes", lambda p: replace(
        p, k=p.k * 1.05, modes=tuple(replace(md, k=md.k * 1.05) for md in p.modes)), 700.0)
    out = tmp / "ctl" / "paper_frf.toml"
    r = subprocess.run([PIEZOCTL, "design", "--plant", "paper", "--frf",
                        str(tmp / "m1" / "frf.csv"), "--notch-from",
                        str(tmp / "m3" / "frf.csv"), "--out", str(out), "--force"],
                       capture_output=True, text=True, timeout=300, cwd=tmp)
    return tmp, out, r


def test_design_fits_the_measured_frf_and_designs_on_it(designed):
    from piezoctl_core.plant import PlantParams

    tmp, out, r = designed
    assert r.returncode == 0, r.stdout + r.stderr
    plant_file = out.with_name("paper_frf_plant.toml")
    fitted = PlantParams.from_preset(str(plant_file))
    paper = PlantParams.from_preset("paper")
    assert fitted.k == pytest.approx(paper.k * 1.10, rel=1e-6)
    assert fitted.g == pytest.approx(paper.g * 1.5, rel=1e-6)
    assert fitted.k1 == pytest.approx(paper.k1, rel=1e-6)
    assert "frf fit: 997 tip + 997 charge lines" in r.stdout
    assert f"ICSMC design on plant '{plant_file}'" in r.stdout
    ctl = tomllib.loads(out.read_text())
    assert ctl["controller"]["nominal_plant"] == "paper_frf_plant.toml"
    # designed on the fitted beam: c1 is not the paper's 23.174 (Table 5)
    c1 = ctl["manifold"]["c"][0]
    assert abs(c1 - 23.174) > 1.0 and math.isfinite(c1)
    # --notch-from keeps working: one notch on each measured higher mode (+5 %)
    notches = ctl["filter"]["notch_hz"]
    assert len(notches) == 2 and notches[0] == pytest.approx(232.12, abs=0.5)
    assert notches[1] == pytest.approx(646.93, abs=1.0)


def test_design_frf_missing_file_is_one_line_exit_2(tmp_path):
    r = subprocess.run([PIEZOCTL, "design", "--frf", str(tmp_path / "none.csv")],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2
    err = r.stderr.strip().splitlines()
    assert len(err) == 1 and "--frf" in err[0] and "none.csv" in err[0], err
