"""The multi-mode beam (issue 22, point 1): the Appendix A integrals per mode, the presets
euler_bernoulli_3modes / paper_strong_3modes, the C plant equal to the Python reference
bit for bit, and the [modes] table's validation."""

from __future__ import annotations

import math

import numpy as np
import pytest
from piezoctl_core.config import ConfigError, config_dir
from piezoctl_core.plant import load_plant_params
from piezoctl_core.plant_model import linear_model, modal_linear_model
from piezoctl_emulator import beam
from piezoctl_emulator.cplant import CPlant
from piezoctl_emulator.plant import Plant
from piezoctl_emulator.presets import load_plant

TS = 1e-4


def _inputs(n: int) -> tuple[np.ndarray, np.ndarray]:
    t = np.arange(n) * TS
    rng = np.random.default_rng(5)
    V = (40.0 * np.sin(2 * np.pi * 2.0 * t) + 8.0 * np.sin(2 * np.pi * 181.0 * t)
         + 5.0 * np.sin(2 * np.pi * 503.0 * t) + rng.normal(0.0, 2.0, n))
    F = np.where(t >= 0.5, 1e-5, 0.0) + rng.normal(0.0, 2e-6, n)
    return np.clip(V, -80.0, 80.0), F


@pytest.mark.parametrize(("preset", "v_scale"),
                         [("euler_bernoulli_3modes", 40.0), ("paper_strong_3modes", 1.0)])
def test_multimode_c_plant_equals_python_bit_for_bit(preset, v_scale):
    params, hyst = load_plant(preset)
    assert params.n_modes == 3
    ref = Plant(params, hyst.copy() if hyst else None, TS, 4)
    c = CPlant(params, hyst, TS, 4)
    x0 = (1e-6, -2e-4, 3e-8, 0.0)
    ref.reset(x0)
    c.reset(x0)
    n = 20_000
    V, F = _inputs(n)
    V = V * v_scale / 40.0
    xc = c.run(V[: n // 2], F[: n // 2])
    xc = np.vstack([xc, [c.step(v, f) for v, f in zip(V[n // 2:].tolist(), F[n // 2:].tolist(),
                                                     strict=True)]])
    xp = np.array([ref.step(v, f) for v, f in zip(V.tolist(), F.tolist(), strict=True)])
    assert np.array_equal(xc, xp)
    assert np.array_equal(c.modal_state, ref.modal_state)
    ms = ref.modal_state
    # the tip is the sum of the modes (phi_l x[0] = sum phi_i q_i) and modes 2, 3 move
    phis = [params.phi_l] + [m.phi_l for m in params.modes]
    assert params.phi_l * ref.x[0] == pytest.approx(sum(p * q for p, q in zip(phis, ms[::2],
                                                                            strict=True)))
    assert abs(ms[2]) > 0 and abs(ms[4]) > 0
    if hyst is not None:
        assert c.slider_positions == ref.hysteresis.slider_positions


def test_euler_bernoulli_modes_from_appendix_a():
    modes = beam.beam_modes(3)
    f = [c["f_mech_hz"] for c in modes]
    assert f == pytest.approx([29.1821, 180.0601, 501.6488], rel=1e-5)
    # mode 1 is the single-mode preset's, to the digit
    one = beam.beam_coefficients()
    assert {k: modes[0][k] for k in one} == one
    # the bare cantilever (no patch) has the textbook ratios (beta_n l / beta_1 l)^2
    bare = dict(beam.TABLE2, h_p=1e-12, rho_p=0.0, E_p=0.0)
    fb = [c["f_mech_hz"] for c in beam.beam_modes(3, bare)]
    assert fb[1] / fb[0] == pytest.approx(6.2669, rel=1e-4)
    assert fb[2] / fb[0] == pytest.approx(17.5475, rel=1e-4)
    # uniform damping C_b: every mode decays at the same rate g/(2m)
    rates = [c["g"] / (2 * c["m"]) for c in modes]
    assert rates == pytest.approx([rates[0]] * 3, rel=0.02)


def test_generated_presets_are_current():
    for fname, text in beam.modes_presets().items():
        assert (config_dir() / "plants" / fname).read_text() == text, fname


def test_paper_strong_3modes_keeps_mode_1_and_places_the_others():
    one = load_plant_params("paper_strong")
    three = load_plant_params("paper_strong_3modes")
    for k in ("m", "g", "k", "k1", "k2", "k3", "L", "R", "phi_l", "h_p", "w_p", "l_p"):
        assert getattr(three, k) == getattr(one, k), k
    eb = load_plant_params("euler_bernoulli_3modes")
    for md3, mdeb in zip(three.modes, eb.modes, strict=True):
        assert md3.natural_frequency_hz / one.natural_frequency_hz == pytest.approx(
            mdeb.natural_frequency_hz / eb.natural_frequency_hz, rel=1e-7)
    ratios = [m.natural_frequency_hz / one.natural_frequency_hz for m in three.modes]
    assert ratios == pytest.approx([6.170, 17.190], abs=2e-3)
    # the design model stays mode 1; the modal model has all three
    A1, B1, D1 = linear_model(three)
    assert A1.shape == (4, 4)
    A, B, D, C = modal_linear_model(three)
    assert A.shape == (8, 8) and C.shape == (2, 8)
    wn = np.sort(np.abs(np.linalg.eigvals(A))) / (2 * math.pi)
    for fm in (m.natural_frequency_hz for m in three.modes):
        assert np.min(np.abs(wn - fm)) / fm < 0.05


def _write(tmp_path, modes: str):
    text = (config_dir() / "plants" / "euler_bernoulli_3modes.toml").read_text()
    head = text.split("\n[modes]\n")[0] + "\n"
    p = tmp_path / "beam.toml"
    p.write_text(head + modes + '\n[hysteresis]\npreset = "none"\n')
    return p


@pytest.mark.parametrize(("modes", "field", "text"), [
    ("[modes]\nm = [1.0]\ng = [0.1]\nk = [2.0]\nk1 = [1.0]\nk3 = [1.0]\nphi_l = [1.0]\nzeta = 1\n",
     "modes.zeta", "unknown field"),
    ("[modes]\nm = [1.0, 2.0]\ng = [0.1]\nk = [2.0]\nk1 = [1.0]\nk3 = [1.0]\nphi_l = [1.0]\n",
     "modes.g", "must have 2 entries"),
    ("[modes]\nm = [-1.0]\ng = [0.1]\nk = [2.0]\nk1 = [1.0]\nk3 = [1.0]\nphi_l = [1.0]\n",
     "modes.m[0]", "positive"),
    ("[modes]\nm = [1.0]\ng = [0.1]\nk = [2.0]\nk1 = [1.0]\nphi_l = [1.0]\n",
     "modes.k3", "missing"),
])
def test_modes_table_is_validated(tmp_path, modes, field, text):
    with pytest.raises(ConfigError, match=text) as exc:
        load_plant_params(_write(tmp_path, modes))
    assert exc.value.field == field
