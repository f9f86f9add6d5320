"""The C state observer (controller_c/src/pz_observer.c) and its design (piezoctl.observer).

* the C predictor-corrector equals a numpy implementation of the same equations (f64);
* on the emulated `paper` plant (hysteresis on, voltage sine, seeded sensor noise) it
  converges from a wrong initial state and its q' error matches the Kalman covariance;
* NaN measurements skip a channel (finite state, PZ_FAULT_INPUT); latched faults give a
  NaN state, which makes the ICSMC output 0 V;
* float32 agrees with float64;
* the ICSMC fed by the observer (tip, charge, current + noise) still tracks the paper's
  step + disturbance experiment.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
import scipy.linalg as sla
from piezoctl.laws.controller import backend, load_controller
from piezoctl.observer import (
    Observer,
    ObserverConfig,
    _zoh,
    design_observer,
    load_observer,
    load_observer_design,
)
from piezoctl_core.experiment import Experiment
from piezoctl_emulator.disturbance import make_disturbance
from piezoctl_emulator.plant import Plant
from piezoctl_emulator.presets import load_plant

TS = 1e-4
SIGMA = np.array([1e-9, 1e-10, 1e-6])  # the preset's sensor noise: tip m, charge C, current A
X0_WRONG = np.array([5e-5, 1e-2, 1e-6, 1e-4])  # tip 4.5 um, 10 mm/s, 1 uC, 100 uA off


@pytest.fixture(scope="module")
def design():
    return load_observer_design("paper_kalman", TS)


@pytest.fixture(scope="module")
def open_loop():
    """The paper plant driven open loop by 10 V at 20 Hz for 0.5 s: true states, the
    command, and noisy measurements [tip, Q, Q'] at the sample instants (seeded)."""
    pp, hyst = load_plant("paper")
    plant = Plant(pp, hyst, TS, substeps=4)
    n = 5000
    rng = np.random.default_rng(20240601)
    x = np.zeros((n, 4))
    u = 10.0 * np.sin(2 * np.pi * 20.0 * TS * np.arange(n))
    xk = plant.x
    for k in range(n):
        x[k] = xk
        xk = plant.step(u[k])
    y = np.column_stack([pp.phi_l * x[:, 0], x[:, 2], x[:, 3]]) + rng.standard_normal((n, 3)) * SIGMA
    return {"x": x, "u": u, "y": y, "t": TS * np.arange(n), "hyst": hyst}


def run_c(obs: Observer, y, u, x0=X0_WRONG):
    obs.reset(x0)
    n = len(u)
    xs, innov, status = np.zeros((n, 4)), np.zeros((n, 3)), np.zeros(n, dtype=int)
    for k in range(n):
        out = obs.correct(y[k])
        xs[k], innov[k], status[k] = out.x, out.innov, out.status
        obs.predict(u[k])
    return xs, innov, status


def run_numpy(d, y, u, hyst, x0=X0_WRONG):
    """The same equations in SI units with the emulator's (independent) MRC model."""
    h = hyst.copy()
    h.reset()
    h.update(x0[2])
    x = np.array(x0, dtype=float)
    n = len(u)
    xs, innov = np.zeros((n, 4)), np.zeros((n, 3))
    for k in range(n):
        nu = y[k] - d.C @ x
        x = x + d.L @ nu
        fhat = h.update(x[2])
        xs[k], innov[k] = x, nu
        x = d.Ad @ x + d.Bd * (u[k] - fhat)
    return xs, innov


# ---------------------------------------------------------------------- design
def test_design_is_the_kalman_filter(design):
    """Gain and covariances satisfy the filter equations; the prior error dynamics are
    stable and the ZOH model matches the continuous one."""
    d = design
    assert d.kind == "kalman" and d.channel_mask == 0b111
    assert np.all(np.abs(d.eigenvalues) < 0.8)  # ~0.3 ms time constant at 10 kHz
    S = np.diag(d.x_scale)
    np.testing.assert_allclose(d.Ad, sla.expm(d.A * TS), rtol=0, atol=1e-9 * np.abs(d.Ad).max())
    # L = P- C^T (C P- C^T + R)^-1 and P+ = (I - L C) P-, in scaled coordinates
    Si, Syi = np.diag(1 / d.x_scale), np.diag(1 / d.y_scale)
    Pm, Cs = Si @ d.P_prior @ Si, Syi @ d.C @ S
    Ls = Si @ d.L @ np.diag(d.y_scale)
    Rs = Syi @ d.R @ Syi
    np.testing.assert_allclose(Ls, Pm @ Cs.T @ np.linalg.inv(Cs @ Pm @ Cs.T + Rs), rtol=1e-9,
                               atol=1e-12)
    # scales are powers of two (exact scaling); scaled C entries are O(1)
    for s in (d.x_scale, d.y_scale):
        assert np.all(np.log2(s) == np.round(np.log2(s)))
    cs = d.scaled()["c"]
    assert np.array_equal(cs != 0, d.C != 0) and np.all(np.abs(cs[cs != 0]) - 1 < 0.5)
    assert d.multiply_adds_per_step()["total"] == 51


def test_pole_placement_and_channel_subset():
    pp, _ = load_plant("paper")
    poles = [-3000 + 2000j, -3000 - 2000j, -4000 + 1000j, -4000 - 1000j]
    d = design_observer(pp, TS, SIGMA, poles=poles, channels=["tip", "charge"])
    assert d.channel_mask == 0b011 and np.all(d.L[:, 2] == 0)
    np.testing.assert_allclose(np.sort_complex(d.eigenvalues),
                               np.sort_complex(np.exp(np.array(poles) * TS)), rtol=1e-8)
    with pytest.raises(ValueError, match="exactly one"):
        design_observer(pp, TS, SIGMA)
    with pytest.raises(ValueError, match="unknown channel"):
        design_observer(pp, TS, SIGMA, {"force": 1e-6, "voltage": 1e-2}, channels=["strain"])


def test_preset_loader_validates(tmp_path):
    cfg = ObserverConfig.from_toml("paper_kalman")
    assert cfg.plant == "paper" and cfg.hysteresis == "table1"
    assert cfg.sensor_noise == {"tip": 1e-9, "charge": 1e-10, "current": 1e-6}
    bad = tmp_path / "bad.toml"
    bad.write_text('[observer]\nkind = "kalman"\nplant = "paper"\nchannels = ["tip"]\n'
                   '[sensor_noise]\ntip = 1e-9\n[process_noise]\nforce = 1e-6\nvoltag = 1\n')
    with pytest.raises(ValueError, match="process_noise.voltag"):
        ObserverConfig.from_toml(bad)


# ---------------------------------------------------------------------- C vs numpy
@pytest.mark.parametrize("channels", [("tip", "charge", "current"), ("tip", "charge")])
def test_c_matches_numpy_f64(open_loop, design, channels):
    """Same equations, same data: agreement to 1e-9 of each state's range (f64)."""
    d = design
    if len(channels) < 3:
        pp, _ = load_plant("paper")
        d = design_observer(pp, TS, SIGMA, {"force": 1e-6, "voltage": 1e-2},
                            channels=channels, mrc=design.mrc)
    y = open_loop["y"][:2000]
    u = open_loop["u"][:2000]
    xc, nc, st = run_c(Observer(d), y, u)
    xn, nn = run_numpy(d, np.where(np.isnan(y), 0, y), u, open_loop["hyst"])
    if len(channels) < 3:
        nn[:, 2] = 0.0  # an unused channel has no innovation
    assert np.all(st == 0)
    for i in range(4):
        span = np.max(np.abs(xn[:, i]))
        assert np.max(np.abs(xc[:, i] - xn[:, i])) <= 1e-9 * span, i
    for j in range(3):
        span = np.max(np.abs(nn[:, j])) or 1.0
        assert np.max(np.abs(nc[:, j] - nn[:, j])) <= 1e-9 * span, j


# ---------------------------------------------------------------------- convergence
def test_converges_and_qdot_error_within_kalman_bound(open_loop, design):
    """From a state 4.5 um (tip) off, the error decays with the observer time constant
    (0.32 ms); after 50 ms the q' error is what the steady-state covariances predict.

    Bounds: the emulated plant has no process noise (the ZOH/held-fhat model error is
    1e-11 m/s in q', measured noise-free), so the Kalman posterior sigma, which also
    covers the modelled force/voltage noise, bounds the rms of every state. q': every
    sample within 3 sigma_K (the brief's bound); the other states, where sigma_K is only
    5-20 % above the sensor-only sigma, within 5.5 sigma_K (max of 4500 Gaussian samples
    ~ 4 sigma). The sensor-noise-only covariance (Lyapunov equation of the same gain) is
    the sharp prediction: q' rms measured 1.91e-5 m/s vs 1.92e-5 predicted vs 3.60e-5
    Kalman sigma (seed 20240601); the rms of 4500 correlated samples is within 15 %.
    """
    d = design
    xc, _, st = run_c(Observer(d), open_loop["y"], open_loop["u"])
    err = xc - open_loop["x"]
    t = open_loop["t"]
    assert np.all(st == 0) and np.all(np.isfinite(xc))
    assert abs(err[0, 0]) > 1e-6  # really started wrong (before the first correction: 5e-5)
    tau = d.time_constant
    assert tau < 5e-4
    after = t >= 0.05
    sig_k = d.sigma_post
    sig_s = np.sqrt(np.diag(d.sensor_noise_covariance()))
    rms = np.sqrt(np.mean(err[after] ** 2, axis=0))
    for i in range(4):
        assert rms[i] <= sig_k[i], (i, rms[i], sig_k[i])
        assert np.max(np.abs(err[after, i])) <= 5.5 * sig_k[i], i
    assert np.max(np.abs(err[after, 1])) <= 3 * sig_k[1]
    assert rms[1] == pytest.approx(sig_s[1], rel=0.15), (rms[1], sig_s[1])
    # tip estimate: better than the 1 nm sensor
    assert d.C[0, 0] * rms[0] < SIGMA[0]


def test_missing_current_channel_design_converges(open_loop):
    """No current sensor: a design for tip + charge only; current fed as NaN is never
    read (no fault). The q' error is still within that design's Kalman sigma."""
    pp, _ = load_plant("paper")
    base = load_observer_design("paper_kalman", TS)
    d = design_observer(pp, TS, SIGMA, {"force": 1e-6, "voltage": 1e-2},
                        channels=["tip", "charge"], mrc=base.mrc)
    y = open_loop["y"].copy()
    y[:, 2] = np.nan
    xc, nc, st = run_c(Observer(d), y, open_loop["u"])
    assert np.all(st == 0) and np.all(nc[:, 2] == 0)
    after = open_loop["t"] >= 0.05
    err = xc[after] - open_loop["x"][after]
    rms = np.sqrt(np.mean(err**2, axis=0))
    assert np.all(rms <= d.sigma_post)


# ---------------------------------------------------------------------- faults
def test_nan_channel_skipped_state_finite(open_loop, design):
    d = design
    obs = Observer(d)
    obs.reset(open_loop["x"][0])
    bit = obs.lib.PZ_FAULT_INPUT
    for k in range(50):
        obs.correct(open_loop["y"][k])
        obs.predict(open_loop["u"][k])
    prior = np.array(obs.state)
    meas = open_loop["y"][50].copy()
    meas[2] = np.nan
    out = obs.correct(meas)
    assert out.status == bit and np.all(np.isfinite(out.x)) and out.innov[2] == 0.0
    nu = meas[:2] - d.C[:2] @ prior
    np.testing.assert_allclose(out.x, prior + d.L[:, :2] @ nu, rtol=1e-12,
                               atol=1e-12 * np.abs(prior).max())
    # every channel NaN: no correction at all
    assert obs.predict(0.0) == 0
    prior = np.array(obs.state)
    out = obs.correct([math.nan, math.inf, -math.inf])
    assert out.status == bit and np.array_equal(np.array(out.x), prior)
    # a non-finite command is taken as 0 V
    ref = np.array(obs.state)
    assert obs.predict(math.nan) == bit
    np.testing.assert_allclose(obs.state, d.Ad @ ref + d.Bd * (0.0 - out.fhat), rtol=1e-12,
                               atol=1e-15)
    # and the loop goes on normally afterwards
    out = obs.correct(open_loop["y"][52])
    assert out.status == 0
    # non-finite reset state: zeros and FAULT_INPUT
    assert obs.reset([math.nan, 0, 0, 0]) == bit and obs.state == (0.0, 0.0, 0.0, 0.0)


@pytest.mark.parametrize("precision", ["f64", "f32"])
def test_latched_faults_make_the_controller_output_zero(design, paper_params, precision):
    mod = backend(precision)
    ffi, lib = mod.ffi, mod.lib
    p = design.to_c(ffi)
    p.x_scale[1] = 0.0
    inst = ffi.new("pz_observer_t *")
    assert lib.pz_observer_init(inst, p) == lib.PZ_FAULT_PARAM
    out = ffi.new("pz_observer_output_t *")
    meas = ffi.new("pz_observer_meas_t *")
    assert lib.pz_observer_correct(inst, meas, out) == lib.PZ_FAULT_PARAM
    assert all(math.isnan(out.x[i]) for i in range(4))
    assert lib.pz_observer_predict(inst, 1.0) == lib.PZ_FAULT_PARAM
    # chained: the ICSMC sees a NaN state -> 0 V, FAULT_INPUT
    ctrl = ffi.new("pz_icsmc_t *")
    assert lib.pz_icsmc_init(ctrl, paper_params.to_c(ffi)) == 0
    cin, cout = ffi.new("pz_icsmc_input_t *"), ffi.new("pz_icsmc_output_t *")
    for i in range(4):
        cin.x[i] = out.x[i]
    cin.r = 1e-5
    assert lib.pz_icsmc_step(ctrl, cin, cout) == lib.PZ_FAULT_INPUT and cout.u == 0.0
    assert lib.pz_observer_correct(inst, ffi.NULL, out) == lib.PZ_FAULT_UNINIT
    with pytest.raises(ValueError, match="rejected"):
        Observer(replace(design, channel_mask=0), precision=precision)
    # a corrupted internal state latches FAULT_STATE until reset
    obs = Observer(design, precision=precision)
    obs._inst.xs[0] = math.inf
    assert obs.correct([0.0, 0.0, 0.0]).status == lib.PZ_FAULT_STATE
    assert obs.predict(0.0) == lib.PZ_FAULT_STATE
    assert obs.reset() == 0 and obs.correct([0.0, 0.0, 0.0]).status == 0


# ---------------------------------------------------------------------- precision
def test_f32_agrees_with_f64(open_loop, design):
    """float32 (the MCU build) vs float64 on the same data. The innovation y - C x- is a
    difference of two O(1) scaled numbers, each rounded to eps32 = 6e-8; the largest
    scaled gain is |l| ~ 8.4, and the filter's error dynamics (|z| <= 0.73) sum the
    per-step rounding with a gain ~ 1/(1 - 0.73) ~ 4: ~10 eps32 * 8.4 * 4 ~ 2e-5 of the
    state scale. Bound 3e-5 x_scale (measured max 9.4e-6, on q'), i.e. < 3 % of the
    Kalman sigma of every state (measured < 0.9 %)."""
    d = design
    x64, _, _ = run_c(Observer(d, "f64"), open_loop["y"], open_loop["u"])
    x32, _, _ = run_c(Observer(d, "f32"), open_loop["y"], open_loop["u"])
    diff = np.max(np.abs(x32 - x64), axis=0)
    assert np.all(diff <= 3e-5 * d.x_scale), diff / d.x_scale
    assert np.all(diff <= 3e-2 * d.sigma_post), diff / d.sigma_post


# ---------------------------------------------------------------------- closed loop
def _linearised_noise_floor(d, ctrl_params, Ts):
    """Predicted rms tip error from sensor noise in the observer-fed ICSMC loop.

    About the r = 10 um equilibrium the law (13) is smooth (|s| < lambda) and the MRC is
    elastic (f = slope Q), so plant + observer + integrator is a 9-state linear loop
    driven by the sensor noise; its steady covariance is one discrete Lyapunov equation.
    The law's Jacobian is taken numerically from the independent reference ICSMC."""
    from tests.reference.icsmc_reference import ReferenceICSMC

    pp, hyst = load_plant("paper")
    ref = ReferenceICSMC.from_params(ctrl_params)
    slope = hyst.slope_at_origin()
    A_eff, B_eff, _ = Plant(pp, hyst, Ts).linearized()
    S, Si = np.diag(d.x_scale), np.diag(1 / d.x_scale)
    Ade_s, _, Bde_s = _zoh(Si @ A_eff @ S, Si @ B_eff, Ts)
    Ade, Bde = S @ Ade_s @ Si, (S @ Bde_s)[:, 0]
    r = 1e-5
    q0 = r / pp.phi_l
    Q0 = -pp.k * q0 / pp.k1
    x0 = np.array([q0, 0.0, Q0, 0.0])
    V0 = (pp.k2 + slope) * Q0 + pp.k3 * q0  # static voltage that holds the tip at r
    from scipy.optimize import brentq

    z0 = brentq(lambda z: ref.law(x0, r, z, slope * Q0)[0] - V0, -1e-3, 1e-3)
    Jx = np.zeros(4)
    for i in range(4):
        h = np.zeros(4)
        h[i] = 1e-6 * d.x_scale[i]
        Jx[i] = (ref.law(x0 + h, r, z0, slope * Q0)[0]
                 - ref.law(x0 - h, r, z0, slope * Q0)[0]) / (2 * h[i])
        Jx[i] += slope if i == 2 else 0.0  # fhat(x+_Q) enters u
    hz = 1e-12
    Jz = (ref.law(x0, r, z0 + hz, slope * Q0)[0] - ref.law(x0, r, z0 - hz, slope * Q0)[0]) / (2 * hz)
    L, C, Ad, Bd = d.L, d.C, d.Ad, d.Bd
    e1, e3 = np.eye(4)[0], np.eye(4)[2]
    # xi = [x, x-, z_prev]; x+ = M xi + L v; z = Z xi + Zv v; u = U xi + Uv v
    M = np.hstack([L @ C, np.eye(4) - L @ C, np.zeros((4, 1))])
    Z = np.r_[np.zeros(8), 1.0] - Ts * pp.phi_l * (e1 @ M)
    Zv = -Ts * pp.phi_l * (e1 @ L)
    U, Uv = Jx @ M + Jz * Z, Jx @ L + Jz * Zv
    F = np.zeros((9, 9))
    G = np.zeros((9, 3))
    F[:4], G[:4] = Ade @ np.eye(4, 9) + np.outer(Bde, U), np.outer(Bde, Uv)
    F[4:8] = Ad @ M + np.outer(Bd, U - slope * (e3 @ M))
    G[4:8] = Ad @ L + np.outer(Bd, Uv - slope * (e3 @ L))
    F[8], G[8] = Z, Zv
    assert np.max(np.abs(np.linalg.eigvals(F))) < 1.0
    T = np.diag(np.r_[d.x_scale, d.x_scale, 1e-8])
    Ti = np.linalg.inv(T)
    P = T @ sla.solve_discrete_lyapunov(Ti @ F @ T, Ti @ G @ d.R @ G.T @ Ti) @ T
    return pp.phi_l * math.sqrt(P[0, 0]), math.sqrt(U @ P @ U + Uv @ d.R @ Uv)


def _observer_loop(exp, noise_scale, precision="f64", seed=7):
    pp, hyst = load_plant(exp.plant)
    plant = Plant(pp, hyst, exp.Ts, substeps=exp.substeps)
    plant.reset(exp.x0)
    ctrl = load_controller(exp.controller, exp.Ts, precision)
    obs = load_observer("paper_kalman", exp.Ts, precision)
    dist = make_disturbance(exp.disturbance, exp.Ts)
    n = exp.n_steps
    noise = np.random.default_rng(seed).standard_normal((n, 3)) * SIGMA * noise_scale
    e, u, status = np.zeros(n), np.zeros(n), 0
    x = plant.x
    for k in range(n):
        t = k * exp.Ts
        r = exp.reference(t)
        o = obs.correct((pp.phi_l * x[0] + noise[k, 0], x[2] + noise[k, 1], x[3] + noise[k, 2]))
        out = ctrl.step(o.x, r)
        obs.predict(out.u)
        e[k], u[k] = r - pp.phi_l * x[0], out.u
        status |= out.status | o.status
        x = plant.step(out.u, dist.value(t))
    return np.arange(n) * exp.Ts, e, u, status


@pytest.fixture(scope="module")
def observer_loops():
    exp = Experiment.load("paper_step_disturbance")
    from piezoctl.engines.sim import simulate

    full = simulate(exp).log
    return exp, full, _observer_loop(exp, 0.0), _observer_loop(exp, 1.0)


def test_observer_fed_icsmc_tracks_without_noise(observer_loops):
    """Noise-free measurements: the observer-fed loop is the full-state loop, except that
    the observer has no disturbance state: the 1e-5 N step at 2.5 s is seen with a short
    estimation transient (peak tip error 0.695 um vs 0.688 um, a 7 nm / 1 % difference)
    and a 0.07 nm steady bias (the preset's design prediction). Measured in the steady
    windows: [2.3, 2.5) s max 1.70 nm (full state 1.70 nm), [4.5, 5.0) s max 0.49 nm
    (0.41 nm)."""
    _, full, (t, e, u, status), _ = observer_loops
    assert status & 0xFF == 0
    e_full = full["r"] - full["y"]
    assert np.max(np.abs(e - e_full)) <= 0.02 * np.max(np.abs(e_full[t >= 2.5]))
    for w0, w1 in ((2.3, 2.5), (4.5, 5.0)):
        win = (t >= w0) & (t < w1)
        assert np.max(np.abs(e[win] - e_full[win])) < 0.2e-9
        assert np.max(np.abs(e[win])) < 5e-9  # as tests/host/test_closed_loop.py


def test_observer_fed_icsmc_tracks_with_sensor_noise(observer_loops, design, paper_params):
    """With 1 nm / 0.1 nC / 1 uA sensor noise (seed 7). The noise-driven part of the tip
    error (noisy run minus noise-free run) is predicted by the linearised 9-state loop:
    2.50 nm rms and 0.217 V rms of command noise; measured over [0.5, 5) s: 2.19 nm and
    0.217 V. Steady error windows as measured: [2.3, 2.5) s mean 1.1 nm, rms 1.8 nm, max
    3.9 nm; [4.5, 5.0) s mean -1.3 nm, rms 2.9 nm, max 8.2 nm (full-state loop without
    noise: max 1.7 nm / 0.4 nm). Asserted: noise part within 25 % of the prediction (the
    slow 0.25 s loop pole leaves ~20 independent samples in 4.5 s); command noise within
    10 %; windows: |mean| <= the full-state envelope bound (5 nm, test_closed_loop.py) +
    3 sigma / sqrt(2) (a 0.5 s window averages over ~2 loop time constants), max <= that
    envelope + 4.5 sigma, rms < 10 nm (0.1 % of the 10 um step)."""
    exp, _, (t, e0, u0, _), (t, e, u, status) = observer_loops
    sig_tip, sig_u = _linearised_noise_floor(design, paper_params.with_(Ts=exp.Ts), exp.Ts)
    assert sig_tip == pytest.approx(2.5e-9, rel=0.1)
    assert status & 0xFF == 0 and np.all(np.abs(u) <= 80.0)
    late = t >= 0.5
    noise_part = e[late] - e0[late]
    assert np.sqrt(np.mean(noise_part**2)) == pytest.approx(sig_tip, rel=0.25)
    assert np.std(u[late] - u0[late]) == pytest.approx(sig_u, rel=0.1)
    for w0, w1 in ((2.3, 2.5), (4.5, 5.0)):
        win = (t >= w0) & (t < w1)
        env = 5e-9  # the full-state envelope bound of test_closed_loop.py
        assert abs(np.mean(e[win])) <= env + 3 * sig_tip / math.sqrt(2)
        assert np.max(np.abs(e[win])) <= env + 4.5 * sig_tip
        assert np.sqrt(np.mean(e[win] ** 2)) < 10e-9  # 0.1 % of the 10 um step

