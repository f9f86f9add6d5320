"""Tests of the eq. (8) plant, the presets, the beam coefficients and disturbances."""

from __future__ import annotations

import dataclasses
import math
from itertools import pairwise
from pathlib import Path

import numpy as np
import pytest
from piezoctl_core.config import config_dir
from piezoctl_core.plant import PlantParams
from piezoctl_emulator import beam
from piezoctl_emulator.disturbance import (
    GaussianDisturbance,
    NoDisturbance,
    StepDisturbance,
    make_disturbance,
)
from piezoctl_emulator.plant import Plant
from piezoctl_emulator.presets import load_plant

try:  # the reference the brief asks for; a numpy fallback keeps CI meaningful without it
    from scipy.linalg import expm
except ImportError:  # pragma: no cover - exercised only where scipy is missing

    def expm(M: np.ndarray) -> np.ndarray:
        """Matrix exponential by scaling and squaring of a degree-20 Taylor series."""
        norm = np.linalg.norm(M, 1)
        s = max(0, int(np.ceil(np.log2(norm))) + 1) if norm > 0 else 0
        X = M / 2.0 ** s
        E = np.eye(M.shape[0])
        term = np.eye(M.shape[0])
        for j in range(1, 21):
            term = term @ X / j
            E = E + term
        for _ in range(s):
            E = E @ E
        return E


def zoh_matrices(A: np.ndarray, B: np.ndarray, D: np.ndarray, Ts: float):
    """Exact zero-order-hold discretization via the augmented matrix exponential."""
    n = A.shape[0]
    M = np.zeros((n + 2, n + 2))
    M[:n, :n] = A
    M[:n, n:n + 1] = B
    M[:n, n + 1:n + 2] = D
    E = expm(M * Ts)
    return E[:n, :n], E[:n, n:n + 1], E[:n, n + 1:n + 2]


# ---------------------------------------------------------------- linear accuracy
@pytest.mark.parametrize("preset", ["paper", "euler_bernoulli"])
def test_linear_rk4_matches_expm(preset):
    params, _ = load_plant(preset)
    Ts = 1e-4
    plant = Plant(params, None, Ts, substeps=4)
    A, B, D = plant.linearized()
    Ad, Bd, Dd = zoh_matrices(A, B, D, Ts)
    rng = np.random.default_rng(7)
    x0 = np.array([1e-5, 2e-3, 1e-7, -3e-5])
    plant.reset(x0)
    x = x0.reshape(4, 1)
    traj_rk, traj_ex = [], []
    for i in range(1000):
        V = 20.0 * math.sin(2 * math.pi * 50 * i * Ts) + (5.0 if i > 300 else 0.0) \
            + rng.normal(0.0, 1.0)
        F = 1e-5 if i > 600 else 0.0
        traj_rk.append(plant.step(V, F))
        x = Ad @ x + Bd * V + Dd * F
        traj_ex.append(x.ravel().copy())
    rk, ex = np.array(traj_rk), np.array(traj_ex)
    scale = np.max(np.abs(ex), axis=0)
    rel = np.max(np.abs(rk - ex), axis=0) / scale
    assert np.all(rel < 1e-9), rel
    assert plant.t == pytest.approx(1000 * Ts, rel=1e-15)
    np.testing.assert_array_equal(plant.x, rk[-1])
    assert plant.y == params.phi_l * rk[-1, 0]


# ---------------------------------------------------------------- static deflection
@pytest.mark.parametrize("with_hysteresis", [False, True])
def test_static_deflection_matches_analytic_steady_state(with_hysteresis):
    params, hyst = load_plant("paper")
    hyst = hyst if with_hysteresis else None
    plant = Plant(params, hyst, Ts=1e-3, substeps=20)
    V = 10.0
    for _ in range(12000):  # 12 s; slowest mode decays at ~5/s
        plant.step(V, 0.0)
    # eq. 8 at rest: k q + k1 Q = 0 and k2_eff Q + k3 q = V; the Table 1 MRC is
    # purely elastic at this charge (docs/paper-notes.md §3), so f(Q) = slope * Q.
    k2e = params.k2 + (hyst.slope_at_origin() if hyst is not None else 0.0)
    Q = V / (k2e - params.k3 * params.k1 / params.k)
    q = -params.k1 * Q / params.k
    x = plant.x
    assert x[2] == pytest.approx(Q, rel=1e-9)
    assert x[0] == pytest.approx(q, rel=1e-9)
    assert abs(x[1]) < 1e-12 and abs(x[3]) < 1e-12
    assert plant.y == pytest.approx(params.phi_l * q, rel=1e-9)


def test_static_deflection_with_force_only():
    params, _ = load_plant("paper")
    plant = Plant(params, None, Ts=1e-3, substeps=20)
    F = 1e-5
    for _ in range(12000):
        plant.step(0.0, F)
    # k q + k1 Q = F, k2 Q + k3 q = 0
    q = F / (params.k - params.k1 * params.k3 / params.k2)
    assert plant.x[0] == pytest.approx(q, rel=1e-9)
    assert plant.x[2] == pytest.approx(-params.k3 * q / params.k2, rel=1e-9)


def _soft_mrc(params: PlantParams):
    """An MRC that slips at a few uC, i.e. inside the paper plant's working range."""
    from piezoctl_emulator.hysteresis import MRCModel
    area = params.area
    beta = [1.0e7, 0.7e7, 0.5e7]  # elastic slope comparable to k2
    q_slip = [0.5e-6, 1.0e-6, 2.0e-6]  # slip charges (C)
    e_rc = [b * q / area for b, q in zip(beta, q_slip)]
    return MRCModel(beta, e_rc, 0.0, params.h_p, area)


def test_hysteresis_memory_is_committed_each_substep():
    """With substeps=1 the committed charges are exactly the step outputs, so an
    independent MRC updated with them must hold the same slider memory."""
    params, _ = load_plant("paper")
    hyst = _soft_mrc(params)
    ref = hyst.copy()
    plant = Plant(params, hyst, Ts=2.5e-5, substeps=1)
    for i in range(8000):
        V = 60.0 * math.sin(2 * math.pi * 20.0 * i * 2.5e-5)
        x = plant.step(V)
        ref.update(x[2])
    assert any(abs(d) > 0 for d in hyst.slider_positions)  # the elements did slip
    np.testing.assert_allclose(hyst.slider_positions, ref.slider_positions, rtol=1e-14)
    assert plant.hysteresis_voltage() == ref.voltage(plant.x[2])


def test_static_equilibrium_with_slipped_hysteresis():
    """After a large excursion the beam rests where eq. 8 holds with the remembered f(Q)."""
    params, _ = load_plant("paper")
    # the stiff elastic MRC detunes the shunt, leaving the beam mode lightly damped
    # (~1/s): settle for 27 s, with h = 1e-4 s RK4 sub-steps (omega*h ~ 0.02)
    plant = Plant(params, _soft_mrc(params), Ts=5e-3, substeps=50)
    for _ in range(600):
        plant.step(80.0)
    for _ in range(5400):
        plant.step(20.0)
    q, dq, Q, dQ = plant.x
    p = params
    assert abs(dq) < 1e-11 and abs(dQ) < 1e-13
    assert p.k * q + p.k1 * Q == pytest.approx(0.0, abs=1e-9 * p.k * abs(q))
    resid = p.k2 * Q + p.k3 * q + plant.hysteresis_voltage() - 20.0
    assert abs(resid) < 1e-8
    # memory: the rest point differs from the one reached by going up directly
    direct = Plant(params, _soft_mrc(params), Ts=5e-3, substeps=50)
    for _ in range(5400):
        direct.step(20.0)
    assert plant.x[2] < direct.x[2] * 0.999 or plant.x[2] > direct.x[2] * 1.001


# ---------------------------------------------------------------- free vibration
def _zero_crossing_times(t: np.ndarray, s: np.ndarray) -> np.ndarray:
    idx = np.nonzero((s[:-1] < 0) & (s[1:] >= 0))[0]
    return t[idx] - s[idx] * (t[idx + 1] - t[idx]) / (s[idx + 1] - s[idx])


def test_free_vibration_uncoupled_frequency_and_decay():
    """With the coupling removed the beam is a damped oscillator."""
    params, _ = load_plant("paper")
    mech = dataclasses.replace(params, k1=0.0, k3=0.0)
    Ts = 1e-4
    plant = Plant(mech, None, Ts)
    plant.reset([0.0, 1e-3, 0.0, 0.0])
    n = 20000
    q = np.array([plant.step(0.0, 0.0)[0] for _ in range(n)])
    t = Ts * np.arange(1, n + 1)
    zeta_w = params.g / (2 * params.m)
    wd = math.sqrt(params.k / params.m - zeta_w ** 2)
    zc = _zero_crossing_times(t, q)
    period = np.mean(np.diff(zc))
    assert 2 * math.pi / period == pytest.approx(wd, rel=1e-6)
    # log decrement over many periods
    peaks = [np.max(np.abs(q[(t >= a) & (t < b)])) for a, b in pairwise(zc)]
    rate = -np.polyfit(zc[:-1][:len(peaks)], np.log(peaks), 1)[0]
    assert rate == pytest.approx(zeta_w, rel=1e-3)


def test_free_vibration_paper_preset_with_hysteresis_matches_linear_modes():
    """Paper plant, initial tip velocity, V = 0 (paper Fig. 5 setting): the MRC stays
    elastic, so the response is the linearized modal solution, which decays at the
    eigenvalues of eq. (10b) with k2_eff."""
    params, hyst = load_plant("paper")
    Ts = 1e-4
    plant = Plant(params, hyst, Ts)
    x0 = np.array([0.0, 1e-3 / params.phi_l, 0.0, 0.0])  # 1 mm/s tip velocity
    plant.reset(x0)
    A, _, _ = plant.linearized()
    n = 5000
    rk = np.array([plant.step(0.0, 0.0) for _ in range(n)])
    Ad = expm(A * Ts)
    x = x0.copy()
    ex = np.empty_like(rk)
    for i in range(n):
        x = Ad @ x
        ex[i] = x
    rel = np.max(np.abs(rk - ex), axis=0) / np.max(np.abs(ex), axis=0)
    assert np.all(rel < 1e-8), rel
    ev = np.linalg.eigvals(A)
    assert np.all(ev.real < 0)
    f = np.abs(ev.imag) / (2 * math.pi)
    assert np.all((f > 36.0) & (f < 38.0))  # the shunt is tuned to the 36.7 Hz beam
    # energy decays: amplitude over the last 0.1 s well below the first 0.1 s
    assert np.max(np.abs(rk[-1000:, 0])) < 0.2 * np.max(np.abs(rk[:1000, 0]))


def test_euler_bernoulli_preset_natural_frequency():
    params, hyst = load_plant("euler_bernoulli")
    assert hyst is not None and hyst.n_elements == 4
    # notes: "a 29.5 Hz beam"; 29.18 Hz with E_p in k_p, 29.55 Hz with c11D
    assert 29.0 < params.natural_frequency_hz < 29.7
    Ts = 1e-4
    plant = Plant(params, hyst, Ts)
    plant.reset([0.0, 1e-3, 0.0, 0.0])
    n = 50000
    q = np.array([plant.step(0.0, 0.0)[0] for _ in range(n)])
    spec = np.abs(np.fft.rfft(q * np.hanning(n)))
    freqs = np.fft.rfftfreq(n, Ts)
    f_peak = freqs[np.argmax(spec)]
    A, _, _ = plant.linearized()
    ev = np.linalg.eigvals(A)
    f_mech = np.min(np.abs(ev.imag)) / (2 * math.pi)  # mechanical mode, shifted by coupling
    assert f_peak == pytest.approx(f_mech, abs=0.05)
    assert 28.5 < f_peak < 29.7


# ---------------------------------------------------------------- beam.py
def test_beam_coefficients_reproduce_notes():
    c = beam.beam_coefficients()
    notes = {"m": 0.07108, "g": 0.15432, "k": 2389.6, "k1": -19108, "k3": -6669.5}
    for key, val in notes.items():
        assert c[key] == pytest.approx(val, rel=1e-4), key
    assert c["k2_patch"] == pytest.approx(3.8104e6, rel=1e-4)
    assert c["k2"] == pytest.approx(3.8104e6 + 2.4927e5, rel=1e-4)
    assert c["phi_l"] == pytest.approx(1.0, rel=1e-12)
    c11 = beam.beam_coefficients(patch_modulus="c11D")
    assert c11["k"] == pytest.approx(2450.1, rel=1e-4)
    assert c11["f_mech_hz"] == pytest.approx(29.5, abs=0.1)


def test_beam_x2_mode_reproduces_paper_preset():
    c = beam.beam_coefficients(mode="x2")
    paper, _ = load_plant("paper")
    for key in ("m", "g", "k", "k1", "k2", "k3", "phi_l", "h_p", "w_p", "l_p"):
        assert c[key] == pytest.approx(getattr(paper, key), rel=1e-4), key


def test_euler_bernoulli_file_is_up_to_date():
    c = beam.beam_coefficients()
    path = config_dir() / "plants" / "euler_bernoulli.toml"
    text = beam.render_toml(c, alt_k=beam.beam_coefficients(patch_modulus="c11D")["k"])
    assert path.read_text(encoding="utf-8") == text, \
        "regenerate with: python -m piezoctl_emulator.beam --write"
    params, _ = load_plant("euler_bernoulli")
    for key in ("m", "g", "k", "k1", "k2", "k3", "L", "R"):
        assert getattr(params, key) == pytest.approx(c[key], rel=1e-7), key
    assert params.L == 76.0 and params.R == 3090.0


# ---------------------------------------------------------------- robustness
def test_nonfinite_inputs_are_zero_and_counted():
    params, hyst = load_plant("paper")
    a = Plant(params, hyst.copy(), 1e-4)
    b = Plant(params, hyst.copy(), 1e-4)
    for _ in range(10):
        a.step(5.0)
        b.step(5.0)
    for bad in (math.nan, math.inf, -math.inf):
        xa = a.step(bad, 0.0)
        xb = b.step(0.0, 0.0)
        assert xa == xb
    a.step(1.0, math.nan)
    b.step(1.0, 0.0)
    assert a.nonfinite_inputs == 4
    assert b.nonfinite_inputs == 0
    assert np.all(np.isfinite(a.x))
    np.testing.assert_array_equal(a.x, b.x)
    a.reset()
    assert a.nonfinite_inputs == 0 and a.t == 0.0 and not np.any(a.x)


def test_reset_restores_hysteresis_memory():
    params, hyst = load_plant("paper")
    p = Plant(params, hyst, 1e-4)
    first = [p.step(80.0) for _ in range(200)]
    p.reset()
    assert hyst.slider_positions == (0.0,) * 4
    assert [p.step(80.0) for _ in range(200)] == first


def test_invalid_plant_arguments():
    params, _ = load_plant("paper")
    with pytest.raises(ValueError, match="Ts"):
        Plant(params, None, 0.0)
    with pytest.raises(ValueError, match="substeps"):
        Plant(params, None, 1e-4, substeps=0)
    with pytest.raises(ValueError, match="x0"):
        Plant(params, None, 1e-4).reset([0.0, 0.0, math.nan, 0.0])
    with pytest.raises(ValueError, match=r"^m: .*got -1"):
        dataclasses.replace(params, m=-1)


# ---------------------------------------------------------------- presets errors
def _write_tree(root: Path, plant_text: str, hyst_text: str | None = None) -> Path:
    (root / "config" / "plants").mkdir(parents=True)
    (root / "config" / "hysteresis").mkdir()
    (root / "config" / "plants" / "x.toml").write_text(plant_text)
    if hyst_text is not None:
        (root / "config" / "hysteresis" / "h.toml").write_text(hyst_text)
    return root / "config"


GOOD_PLANT = """
[plant]
m = 1.0
g = 0.1
k = 10.0
k1 = -1.0
k2 = 100.0
k3 = -1.0
L = 1.0
R = 1.0
phi_l = 1.0
[patch]
h_p = 0.001
w_p = 0.01
l_p = 0.01
"""


def test_load_plant_good_tree_without_hysteresis(tmp_path, monkeypatch):
    monkeypatch.setenv("PIEZOCTL_CONFIG", str(_write_tree(tmp_path, GOOD_PLANT)))
    params, hyst = load_plant("x")
    assert hyst is None and params.k == 10.0


@pytest.mark.parametrize("edit, field, value", [
    (("m = 1.0", "m = -1"), "plant.m", "-1"),
    (("L = 1.0", "L = 0.0"), "plant.L", "0.0"),
    (("k2 = 100.0", 'k2 = "big"'), "plant.k2", "'big'"),
    (("phi_l = 1.0", "phi_l = nan"), "plant.phi_l", "nan"),
    (("w_p = 0.01", "w_p = -0.01"), "patch.w_p", "-0.01"),
    (("g = 0.1\n", ""), "plant.g", "missing"),
    (("k = 10.0", "k = 10.0\nkk = 3"), "plant.kk", "unknown"),
])
def test_load_plant_errors_name_file_and_field(tmp_path, monkeypatch, edit, field, value):
    monkeypatch.chdir(tmp_path)  # a preset is shown relative to the working directory
    text = GOOD_PLANT.replace(*edit)
    monkeypatch.setenv("PIEZOCTL_CONFIG", str(_write_tree(tmp_path, text)))
    with pytest.raises(ValueError) as exc:
        load_plant("x")
    msg = str(exc.value)
    assert msg.startswith("config/plants/x.toml: field " + field), msg
    assert value in msg, msg


def test_load_plant_error_message_format(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # a preset is shown relative to the working directory
    monkeypatch.setenv("PIEZOCTL_CONFIG",
                       str(_write_tree(tmp_path, GOOD_PLANT.replace("m = 1.0", "m = -1"))))
    with pytest.raises(ValueError) as exc:
        load_plant("x")
    assert str(exc.value) == ("config/plants/x.toml: field plant.m: must be a positive "
                              "finite number, got -1")


@pytest.mark.parametrize("hyst_text, field", [
    ("[hysteresis]\nbeta = [1e5, -1.0]\ne_rc = [1e4, 1e4]\n", "hysteresis.beta[1]"),
    ("[hysteresis]\nbeta = [1e5]\ne_rc = [0.0]\n", "hysteresis.e_rc[0]"),
    ("[hysteresis]\nbeta = [1e5]\n", "hysteresis.e_rc"),
    ("[hysteresis]\nbeta = [1e5]\ne_rc = [1e4]\ngamma = 100.0\n", "hysteresis.gamma"),
])
def test_hysteresis_errors_name_file_and_field(tmp_path, monkeypatch, hyst_text, field):
    monkeypatch.chdir(tmp_path)  # a preset is shown relative to the working directory
    text = GOOD_PLANT + '[hysteresis]\npreset = "h"\n'
    monkeypatch.setenv("PIEZOCTL_CONFIG", str(_write_tree(tmp_path, text, hyst_text)))
    with pytest.raises(ValueError) as exc:
        load_plant("x")
    assert str(exc.value).startswith(f"config/hysteresis/h.toml: field {field}"), str(exc.value)


def test_missing_preset_files(tmp_path, monkeypatch):
    text = GOOD_PLANT + '[hysteresis]\npreset = "nope"\n'
    monkeypatch.setenv("PIEZOCTL_CONFIG", str(_write_tree(tmp_path, text)))
    with pytest.raises(FileNotFoundError, match="nope"):
        load_plant("x")
    with pytest.raises(FileNotFoundError, match="config/plants/absent.toml"):
        load_plant("absent")
    (tmp_path / "config" / "plants" / "bad.toml").write_text("[plant\nm=1")
    with pytest.raises(ValueError, match="config/plants/bad.toml: invalid TOML"):
        load_plant("bad")


def test_load_plant_by_path_and_inf_linear_element(tmp_path):
    cfg = _write_tree(tmp_path, GOOD_PLANT + '[hysteresis]\npreset = "h"\n',
                      "[hysteresis]\nbeta = [1e5, 2e5]\ne_rc = [1e4, inf]\n")
    _params, hyst = load_plant(cfg / "plants" / "x.toml")  # sibling hysteresis/ is used
    assert hyst.e_rc == (1e4, math.inf)
    assert hyst.slope_at_origin() == pytest.approx(0.001 * 3e5 / 1e-4)


# ---------------------------------------------------------------- disturbances
def test_disturbances():
    Ts = 1e-4
    assert isinstance(make_disturbance({"kind": "none"}, Ts), NoDisturbance)
    assert make_disturbance(None, Ts).value(3.0) == 0.0
    st = make_disturbance({"kind": "step", "t0": 2.5, "amplitude": 1e-5}, Ts)
    assert isinstance(st, StepDisturbance)
    assert st.value(2.4999) == 0.0 and st.value(25000 * Ts) == 1e-5 and st.value(4.0) == 1e-5
    g1 = make_disturbance({"kind": "gaussian", "std": 1e-5, "seed": 1}, Ts)
    g2 = GaussianDisturbance(1e-5, 1, hold=Ts)
    assert isinstance(g1, GaussianDisturbance)
    a = np.array([g1.value(i * Ts) for i in range(20000)])
    b = np.array([g2.value(i * Ts) for i in range(20000)])
    np.testing.assert_array_equal(a, b)  # deterministic for a seed
    ref = 1e-5 * np.random.Generator(np.random.PCG64(1)).standard_normal(20000)
    np.testing.assert_allclose(a, ref, rtol=1e-15)  # sample n is the n-th PCG64 draw
    assert np.std(a) == pytest.approx(1e-5, rel=0.05)
    assert g1.value(5 * Ts + 0.5 * Ts) == a[5]  # held over the control period
    g1.reset()
    assert g1.value(0.0) == a[0]
    delayed = GaussianDisturbance(1.0, 3, t0=1.0, hold=Ts)
    assert delayed.value(0.5) == 0.0 and delayed.value(1.0) != 0.0


@pytest.mark.parametrize("spec, needle", [
    ({"kind": "ramp"}, "'kind'"),
    ({}, "'kind'"),
    ({"kind": "step", "t0": 1.0}, "'amplitude'"),
    ({"kind": "step", "t0": 1.0, "amplitude": 1.0, "ampl": 2}, "'ampl'"),
    ({"kind": "gaussian", "std": -1.0, "seed": 1}, "'std'"),
    ({"kind": "gaussian", "std": 1.0, "seed": 1.5}, "'seed'"),
    ({"kind": "step", "t0": math.nan, "amplitude": 1.0}, "'t0'"),
])
def test_make_disturbance_errors(spec, needle):
    with pytest.raises(ValueError) as exc:
        make_disturbance(spec, 1e-4)
    assert needle in str(exc.value)
    if needle == "'kind'":
        assert "'none', 'step', 'gaussian'" in str(exc.value)
