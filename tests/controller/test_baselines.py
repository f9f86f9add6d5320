"""The C baselines (CSMC, IVSC, LQR) against the independent references in
tests/reference/baselines_reference.py, their safety properties in both precisions, and
the paper's step + step-disturbance case in closed loop (docs/decisions/005-baselines.md).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from piezoctl.analysis.design import (
    PAPER_CSMC_POLES,
    csmc_bounds,
    csmc_manifold_coefficients,
    lqr_design,
)
from piezoctl.laws.baselines import (
    Csmc,
    CsmcParams,
    Ivsc,
    Lqr,
    LqrParams,
    ivsc_equivalent_gains,
)
from piezoctl.laws.controller import FAULT_MASK, STATUS_BITS, backend, load_controller
from piezoctl_core.plant import PlantParams

from tests.controller.laws import python_mrc
from tests.reference.baselines_reference import (
    ReferenceCSMC,
    ReferenceIVSC,
    ReferenceLQR,
    ivsc_switching_gain_bound,
)

TS = 1e-4
# Typical magnitudes at the paper's operating point (10 um tip step), as in
# test_icsmc_vs_reference.py.
SCALE = np.array([2e-4, 2e-2, 4e-6, 2e-4])


@pytest.fixture(scope="module")
def plant():
    return PlantParams.from_preset("paper")


def _random_inputs(rng, n, scale, block=1):
    """States ~ N(0, scale); references piecewise constant over ``block`` steps, a mix of
    0, +-10 um steps and small offsets (the CSMC limiter then reaches them: rdot = 0)."""
    x = rng.normal(size=(n, 4)) * scale
    nb = -(-n // block)
    levels = rng.choice([0.0, 1e-5, -1e-5, 3e-9, -3e-9], size=nb)
    levels += rng.normal(size=nb) * 2e-6 * (rng.random(nb) < 0.3)
    return x, np.repeat(levels, block)[:n]


def _run_both(ctrl, ref, params, x, r):
    mrc = python_mrc(params)
    rows = []
    for xi, ri in zip(x, r):
        out = ctrl.step(xi, ri)
        fhat = mrc.update(xi[2]) if mrc is not None else 0.0
        rows.append((out, ref.step(xi, ri, fhat), fhat))
    return rows


def _check_rows(rows, z_key=True):
    n_sat = n_held = 0
    for out, exp, fhat in rows:
        tol = 1e-9 * exp["scale"]
        assert abs(out.u_unsat - exp["u_unsat"]) <= tol, (out, exp)
        assert abs(out.u - exp["u"]) <= tol
        assert abs(out.fhat - fhat) <= 1e-9 * max(abs(fhat), 1e-9)
        if z_key:
            assert abs(out.z - exp["z"]) <= 1e-9 * max(abs(exp["z"]), 1e-12)
            n_held += exp["held"]
        assert out.status & FAULT_MASK == 0
        n_sat += abs(exp["u_unsat"]) > 80
    return n_sat, n_held


# ------------------------------------------------------------- C vs reference (f64)


@pytest.mark.parametrize("rate", ["preset", 0.0, 1e-2])
@pytest.mark.parametrize("use_fhat", [True, False])
def test_csmc_same_output_on_random_states(csmc_params, rate, use_fhat):
    params = csmc_params if rate == "preset" else csmc_params.with_(r_rate_max=rate)
    if not use_fhat:
        params = params.with_(mrc=None)
    rng = np.random.default_rng(21)
    x, r = _random_inputs(rng, 4000, SCALE * 0.05, block=40)
    c, ref = Csmc(params), ReferenceCSMC.from_params(params)
    rows = _run_both(c, ref, params, x, r)
    n_sat, _ = _check_rows(rows, z_key=False)
    assert 100 < n_sat < len(rows) - 100  # linear region and saturation both exercised
    for out, exp, _ in rows:
        assert out.s == pytest.approx(exp["s"], rel=1e-9, abs=1e-9 * abs(params.c[0]) * 1e-5)
    assert c.reference_state[0] == pytest.approx(rows[-1][1]["r_d"], rel=1e-12, abs=1e-20)
    rdot = np.array([exp["rdot_d"] for _, exp, _ in rows])
    if params.r_rate_max > 0:  # ramps up, down and reached targets all occur
        assert np.any(rdot > 0) and np.any(rdot < 0) and np.any(rdot == 0)
        assert np.max(np.abs(rdot)) <= params.r_rate_max * (1 + 1e-9)
    else:
        assert np.all(rdot == 0)


def test_csmc_limiter_starts_at_the_tip(csmc_params):
    """After a reset the limited reference starts at phi x1 (bumpless), then ramps."""
    c = Csmc(csmc_params.with_(mrc=None))
    x = [1e-4, 0.0, 0.0, 0.0]
    c.step(x, 1e-5)
    r_d, rdot = c.reference_state
    step = csmc_params.r_rate_max * TS
    assert r_d == pytest.approx(csmc_params.phi_l * 1e-4 + step, rel=1e-12)
    assert rdot == pytest.approx(csmc_params.r_rate_max, rel=1e-9)
    c.reset()
    c.step([0, 0, 0, 0], -1e-5)
    assert c.reference_state == pytest.approx((-step, -csmc_params.r_rate_max), rel=1e-9)


@pytest.mark.parametrize("antiwindup", [True, False])
@pytest.mark.parametrize("use_fhat", [True, False])
def test_ivsc_same_output_on_random_states(ivsc_params, plant, antiwindup, use_fhat):
    params = ivsc_params.with_(antiwindup=antiwindup)
    if not use_fhat:
        params = params.with_(mrc=None)
    rng = np.random.default_rng(22)
    x, r = _random_inputs(rng, 4000, SCALE * 0.5)
    rows = _run_both(Ivsc(params), ReferenceIVSC.from_params(params, plant), params, x, r)
    n_sat, n_held = _check_rows(rows)
    assert 100 < n_sat < len(rows) - 100
    if antiwindup:
        assert n_held > 0


@pytest.mark.parametrize("antiwindup", [True, False])
@pytest.mark.parametrize("use_fhat", [True, False])
def test_lqr_same_output_on_random_states(lqr_params, antiwindup, use_fhat):
    params = LqrParams.from_toml("lqr_paper", Ts=TS, use_fhat=use_fhat)
    params = params.with_(antiwindup=antiwindup)
    assert (params.mrc is not None) == use_fhat
    rng = np.random.default_rng(23)
    x, r = _random_inputs(rng, 4000, SCALE * 5.0)
    rows = _run_both(Lqr(params), ReferenceLQR.from_params(params), params, x, r)
    n_sat, n_held = _check_rows(rows)
    assert 100 < n_sat < len(rows) - 100
    if antiwindup:
        assert n_held > 0


def _f32_worst(ctrl, ref, params, scale, seed):
    rng = np.random.default_rng(seed)
    x, r = _random_inputs(rng, 2000, scale, block=40)
    x = x.astype(np.float32).astype(float)
    r = r.astype(np.float32).astype(float)
    rows = _run_both(ctrl, ref, params, x, r)
    return max(abs(out.u_unsat - exp["u_unsat"]) / exp["scale"] for out, exp, _ in rows)


def test_float32_builds_close_to_reference(csmc_params, ivsc_params, lqr_params, plant):
    """float32 as on the MCU: error of u within 64 eps of the sum of |terms|."""
    eps = 2.0**-24
    cases = [
        (Csmc(csmc_params, "f32"), ReferenceCSMC.from_params(csmc_params), csmc_params,
         SCALE * 0.01),
        (Ivsc(ivsc_params.with_(antiwindup=False), "f32"),
         ReferenceIVSC.from_params(ivsc_params.with_(antiwindup=False), plant),
         ivsc_params, SCALE * 0.1),
        (Lqr(lqr_params.with_(antiwindup=False), "f32"),
         ReferenceLQR.from_params(lqr_params.with_(antiwindup=False)), lqr_params,
         SCALE * 0.1),
    ]
    for i, (ctrl, ref, params, scale) in enumerate(cases):
        worst = _f32_worst(ctrl, ref, params, scale, 30 + i)
        # CSMC: the float32 limiter's r_d differs from the float64 reference's by ~eps |r|,
        # and enters u amplified by tau/Ts = 4e9 through rdot_d (measured ~200 eps)
        bound = 1024 * eps if isinstance(ctrl, Csmc) else 64 * eps
        assert worst < bound, (type(ctrl), worst / eps)


# --------------------------------------------------------------- presets vs design


def test_csmc_preset_is_table3_with_erratum(csmc_params, plant):
    """The preset's numbers are Table 3; recomputed with piezoctl.analysis.design they agree to
    2e-4, including sup gamma = -4.8459e7 (printed -4.8459e-4)."""
    c = csmc_manifold_coefficients(plant, PAPER_CSMC_POLES)
    b = csmc_bounds(plant, c)
    p = csmc_params
    assert np.allclose(p.c, c, rtol=2e-4)
    assert np.allclose(p.alpha_bar, b.alpha_bar, rtol=2e-4)
    assert np.allclose(p.alpha_sup, b.alpha_sup, rtol=2e-4)
    for name in ("beta_bar", "beta_sup", "gamma_bar", "gamma_sup", "gamma_inf",
                 "tau_bar", "tau_sup", "tau_inf"):
        assert getattr(p, name) == pytest.approx(getattr(b, name), rel=2e-4), name
    assert p.gamma_sup == pytest.approx(-4.8459e7)
    assert p.cb_bar == pytest.approx(1 / plant.L)
    assert p.lam == 8.1e-4 and p.r_rate_max > 0


def test_ivsc_equivalent_gains(ivsc_params, plant):
    """alpha_eq from the nominal plant is the nominal alpha of eq. (16a): Table 5's
    alpha-bar (same manifold) to the table's 5 figures, and the reference's matrices."""
    table5 = [-4.8345e6, 1.5651e3, 2.4198e8, 2.6946e5]
    assert np.allclose(ivsc_params.alpha_eq, table5, rtol=2e-4)
    ref = ReferenceIVSC.from_params(ivsc_params, plant)
    row = (ref.C @ ref.A_bar - np.array([ref.c5 * plant.phi_l, 0, 0, 0])) / (ref.C @ ref.B_bar)
    assert np.allclose(ivsc_equivalent_gains(plant, ivsc_params.c), row, rtol=1e-12)
    assert ivsc_params.c[1] == 1.20028


def test_ivsc_eta_against_eq_c6(ivsc_params, plant):
    """Eq. (C.6) at the 10 um operating point with the disturbance (~376 V over the
    +-10 % box, brute force over its corners): Table 4's eta = 42688 exceeds it ~110x.
    With |s| << xi0 = 20 the switching term acts as a linear gain eta / xi0 on s."""
    q = 1e-5 / plant.phi_l
    x = [q, 0.0, -plant.k * q / plant.k1, 0.0]
    bound = ivsc_switching_gain_bound(plant, ivsc_params.c, 0.10, x, 1e-5, 1e-5)
    assert 100 < bound < ivsc_params.eta / 50


def test_lqr_preset_gains_are_the_design(lqr_params, plant):
    K = lqr_design(plant, lqr_params.q, lqr_params.r)
    assert np.allclose(lqr_params.k, K, rtol=1e-8)
    # the continuous design is what the sampled loop needs at 10 kHz: the discrete design
    # for Ts = 1e-4 is within a few per cent, and both closed loops are stable
    Kd = lqr_design(plant, lqr_params.q, lqr_params.r, Ts=TS)
    assert np.allclose(Kd, K, rtol=0.05)
    from piezoctl.analysis.design import augmented_plant

    A, B = augmented_plant(plant)
    assert np.all(np.linalg.eigvals(A - B @ K[None, :]).real < -20)
    assert lqr_params.mrc is None  # the paper's LQR ignores the hysteresis


def test_lqr_design_rejects_bad_weights(plant):
    with pytest.raises(ValueError):
        lqr_design(plant, [1, 0, 0, 0], 1.0)
    with pytest.raises(ValueError):
        lqr_design(plant, [1, 0, 0, 0, -1], 1.0)
    with pytest.raises(ValueError):
        lqr_design(plant, [1, 0, 0, 0, 1], 0.0)


# ------------------------------------------------------------------ safety properties

# the finite-and-saturated property of the baselines (fixture ``baselines``, conftest.py) is
# in test_saturation_property.py, with the ICSMC's


@pytest.mark.parametrize("prec", ["f64", "f32"])
def test_random_sequences_keep_limits_and_recover(baselines, prec):
    rng = np.random.default_rng(1)
    for c in baselines:
        for k in range(5000):
            x = rng.normal(size=4) * 10.0 ** rng.uniform(-12, 3)
            if k % 97 == 0:
                x[rng.integers(4)] = rng.choice([math.nan, math.inf, -math.inf])
            out = c.step(x, rng.normal() * 1e-5)
            assert math.isfinite(out.u) and abs(out.u) <= 80.0
        c.reset()
        out = c.step([1e-6, 0, 0, 0], 1e-5)
        assert out.status & FAULT_MASK == 0 and math.isfinite(out.u) and out.u != 0.0


def test_nan_input_changes_no_state(csmc_params, ivsc_params, lqr_params):
    for c in (Ivsc(ivsc_params), Lqr(lqr_params)):
        z1 = c.step([0, 0, 0, 0], 1e-5).z
        bad = c.step([0, math.nan, 0, 0], 1e-5)
        assert bad.u == 0.0 and bad.z == z1 and bad.status & STATUS_BITS["FAULT_INPUT"]
        assert c.step([0, 0, 0, 0], 1e-5).z == pytest.approx(2 * z1)
    c = Csmc(csmc_params)
    c.step([0, 0, 0, 0], 1e-5)
    before = c.reference_state
    assert c.step([0, 0, 0, 0], math.inf).u == 0.0
    assert c.step([0, 0, math.nan, 0], 1e-5).status & STATUS_BITS["FAULT_INPUT"]
    assert c.reference_state == before
    c.step([0, 0, 0, 0], 1e-5)
    assert c.reference_state[0] == pytest.approx(2 * before[0])


@pytest.mark.parametrize("ctor,fixture,field,value", [
    (Csmc, "csmc_params", "Ts", 0.0),
    (Csmc, "csmc_params", "Ts", math.nan),
    (Csmc, "csmc_params", "lam", -1.0),
    (Csmc, "csmc_params", "lam", math.inf),
    (Csmc, "csmc_params", "u_limit", 80.1),
    (Csmc, "csmc_params", "u_limit", 0.0),
    (Csmc, "csmc_params", "r_rate_max", -1e-4),
    (Csmc, "csmc_params", "r_rate_max", math.inf),
    (Csmc, "csmc_params", "tau_sup", math.nan),
    (Csmc, "csmc_params", "cb_bar", 0.0),
    (Csmc, "csmc_params", "delta", (0.1, 0.0, 0.1, 0.1)),
    (Csmc, "csmc_params", "delta_d", 0.0),
    (Csmc, "csmc_params", "c", (1.0, 2.0, math.inf, 1.0)),
    (Ivsc, "ivsc_params", "Ts", -1e-4),
    (Ivsc, "ivsc_params", "eta", 0.0),
    (Ivsc, "ivsc_params", "xi0", 0.0),
    (Ivsc, "ivsc_params", "xi1", -1.0),
    (Ivsc, "ivsc_params", "cb_bar", 0.0),
    (Ivsc, "ivsc_params", "alpha_eq", (1.0, math.nan, 1.0, 1.0)),
    (Ivsc, "ivsc_params", "u_limit", 100.0),
    (Lqr, "lqr_params", "Ts", 0.0),
    (Lqr, "lqr_params", "k", (1.0, 1.0, 1.0, 1.0, math.inf)),
    (Lqr, "lqr_params", "u_limit", -5.0),
    (Lqr, "lqr_params", "phi_l", math.nan),
])
def test_invalid_parameters_rejected(request, ctor, fixture, field, value):
    params = request.getfixturevalue(fixture)
    with pytest.raises(ValueError):
        ctor(params.with_(**{field: value}))


@pytest.mark.parametrize("kind,fixture", [("csmc", "csmc_params"), ("ivsc", "ivsc_params"),
                                          ("lqr", "lqr_params")])
def test_failed_init_outputs_zero_volts(request, kind, fixture):
    params = request.getfixturevalue(fixture).with_(u_limit=500.0)
    for prec in ("f64", "f32"):
        mod = backend(prec)
        inst = mod.ffi.new(f"pz_{kind}_t *")
        assert getattr(mod.lib, f"pz_{kind}_init")(inst, params.to_c(mod.ffi)) == \
            mod.lib.PZ_FAULT_PARAM
        i = mod.ffi.new(f"pz_{kind}_input_t *", {"x": [1e-4, 0, 0, 0], "r": 1e-5})
        o = mod.ffi.new(f"pz_{kind}_output_t *")
        assert getattr(mod.lib, f"pz_{kind}_step")(inst, i, o) & mod.lib.PZ_FAULT_PARAM
        assert o.u == 0.0
        assert getattr(mod.lib, f"pz_{kind}_step")(inst, mod.ffi.NULL, o) & \
            mod.lib.PZ_FAULT_UNINIT


def test_corrupted_state_latches_until_reset(csmc_params, ivsc_params, lqr_params):
    cases = [(Csmc(csmc_params), "r_d"), (Ivsc(ivsc_params), "z_hi"), (Lqr(lqr_params), "z_lo")]
    for c, attr in cases:
        c.step([0, 0, 0, 0], 1e-5)
        setattr(c._inst, attr, math.nan)
        out = c.step([0, 0, 0, 0], 1e-5)
        assert out.u == 0.0 and out.status & STATUS_BITS["FAULT_STATE"]
        assert c.step([0, 0, 0, 0], 1e-5).status & STATUS_BITS["FAULT_STATE"]
        c.reset()
        assert c.step([0, 0, 0, 0], 1e-5).status & FAULT_MASK == 0


def test_lower_limit_respected(csmc_params, ivsc_params, lqr_params):
    for c in (Csmc(csmc_params.with_(u_limit=5.0)), Ivsc(ivsc_params.with_(u_limit=5.0)),
              Lqr(lqr_params.with_(u_limit=5.0))):
        out = c.step([1e-3, 0, 0, 0], 0.0)
        assert abs(out.u) == 5.0 and out.status & STATUS_BITS["STATUS_SATURATED"]


# ------------------------------------------------------------------------ closed loop

EXPERIMENT = """\
[experiment]
name = "{name}"
plant = "paper"
controller = "{controller}"
duration = {duration}
rate_hz = 10000.0
precision = "{precision}"

[reference]
kind = "step"
amplitude = 1.0e-5
t0 = 0.1

[disturbance]
kind = "step"
amplitude = 1.0e-5
t0 = 2.5

[initial]
x0 = [0.0, 0.0, 0.0, 0.0]

[emulator]
substeps = 4
"""


def _simulate(tmp_path, controller, precision="f64", duration=5.0):
    from piezoctl.engines.sim import simulate
    from piezoctl_core.experiment import Experiment

    path = tmp_path / f"{controller}_{precision}.toml"
    path.write_text(EXPERIMENT.format(name=f"{controller}_step_disturbance",
                                      controller=controller, duration=duration,
                                      precision=precision))
    return simulate(Experiment.load(path))


@pytest.fixture(scope="module")
def paper_runs(tmp_path_factory):
    """The paper's Section 4.2 case (10 um step at 0.1 s, F_m = 1e-5 step at 2.5 s, 5 s at
    10 kHz) for each baseline preset."""
    tmp = tmp_path_factory.mktemp("baseline_runs")
    return {name: _simulate(tmp, f"{name}_paper") for name in ("csmc", "ivsc", "lqr")}


def _window(log, t0, t1):
    t, e = log["t"], log["r"] - log["y"]
    sel = (t >= t0) & (t < t1)
    return e[sel]


@pytest.mark.parametrize("name,cls", [("csmc", Csmc), ("ivsc", Ivsc), ("lqr", Lqr)])
def test_presets_load_by_name(name, cls):
    c = load_controller(f"{name}_paper", Ts=TS)
    assert isinstance(c, cls) and c.params.Ts == TS
    out = c.step([0, 0, 0, 0], 0.0)
    assert out.status & FAULT_MASK == 0
    c32 = load_controller(f"{name}_paper", Ts=TS, precision="f32",
                          overrides={"u_limit": 20.0, "use_fhat": False})
    assert c32.params.u_limit == 20.0 and c32.params.mrc is None


def test_no_faults_and_within_limits(paper_runs):
    for name, res in paper_runs.items():
        assert np.all(np.abs(res.log["u"]) <= 80.0), name
        assert res.metrics["n_faults"] == 0, name


@pytest.mark.parametrize("name", ["ivsc", "lqr"])
def test_integral_baselines_track_and_reject(paper_runs, name):
    """Both have integral action: zero steady error before and after the disturbance (a
    few nm on a 10 um step; IVSC's slowest sliding pole is -4 rad/s like the ICSMC's)."""
    log = paper_runs[name].log
    assert np.max(np.abs(_window(log, 2.3, 2.5))) < 5e-9
    assert np.max(np.abs(_window(log, 2.5, 2.7))) > 2e-8   # the disturbance is felt...
    assert np.max(np.abs(_window(log, 4.5, 5.0))) < 2e-9   # ...and rejected
    assert paper_runs[name].metrics["time_at_limit_s"] == 0.0


def test_csmc_tracks_but_does_not_reject_the_disturbance(paper_runs):
    """The paper's Fig. 9: CSMC follows the step (with the corrected sup gamma and B.17)
    but the step disturbance leaves a constant error (no integral): measured ~ -0.12 um,
    the tip pushed past the reference."""
    log = paper_runs["csmc"].log
    before = _window(log, 2.3, 2.5)
    after = _window(log, 4.5, 5.0)
    assert np.max(np.abs(before)) < 1e-8
    assert np.mean(after) < -5e-8                   # a steady offset, tip beyond r
    assert np.std(after) < 1e-3 * abs(np.mean(after))  # constant, not a decaying transient
    assert abs(np.mean(after)) > 10 * np.max(np.abs(before))


def test_csmc_ramp_keeps_voltage_off_the_rail(paper_runs):
    """With the rate-limited reference the step needs no saturation; the largest jump is
    |tau_bar| r_rate_max where the ramp starts/ends (~41 V at 1e-4 m/s)."""
    res = paper_runs["csmc"]
    p = CsmcParams.from_toml("csmc_paper", TS)
    assert res.metrics["time_at_limit_s"] == 0.0
    assert res.metrics["max_abs_du_V"] < 1.05 * abs(p.tau_bar) * p.r_rate_max


def test_lqr_is_smooth(paper_runs):
    """No reference feedforward: the command moves only through the integral and states."""
    assert paper_runs["lqr"].metrics["max_abs_du_V"] < 0.1
    assert paper_runs["lqr"].metrics["peak_abs_u_V"] < 15.0


@pytest.mark.parametrize("name", ["csmc", "ivsc", "lqr"])
def test_f32_closed_loop_agrees_with_f64(tmp_path, name):
    """The float32 build tracks like the double build (1 nm on the tip) over the step."""
    y64 = _simulate(tmp_path, f"{name}_paper", "f64", duration=1.0).log["y"]
    y32 = _simulate(tmp_path, f"{name}_paper", "f32", duration=1.0).log["y"]
    assert np.max(np.abs(y64 - y32)) < 1e-9
