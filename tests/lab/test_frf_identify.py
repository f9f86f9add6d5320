"""identify --frf (issue 22.2): the linear model fitted in the frequency domain to the
frf of the paper plant (piezoctl frf frf_paper, ideal bench) recovers its mode frequency,
damping and gain from a start 20-30 % off in every fitted coupling."""

from __future__ import annotations

import math
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest
from piezoctl_core.plant import PlantParams

PIEZOCTL = str(Path(sys.executable).with_name("piezoctl"))

#: The start: paper's m, phi(l) and patch (the geometry); k +20 %, g x2, k1 -30 %, k2 +10 %,
#: k3 -20 %, L +10 %, R -20 %.
START = """[plant]
name = "paper_off"
m = 4.6056e-4
g = 2.0e-3
k = 29.424
k1 = -868.469
k2 = 4.46567e6
k3 = -346.432
L = 83.7012
R = 2472.0
phi_l = 0.09
[patch]
h_p = 0.000267
w_p = 0.0343
l_p = 0.0524
[hysteresis]
preset = "table1"
"""


@pytest.fixture(scope="module")
def frf_dir(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("frf")
    res = subprocess.run([PIEZOCTL, "frf", "frf_paper", "--out", str(out), "-q"],
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    return out


def _modal(p) -> tuple[float, float, float]:
    return (math.sqrt(p.k / p.m) / (2 * math.pi), p.g / (2 * math.sqrt(p.k * p.m)),
            p.phi_l * p.k1 / p.k)


def test_identify_frf_recovers_the_paper_plant(frf_dir, tmp_path):
    geom = tmp_path / "start.toml"
    geom.write_text(START)
    out = tmp_path / "ident.toml"
    res = subprocess.run([PIEZOCTL, "identify", "--frf", str(frf_dir / "frf.csv"),
                          "--geometry", str(geom), "--out", str(out)],
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    assert "mode 1: 36.72" in res.stdout
    fitted = tomllib.loads(out.read_text())["plant"]
    truth = PlantParams.from_preset("paper")
    got = PlantParams.from_preset(out)
    f, zeta, gain = _modal(got)
    f0, zeta0, gain0 = _modal(truth)
    # stated tolerance: frequency 0.01 %, damping ratio 0.1 %, static gain 0.01 %
    # (measured: 1e-11, 5e-9, 2e-9 relative: the ideal bench's frf is the model's to 6e-8 dB)
    assert f == pytest.approx(f0, rel=1e-4)
    assert zeta == pytest.approx(zeta0, rel=1e-3)
    assert gain == pytest.approx(gain0, rel=1e-4)
    for k in ("k2", "L", "R", "k3"):
        assert fitted[k] == pytest.approx(getattr(truth, k), rel=1e-3), k


def test_identify_frf_refuses_runs_and_bad_files(frf_dir, tmp_path):
    res = subprocess.run([PIEZOCTL, "identify", str(frf_dir), "--frf",
                          str(frf_dir / "frf.csv"), "--out", str(tmp_path / "x.toml")],
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 2 and res.stderr.count("\n") == 1 and "--frf" in res.stderr
    bad = tmp_path / "frf.csv"
    bad.write_text("f_hz,mag\n1,2\n3,4\n")
    res = subprocess.run([PIEZOCTL, "identify", "--frf", str(bad), "--out",
                          str(tmp_path / "x.toml")], capture_output=True, text=True, timeout=120)
    assert res.returncode == 2 and res.stderr.count("\n") == 1 and str(bad) in res.stderr
    assert "mag_m_per_v" in res.stderr and not (tmp_path / "x.toml").exists()
