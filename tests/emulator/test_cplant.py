"""The emulator's C plant (csrc/pz_emu_plant.c) against the Python reference plant."""

from __future__ import annotations

import math

import numpy as np
import pytest
from piezoctl_emulator.cplant import CPlant, make_plant
from piezoctl_emulator.plant import Plant
from piezoctl_emulator.presets import load_plant

N = 50_000
TS = 1e-4


def _inputs(n: int = N) -> tuple[np.ndarray, np.ndarray]:
    """A voltage with decaying reversals (minor loops inside major ones) and noise, plus a
    disturbance step and a Gaussian force."""
    t = np.arange(n) * TS
    rng = np.random.default_rng(3)
    V = (70.0 * np.sin(2 * np.pi * 2.0 * t) * np.exp(-0.4 * t)
         + 12.0 * np.sin(2 * np.pi * 41.0 * t) + rng.normal(0.0, 2.0, n))
    V = np.clip(V, -80.0, 80.0)
    F = np.where(t >= 2.5, 1e-5, 0.0) + rng.normal(0.0, 2e-6, n)
    return V, F


def _reversals(x: np.ndarray) -> int:
    d = np.sign(np.diff(x))
    d = d[d != 0]
    return int(np.count_nonzero(d[1:] != d[:-1]))


# Table 1's sliders slip only at ~0.5 mC, i.e. ~2 kV on the paper plant: drive it harder
# than the amplifier could, so that the comparison covers slips, reversals and minor loops.
@pytest.mark.parametrize(("preset", "v_scale"),
                         [("paper", 60.0), ("paper_strong", 1.0), ("euler_bernoulli", 60.0)])
def test_c_plant_equals_python_plant(preset, v_scale):
    params, hyst = load_plant(preset)
    ref = Plant(params, hyst.copy() if hyst else None, TS, 4)
    c = CPlant(params, hyst, TS, 4)
    x0 = (1e-6, -2e-4, 3e-8, 0.0)
    ref.reset(x0)
    c.reset(x0)
    V, F = _inputs()
    V = V * v_scale
    xc = c.run(V[: N // 2], F[: N // 2])  # half in one C call, half step by step
    xc = np.vstack([xc, [c.step(v, f) for v, f in zip(V[N // 2:].tolist(), F[N // 2:].tolist(),
                                                     strict=True)]])
    xp = np.array([ref.step(v, f) for v, f in zip(V.tolist(), F.tolist(), strict=True)])
    scale = np.max(np.abs(xp), axis=0)
    rel = np.max(np.abs(xc - xp), axis=0) / scale
    assert np.all(rel <= 1e-9), rel
    # the run exercised the hysteresis: many charge reversals, and every slider moved
    assert _reversals(xp[:, 2]) > 100
    if hyst is not None:
        assert np.allclose(c.slider_positions, ref.hysteresis.slider_positions,
                           rtol=1e-9, atol=1e-15)
        assert any(abs(d) > 0 for d in ref.hysteresis.slider_positions)  # slips happened
        assert c.hysteresis_voltage() == pytest.approx(ref.hysteresis_voltage(), rel=1e-9)
    assert c.steps == ref.steps == N
    assert c.t == ref.t
    assert c.y == pytest.approx(ref.y, rel=1e-9)


def test_c_plant_nonfinite_inputs_and_reset():
    params, hyst = load_plant("paper")
    c = CPlant(params, hyst, TS)
    ref = Plant(params, hyst.copy(), TS)
    for V, F in ((math.nan, 0.0), (5.0, math.inf), (-math.inf, math.nan), (3.0, 1e-6)):
        assert c.step(V, F) == ref.step(V, F)
    assert c.nonfinite_inputs == ref.nonfinite_inputs == 4
    assert np.all(np.isfinite(c.x))
    c.reset()
    assert c.nonfinite_inputs == 0 and c.steps == 0 and not np.any(c.x)
    with pytest.raises(ValueError, match="x0"):
        c.reset([0.0, math.nan, 0.0, 0.0])


def test_c_plant_rejects_bad_arguments():
    params, hyst = load_plant("paper")
    with pytest.raises(ValueError, match="substeps"):
        CPlant(params, hyst, TS, substeps=0)
    with pytest.raises(ValueError, match="Ts"):
        CPlant(params, hyst, -1.0)
    with pytest.raises(TypeError):
        CPlant({"m": 1.0}, hyst, TS)
    with pytest.raises(ValueError, match="engine"):
        make_plant(params, hyst, TS, engine="fortran")
    assert isinstance(make_plant(params, hyst, TS, engine="python"), Plant)


def test_c_plant_linearized_matches_reference():
    params, hyst = load_plant("paper")
    for a, b in zip(CPlant(params, hyst, TS).linearized(),
                    Plant(params, hyst.copy(), TS).linearized(), strict=True):
        np.testing.assert_array_equal(a, b)
