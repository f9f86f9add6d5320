"""The Prandtl-Ishlinskii emulated actuator (a second non-MRC hysteresis): its branches
against the closed-form PI loading / unloading curves, preset validation, the Python-plant
fallback of the C engine, and an MRC-based controller against it (|u| <= 80 V)."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from piezoctl.engines.sim import simulate
from piezoctl_core.experiment import Experiment
from piezoctl_emulator.cplant import make_plant
from piezoctl_emulator.plant import Plant
from piezoctl_emulator.prandtl_ishlinskii import PIModel
from piezoctl_emulator.presets import load_hysteresis, load_plant


def _closed_form(h: PIModel, t: dict, h_p: float, area: float, D: np.ndarray,
                 Dmax: float | None) -> np.ndarray:
    """f on the virgin loading curve (Dmax None: play_i = max(D - r_i, 0)) or on the
    descending branch from Dmax (play_i = min(D + r_i, max(Dmax - r_i, 0)))."""
    r, w = np.array(t["r"]), np.array(t["w"])
    if Dmax is None:
        p = np.maximum(D[:, None] - r, 0.0)
    else:
        p = np.minimum(D[:, None] + r, np.maximum(Dmax - r, 0.0))
    return h_p * (t["w0"] * D + p @ w)


def test_preset_branches_match_the_closed_form_and_the_stated_slopes():
    params, h = load_plant("paper_pi")
    assert isinstance(h, PIModel)
    import tomllib

    t = tomllib.loads(Path("config/hysteresis/pi_pzt.toml").read_text())["hysteresis"]
    area = params.w_p * params.l_p
    Dmax = 2.0e-6 / area  # 2 uC: beyond every threshold (largest 1.6 uC)
    up = np.linspace(0.0, Dmax, 401)
    down = np.linspace(Dmax, -Dmax, 801)
    h.reset()
    f_up = np.array([h.update(d * area) for d in up])
    f_dn = np.array([h.update(d * area) for d in down])
    np.testing.assert_allclose(f_up, _closed_form(h, t, params.h_p, area, up, None),
                               rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(f_dn, _closed_form(h, t, params.h_p, area, down, Dmax),
                               rtol=1e-12, atol=1e-12)
    # the figures the preset states: slopes 1.700e6 / 0.170e6 V/C
    assert h.slope_at_origin() == pytest.approx(1.700e6, rel=1e-4)
    assert h.final_slope() == pytest.approx(0.170e6, rel=1e-3)
    # a loop: at D = Dmax/2 the descending branch lies below the loading curve (the plays
    # with negative weights act as stops), and at D = 0 a remanent voltage is left
    assert f_up[200] - f_dn[200] > 0.3  # V; the hysteretic part's bound is 0.87 V
    assert f_dn[400] < -0.3
    lin = h.final_slope() * down * area
    assert np.max(np.abs(f_dn - lin)) <= 0.8717 + 1e-4


@pytest.mark.parametrize("field, value, needle", [
    ("r", "[2e-4, 1e-4]", "r[1]"),
    ("w", "[-2e7, 0.0]", "w[0]"),
    ("w", "3.0", "must be a list"),
    ("w0", '"x"', "hysteresis.w0"),
])
def test_bad_preset_names_the_field(tmp_path: Path, field: str, value: str, needle: str):
    vals = {"w0": "1e7", "r": "[1e-4, 2e-4]", "w": "[-1e6, -1e6]"} | {field: value}
    p = tmp_path / "bad.toml"
    p.write_text('[hysteresis]\nkind = "prandtl_ishlinskii"\n'
                 + "".join(f"{k} = {v}\n" for k, v in vals.items()))
    with pytest.raises(ValueError, match=r".*bad\.toml.*") as ei:
        load_hysteresis(p, {"h_p": 2.67e-4, "w_p": 0.0343, "l_p": 0.0524})
    assert needle in str(ei.value)


def test_c_engine_gives_the_python_plant_for_pi():
    params, h = load_plant("paper_pi")
    assert isinstance(make_plant(params, h, 1e-4, 4, "c"), Plant)
    exp = replace(Experiment.load("hysteresis_strong_icsmc"), plant="paper_pi", duration=0.3)
    a, b = simulate(exp, engine="c"), simulate(exp, engine="python")
    for c in ("u", "y", "Q"):
        np.testing.assert_array_equal(a.log[c], b.log[c], err_msg=c)


def test_mrc_controller_against_pi_is_safe_and_tracks_like_on_the_mrc_plant():
    """icsmc_auto_strong (MRC estimate strong_pzt) tracking the 10 um 1 Hz sine, 3 s, on the
    PI actuator and on the MRC plant it was designed for (paper_strong): |u| <= 80 V, and the
    rms error on the PI actuator within 10 % of the one on paper_strong (the issue's
    closed-loop criterion; measured 0.1999 um on both, docs/identification.md)."""
    errs = {}
    for plant in ("paper_pi", "paper_strong"):
        # the controller the docstring names (track_sine_1hz_strong now runs the bench design)
        exp = replace(Experiment.load("track_sine_1hz_strong"), plant=plant,
                      controller="icsmc_auto_strong")
        res = simulate(exp)
        u, e = res.log["u"], res.log["r"] - res.log["y"]
        assert np.all(np.isfinite(u)) and np.max(np.abs(u)) <= 80.0, plant
        errs[plant] = float(np.sqrt(np.mean(e**2)))
    assert errs["paper_pi"] <= 1.10 * errs["paper_strong"]
    assert errs["paper_strong"] < 0.05 * 1e-5  # the design tracks: rms < 5 % of 10 um
