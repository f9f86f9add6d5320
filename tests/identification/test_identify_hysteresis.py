"""The hysteresis fits of ``piezoctl identify`` on three emulated actuators (noise-free):
the MRC fit (grid, then refined widths) and the Prandtl-Ishlinskii comparison (signed
weights, partial sums >= 0), loop error against the true loop; the loops plot of the
report. The operators are checked against independent code: the sequential ``stop`` and
the emulator's ``PIModel`` / ``MRCModel``."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from piezoctl.analysis.identify import stop
from piezoctl.analysis.identify_hysteresis import pi_columns, pi_weights, stops
from piezoctl.cli import main
from piezoctl_emulator.hysteresis import MRCModel
from piezoctl_emulator.prandtl_ishlinskii import PIModel
from piezoctl_emulator.presets import load_plant
from scipy import optimize

from tests.identification.drives import drive_experiment

DRIVES = {
    # 4 s log chirp 2 -> 200 Hz at 2 V (linear part) and 8 s of 1 Hz triangles growing to
    # 20 V (every element of the three actuators slips: they slip below 1.6 uC, 20 V
    # moves about 4.5 uC); docs/identification.md
    "chirp": ('kind = "chirp"\nsweep = "log"\namplitude = 2.0\nf0 = 2.0\nf1 = 200.0\n'
              'sweep_time = 4.0\n', 4.0),
    "tri": ('kind = "triangle"\namplitude = 20.0\nfrequency = 1.0\nlevels = 8\n', 8.0),
}


def _run(tmp: Path, name: str, plant: str) -> Path:
    drive, dur = DRIVES[name]
    out = tmp / f"run_{name}"
    assert main(["sim", str(drive_experiment(tmp, name, plant, drive, dur)), "--out",
                 str(out), "-q"]) == 0
    return out


def _Q(run: Path) -> np.ndarray:
    import csv

    with open(run / "log.csv", newline="") as fh:
        header = next(csv.reader(fh))
    return np.loadtxt(run / "log.csv", delimiter=",", skiprows=1, usecols=header.index("Q"))


def _loop(h, Q: np.ndarray, k2: float = 0.0) -> np.ndarray:
    h.reset()
    return k2 * Q + np.array([h.update(float(q)) for q in Q])


def _height(plant: str) -> float:
    """2 x the bound of the true hysteretic part [V] (MRC, Bouc-Wen: saturation voltage;
    PI: h_p sum |w_i| r_i, the part beyond the final slope)."""
    import tomllib

    p, h = load_plant(plant)
    if isinstance(h, PIModel):
        t = tomllib.loads(Path("config/hysteresis/pi_pzt.toml").read_text())["hysteresis"]
        return 2 * p.h_p * sum(abs(w) * r for r, w in zip(t["r"], t["w"]))
    return 2 * h.saturation_voltage()


@pytest.fixture(scope="module", params=["paper_strong", "paper_pi", "paper_bouc_wen"])
def fitted(request, tmp_path_factory) -> dict:
    plant = request.param
    tmp = tmp_path_factory.mktemp(plant)
    runs = [_run(tmp, "chirp", plant), _run(tmp, "tri", plant)]
    rep = tmp / "rep"
    rc = main(["identify", *map(str, runs), "--out", str(tmp / "id.toml"), "--report",
               str(rep), "--geometry", plant])
    assert rc == 0
    summary = json.loads((rep / "identify.json").read_text())
    p, h = load_plant(plant)
    area = p.w_p * p.l_p
    Q = _Q(runs[1])
    true = _loop(h, Q, p.k2)
    s = summary
    mrc = _loop(MRCModel(s["mrc"]["beta"], s["mrc"]["e_rc"], 0.0, p.h_p, area), Q,
                s["combinations"]["k2"]["value"])
    # the fitted PI as the emulator's actuator: w0 carries k2 (one column in the fit)
    w0 = s["pi"]["k2"] * area / p.h_p
    pi = _loop(PIModel(w0, s["pi"]["widths"], s["pi"]["weights"], p.h_p, p.w_p, p.l_p), Q)
    line = Q * (Q @ true) / (Q @ Q)
    H = _height(plant)
    return {"plant": plant, "runs": runs, "rep": rep, "summary": summary, "Q": Q,
            "true": true, "H": H, "p": p, "h": h,
            "err": {k: float(np.max(np.abs(v - true)) / H)
                    for k, v in (("MRC", mrc), ("PI", pi), ("line", line))}}


def test_stops_match_the_sequential_operator_and_the_hand_derivative():
    D = np.array([0.0, 1.0, 3.0, 2.0, 0.0, -3.0, 0.0])
    S, dS = stops(D, [1.0], derivative=True)
    np.testing.assert_array_equal(S[:, 0], [0, 1, 1, 0, -1, -1, 1])
    # slipping at +r / -r: +-1; sticking carries the last slip's sign (s = r - 1 at D = 2);
    # at D = 1 the element reaches s = r without being clipped: a wider one would give the
    # same s (the derivative for r growing, 0)
    np.testing.assert_array_equal(dS[:, 0], [0, 0, 1, 1, -1, -1, 1])
    rng = np.random.default_rng(3)
    t = np.linspace(0, 20, 20000)
    for D in (np.sin(t) * t, np.sin(t) + 0.01 * rng.standard_normal(t.size),
              np.repeat(rng.standard_normal(200), 9), np.zeros(50)):
        w = np.geomspace(0.01, 2.0, 7)
        S, _ = stops(D, w)
        ref = np.column_stack([stop(D, r) for r in w])
        # both exact up to rounding: the sequential one rounds once per step (n eps |D|)
        tol = D.size * np.finfo(float).eps * max(1.0, float(np.max(np.abs(D))))
        np.testing.assert_allclose(S, ref, rtol=0, atol=tol)


def test_partial_sum_columns_reproduce_the_emulated_pi_actuator():
    """sum_k c_k C_k(D) with c the partial sums of (w0, w) equals the emulator's PIModel
    (independent play recursion) on a sequence with minor loops."""
    h_p, w_p, l_p = 2.67e-4, 0.0343, 0.0524
    area = w_p * l_p
    r = np.geomspace(5e-5, 9e-4, 6)
    w0, w = 1.1e7, np.array([-2e6, -3e6, 1e6, -4e6, -1e6, -1.5e6])
    c = w0 + np.r_[0.0, np.cumsum(w)]
    assert np.all(c >= 0)
    Q = 4e-6 * np.sin(np.linspace(0, 9, 3000)) * np.linspace(0.2, 1.0, 3000)
    D = Q / area
    got = pi_columns(D, stops(D, r)[0], h_p) @ c
    want = _loop(PIModel(w0, r, w, h_p, w_p, l_p), Q)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-9 * np.max(np.abs(want)))
    assert pi_weights(c)[0] == w0
    np.testing.assert_allclose(pi_weights(c)[1], w, rtol=1e-12)


@pytest.mark.parametrize("fitted", ["paper_strong"], indirect=True)
def test_mrc_fit_reproduces_the_emulated_mrc_loop_within_3_percent(fitted):
    """The issue's goal on paper_strong (strong_pzt: four elements, slip widths off the
    grid): max |fitted - true| of k2 Q + f(Q) along the triangle run <= 3 % of the loop
    height 2 h_p sum e_rc (measured 0.002 %: the refinement recovers the four widths)."""
    assert fitted["plant"] == "paper_strong"
    assert fitted["err"]["MRC"] <= 0.03


@pytest.mark.parametrize("fitted", ["paper_pi"], indirect=True)
def test_pi_fit_of_the_pi_actuator_is_exact_up_to_its_grid(fitted):
    """The PI comparison on the emulated PI actuator (noise-free): the only model-class
    error left is the grid (the 16 true thresholds are not among the 47 fitted widths).
    That floor is computed here directly: the constrained least-squares fit (partial sums
    >= 0) of the TRUE loop on the same widths. identify's fit goes through eq. (8b) and
    may differ from it by its linear terms' error: noise-free they are within 0.01 %
    (test_identify), which moves the loop by at most 1e-4 k2 max|Q|. So assert
    loop error <= floor + 1e-4 k2_total max|Q| / H (measured 0.265 % = floor 0.266 %)."""
    assert fitted["plant"] == "paper_pi"
    p, h, s = fitted["p"], fitted["h"], fitted["summary"]
    area = p.w_p * p.l_p
    widths = np.array(s["pi"]["widths"])
    X, b = [], []
    for run in fitted["runs"]:
        Q = _Q(run)
        S, _ = stops(Q / area, widths)
        X.append(pi_columns(Q / area, S, p.h_p))
        b.append(_loop(h, Q, p.k2))
    X, b = np.vstack(X), np.concatenate(b)
    scale = np.linalg.norm(X, axis=0)
    scale[scale == 0] = 1.0
    c = optimize.lsq_linear(X / scale, b, bounds=(0, np.inf)).x / scale
    Q = fitted["Q"]
    floor_loop = pi_columns(Q / area, stops(Q / area, widths)[0], p.h_p) @ c
    floor = float(np.max(np.abs(floor_loop - fitted["true"]))) / fitted["H"]
    k2_total = p.k2 + h.slope_at_origin()
    tol = 1e-4 * k2_total * float(np.max(np.abs(Q))) / fitted["H"]
    assert fitted["err"]["PI"] <= floor + tol
    assert floor < 0.01  # the grid itself leaves < 1 % (0.27 %)


def test_pi_weights_are_signed_with_non_negative_partial_sums(fitted):
    """All three actuators soften: the fit needs negative weights (the old w >= 0 fit
    could only stiffen and missed by 57-59 %); every partial sum of the total small-signal
    slope stays >= 0 (the constraint)."""
    p, s = fitted["p"], fitted["summary"]
    w = np.array(s["pi"]["weights"])
    c = s["pi"]["k2"] * p.w_p * p.l_p / p.h_p + np.cumsum(w)
    assert np.min(w) < 0
    assert np.all(c >= -1e-9 * abs(c[0]))


def test_both_model_classes_capture_the_loop(fitted):
    """On each actuator both fitted classes are closer to the true loop than the best
    straight line (no hysteresis model); the loop error figures are in
    docs/identification.md (MRC / PI: paper_strong 0.002 / 0.53 %, paper_pi 0.54 / 0.27 %,
    paper_bouc_wen 8.6 / 8.6 %: Bouc-Wen is in neither class)."""
    e = fitted["err"]
    assert e["MRC"] < e["line"] and e["PI"] < e["line"], e


def test_report_has_the_loops_plot(fitted):
    rep = fitted["rep"]
    png = rep / "loops.png"
    assert png.is_file() and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    md = (rep / "identify.md").read_text()
    assert "`loops.png`" in md and "| MRC |" in md and "| PI |" in md
