"""piezoctl.analysis.design against the paper's printed Tables 5 (ICSMC) and 3 (CSMC).

The numbers below are typed in from the paper as printed (two exceptions are marked).
Everything is recomputed from the `paper` plant preset and the manifold poles only:
ICSMC {-4, -80, -1500, -2000}, CSMC {-1000, -1000, -1500} rad/s.
"""

from __future__ import annotations

import argparse
import io
import itertools
import math
import tomllib
from dataclasses import replace

import numpy as np
import pytest
from piezoctl.analysis import design as d
from piezoctl.commands.design import add_parser, parse_poles
from piezoctl.laws.controller import Icsmc, IcsmcParams
from piezoctl_core.config import resolve_preset
from piezoctl_core.plant import PlantParams

RTOL = 1e-3

# Table 5 (ICSMC), as printed.
TABLE5 = {
    "alpha_bar": [-4.8345e6, 1.5651e3, 2.4198e8, 2.6946e5],
    "alpha_sup": [-3.5498e6, 1.7937e3, 3.2713e8, 2.9702e5],
    "beta_bar": 1.2119,
    "beta_sup": 2.4237,
    "gamma_bar": 76.092,
    "gamma_sup": 83.702,
    "gamma_inf": 68.483,
    # c2 is printed "1.2"; the value the other entries were computed with is 1.20028
    # (five figures, docs/paper-notes.md section 2) -- see test_table5_c2_five_figures.
    "c": [23.174, 1.2, 3581.8, 1.0, -3959.7],
}

# Table 3 (CSMC), as printed, except sup gamma.
TABLE3 = {
    "alpha_bar": [-6.5813e7, 3.6869e4, 2.9569e8, 2.6307e5],
    "alpha_sup": [-4.8459e7, 4.0644e4, 3.9934e8, 2.8999e5],
    "beta_bar": 1.4764,
    "beta_sup": 2.9528,
    "gamma_bar": -6.8472e7,
    # ERRATUM: printed "sup gamma = -4.8459e-4". gamma (B.11) equals alpha_1 term by
    # term, so sup gamma = sup alpha_1 = -4.8459e7 -- test_table3_sup_gamma_erratum.
    "gamma_sup": -4.8459e7,
    "gamma_inf": -8.8485e7,
    "tau_bar": -4.1234e5,
    "tau_sup": -3.7110e5,
    "tau_inf": -4.5357e5,
    "c": [5418.9, 1.4623, 3497.8, 1.0],
}
TABLE3_SUP_GAMMA_AS_PRINTED = -4.8459e-4


@pytest.fixture(scope="module")
def plant() -> PlantParams:
    return PlantParams.from_preset("paper")


@pytest.fixture(scope="module")
def icsmc(plant):
    c = d.manifold_coefficients(plant, d.PAPER_ICSMC_POLES)
    return c, d.icsmc_bounds(plant, c)


@pytest.fixture(scope="module")
def csmc(plant):
    c = d.csmc_manifold_coefficients(plant, d.PAPER_CSMC_POLES)
    return c, d.csmc_bounds(plant, c)


def _entries(table: dict) -> list[tuple[str, float]]:
    out = []
    for key, val in table.items():
        if isinstance(val, list):
            out += [(f"{key}[{i}]", v) for i, v in enumerate(val)]
        else:
            out.append((key, val))
    return out


def _computed(c, b, entry: str) -> float:
    key, _, idx = entry.partition("[")
    val = c if key == "c" else getattr(b, key)
    return float(val[int(idx[:-1])]) if idx else float(val)


@pytest.mark.parametrize("entry,printed", _entries(TABLE5))
def test_table5_entry(icsmc, entry, printed):
    c, b = icsmc
    assert _computed(c, b, entry) == pytest.approx(printed, rel=RTOL)


@pytest.mark.parametrize("entry,printed", _entries(TABLE3))
def test_table3_entry(csmc, entry, printed):
    c, b = csmc
    assert _computed(c, b, entry) == pytest.approx(printed, rel=RTOL)


def test_table5_c2_five_figures(icsmc):
    c, _ = icsmc
    assert c[1] == pytest.approx(1.20028, rel=1e-4)


def test_table5_beta_bar_is_half_sup(icsmc):
    """beta_bar = (sup + inf)/2 with F_m in [0, F_m_max]: inf beta = 0."""
    _, b = icsmc
    assert b.beta_inf == 0.0
    assert b.beta_bar == pytest.approx(b.beta_sup / 2, rel=1e-15)
    # the nominal beta at F_m_max is NOT what the table prints
    assert b.beta_nominal == pytest.approx(1.98303, rel=1e-4)
    assert abs(b.beta_nominal / TABLE5["beta_bar"] - 1) > 0.5


def test_alpha_bar_is_nominal_not_midpoint(icsmc, csmc):
    for (_c, b), table in ((icsmc, TABLE5), (csmc, TABLE3)):
        # the midpoint of eq. (17) misses alpha_1 and alpha_3 by > 1e-3
        assert not np.allclose(b.alpha_mid, table["alpha_bar"], rtol=RTOL)
        assert np.allclose(b.alpha_bar, table["alpha_bar"], rtol=RTOL)


def test_table3_sup_gamma_erratum(csmc):
    _, b = csmc
    assert b.gamma_sup == pytest.approx(b.alpha_sup[0], rel=1e-12)
    assert b.gamma_sup != pytest.approx(TABLE3_SUP_GAMMA_AS_PRINTED, rel=RTOL)
    assert b.gamma_sup == pytest.approx(TABLE3_SUP_GAMMA_AS_PRINTED * 1e11, rel=RTOL)


def test_table3_gamma_and_tau_bar_are_midpoints(csmc):
    _, b = csmc
    assert b.gamma_bar == pytest.approx(0.5 * (b.gamma_sup + b.gamma_inf), rel=1e-15)
    assert b.gamma_nominal != pytest.approx(TABLE3["gamma_bar"], rel=RTOL)
    assert b.tau_bar == pytest.approx(b.tau_nominal, rel=1e-12)


# ----------------------------------------------------------------- pole placement

POLE_SETS = [
    d.PAPER_ICSMC_POLES,
    (-20.0, -80.0, -1500.0, -2000.0),
    (-50.0, -300.0, -1000.0, -2500.0),
    (-40 + 30j, -40 - 30j, -1500.0, -2000.0),
]


@pytest.mark.parametrize("plant_name", ["paper", "euler_bernoulli"])
@pytest.mark.parametrize("poles", POLE_SETS, ids=str)
def test_icsmc_places_poles(plant_name, poles):
    plant = PlantParams.from_preset(plant_name)
    for c4 in (1.0, 2.5):
        c = d.manifold_coefficients(plant, poles, c4=c4)
        assert c[3] == c4
        eig = np.linalg.eigvals(d.sliding_matrix(plant, c))
        np.testing.assert_allclose(np.sort_complex(eig), np.sort_complex(np.array(poles)),
                                   rtol=1e-8)


def test_icsmc_paper_poles_exact(plant, icsmc):
    c, _ = icsmc
    A = d.sliding_matrix(plant, c)
    np.testing.assert_allclose(np.sort(np.linalg.eigvals(A).real), sorted(d.PAPER_ICSMC_POLES),
                               rtol=1e-10)
    np.testing.assert_allclose(np.poly(A), np.poly(d.PAPER_ICSMC_POLES), rtol=1e-10)


@pytest.mark.parametrize("poles", POLE_SETS, ids=str)
def test_icsmc_unit_dc_gain(plant, poles):
    """Eq. (35): on the manifold, a step reference is tracked without error."""
    A = d.sliding_matrix(plant, d.manifold_coefficients(plant, poles))
    b_r = np.array([0.0, 0.0, 0.0, 1.0])
    c_y = np.array([plant.phi_l, 0.0, 0.0, 0.0])
    assert -c_y @ np.linalg.solve(A, b_r) == pytest.approx(1.0, rel=1e-12)


@pytest.mark.parametrize("poles", [d.PAPER_CSMC_POLES, (-200.0, -900.0, -3000.0)], ids=str)
def test_csmc_places_poles(plant, poles):
    c = d.csmc_manifold_coefficients(plant, poles)
    A = d.csmc_sliding_matrix(plant, c)
    # a double pole is ill-conditioned as an eigenvalue: compare polynomials
    np.testing.assert_allclose(np.poly(A), np.poly(poles), rtol=1e-10)


@pytest.mark.parametrize("bad", [(-4, -80, -1500), (-4, -80, -1500, 5), (-4, 0, -1, -2),
                                 (-1 + 1j, -2, -3, -4), (-4, -80, float("nan"), -2)])
def test_icsmc_rejects_bad_poles(plant, bad):
    with pytest.raises(ValueError):
        d.manifold_coefficients(plant, bad)


def test_bounds_enclose_every_corner(plant, icsmc):
    """Term-by-term bounds contain alpha, gamma and beta at all 2^8 corners of the box."""
    c, b = icsmc
    names = ("m", "g", "k", "k1", "k2", "k3", "L", "R")
    lo = np.full(4, np.inf)
    hi = np.full(4, -np.inf)
    for signs in itertools.product((-0.1, 0.1), repeat=8):
        p = replace(plant, **{n: getattr(plant, n) * (1 + s)
                              for n, s in zip(names, signs, strict=True)})
        a = np.array(d.icsmc_bounds(p, c, d.Uncertainty.uniform(0.0)).alpha_bar)
        lo, hi = np.minimum(lo, a), np.maximum(hi, a)
        beta = p.L * c[1] * 1e-5 / (c[3] * p.m)
        assert b.beta_inf <= beta <= b.beta_sup * (1 + 1e-12)
        assert b.gamma_inf <= p.L / c[3] <= b.gamma_sup
    assert np.all(np.array(b.alpha_sup) >= hi * (1 - 1e-12) - 1e-9)
    assert np.all(np.array(b.alpha_inf) <= lo + 1e-9 + np.abs(lo) * 1e-12)


def test_zero_uncertainty_collapses(plant, icsmc):
    c, _ = icsmc
    b = d.icsmc_bounds(plant, c, d.Uncertainty.uniform(0.0))
    np.testing.assert_allclose(b.alpha_sup, b.alpha_bar, rtol=1e-14)
    np.testing.assert_allclose(b.alpha_inf, b.alpha_bar, rtol=1e-14)
    assert b.gamma_sup == b.gamma_inf == b.gamma_bar


# ---------------------------------------------------------------- TOML + controller


def test_design_toml_loads_as_controller(tmp_path, plant):
    design = d.design_icsmc("paper", d.PAPER_ICSMC_POLES, lam=1e-5, delta=0.1, delta_d=0.1,
                            uncertainty=d.Uncertainty(), name="my")
    path = d.write_controller_toml(tmp_path / "my.toml", design)
    p = IcsmcParams.from_toml(path, Ts=1e-4)
    ref = IcsmcParams.from_toml("icsmc_paper", Ts=1e-4)
    assert p.name == "my" and p.phi_l == ref.phi_l and p.cb_bar == pytest.approx(ref.cb_bar)
    for key in ("c", "alpha_bar", "alpha_sup"):
        np.testing.assert_allclose(getattr(p, key), getattr(ref, key), rtol=RTOL)
    for key in ("beta_bar", "beta_sup", "gamma_bar", "gamma_sup", "gamma_inf", "lam",
                "delta_d"):
        assert getattr(p, key) == pytest.approx(getattr(ref, key), rel=RTOL)
    assert p.delta == ref.delta and p.mrc == ref.mrc
    assert p.u_limit == ref.u_limit and p.antiwindup == ref.antiwindup
    Icsmc(p)  # the C side accepts it
    with pytest.raises(FileExistsError):
        d.write_controller_toml(path, design)
    d.write_controller_toml(path, design, overwrite=True)


def test_design_same_tables_as_paper_preset():
    design = d.design_icsmc("paper")
    with open(resolve_preset("controllers", "icsmc_paper"), "rb") as f:
        ref = tomllib.load(f)
    assert set(design) == set(ref)
    for table in ref:
        assert set(design[table]) == set(ref[table]), table


def test_design_rejects_bad_gains():
    with pytest.raises(ValueError):
        d.design_icsmc("paper", lam=0.0)
    with pytest.raises(ValueError):
        d.design_icsmc("paper", delta=(0.1, 0.1, 0.1))
    with pytest.raises(ValueError):
        d.design_icsmc("paper", u_limit=100.0)


# ---------------------------------------------------------------------------- CLI


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="piezoctl")
    add_parser(ap.add_subparsers(dest="command", required=True))
    return ap


def _run(argv: list[str]) -> tuple[int, str]:
    args = _parser().parse_args(argv)
    buf = io.StringIO()
    args.stdout = buf
    return args.func(args), buf.getvalue()


@pytest.mark.parametrize("poles_args", [["--poles", "-4,-80,-1500,-2000"],
                                        ["--poles=-4,-80,-1500,-2000"],
                                        ["--poles", "-4", "-80", "-1500", "-2000"]])
def test_cli_icsmc_writes_toml(tmp_path, poles_args):
    out = tmp_path / "my.toml"
    # the paper's poles fail the +-10 % check at 10 kHz (64 k1+ corners): refused...
    rc, text = _run(["design", "--plant", "paper", *poles_args, "--lambda", "1e-5",
                     "--out", str(out)])
    assert rc == 1 and not out.exists() and "FAILED" in text
    # ... and written with --force, which the file records
    rc, text = _run(["design", "--plant", "paper", *poles_args, "--lambda", "1e-5",
                     "--out", str(out), "--force"])
    assert rc == 0
    assert "c5" in text and "-3959.67" in text and "alpha1" in text and "gamma" in text
    p = IcsmcParams.from_toml(out, Ts=1e-4)
    assert p.c[4] == pytest.approx(-3959.7, rel=RTOL) and p.lam == 1e-5
    assert p.name == "my"
    rc, _ = _run(["design", "--plant", "paper", *poles_args, "--out", str(out)])
    assert rc == 2  # exists, no --force


def test_cli_other_poles(tmp_path):
    out = tmp_path / "fast.toml"
    # these poles fail the +-10 % check (k1+ corners); this test is about the placement
    rc, _ = _run(["design", "--poles", "-20,-80,-1500,-2000", "--out", str(out), "--force"])
    assert rc == 0
    p = IcsmcParams.from_toml(out, Ts=1e-4)
    plant = PlantParams.from_preset("paper")
    eig = np.sort(np.linalg.eigvals(d.sliding_matrix(plant, p.c)).real)
    np.testing.assert_allclose(eig, [-2000, -1500, -80, -20], rtol=1e-6)


def test_cli_csmc_prints(tmp_path):
    rc, text = _run(["design", "--kind", "csmc", "--poles", "-1000,-1000,-1500"])
    assert rc == 0
    assert "5418.88" in text and "tau" in text and "-4.84629e+07" in text


def test_cli_errors():
    assert _run(["design", "--poles", "-4,-80,-1500,20"])[0] == 2
    assert _run(["design", "--poles", "-4,-80"])[0] == 2
    assert _run(["design", "--plant", "no_such_plant"])[0] == 2
    with pytest.raises(SystemExit):
        _parser().parse_args(["design", "--kind", "lqr"])


def test_parse_poles():
    assert parse_poles("-4,-80, -1500,-2000") == [-4, -80, -1500, -2000]
    assert parse_poles(["-3+4j,-3-4j", "-10"]) == [complex(-3, 4), complex(-3, -4), -10]
    with pytest.raises(argparse.ArgumentTypeError):
        parse_poles("-4,abc")
    assert math.isclose(parse_poles("-1e3")[0], -1000.0)
