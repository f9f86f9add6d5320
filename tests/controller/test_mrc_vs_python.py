"""The C MRC estimator against the emulator's independent Python MRC model."""

from __future__ import annotations

import math

import numpy as np
import pytest
from piezoctl.laws.controller import MrcEstimator, MrcParams
from piezoctl_emulator.hysteresis import MRCModel

F32_EPS = 2.0**-24  # unit roundoff of IEEE single
AREA = 0.0343 * 0.0524
H_P = 0.000267
TABLE1 = dict(beta=(0.30868e6, 0.23188e6, 0.18356e6, 0.41700e6),
              e_rc=(0.08996e6, 0.13515e6, 0.16048e6, 0.16529e6))


def charge_sequence(rng: np.random.Generator, n: int, q_max: float) -> np.ndarray:
    """Random walk with reversals, nested minor loops and occasional large excursions."""
    out = []
    q = 0.0
    while len(out) < n:
        # a decaying, nested set of turning points around a random centre
        centre = rng.uniform(-0.5, 0.5) * q_max
        amp = rng.uniform(0.1, 1.0) * q_max
        for level in range(rng.integers(2, 6)):
            target = centre + ((-1) ** level) * amp * 0.6**level
            steps = int(rng.integers(20, 200))
            out.extend(np.linspace(q, target, steps, endpoint=False) + rng.normal(0, 1e-3 * q_max, steps))
            q = target
    return np.array(out[:n])


def models(params: MrcParams, precision: str = "f64"):
    c = MrcEstimator(params, precision)
    py = MRCModel(params.beta, params.e_rc, params.gamma, params.h_p, params.area)
    return c, py


CASES = {
    "table1": MrcParams(TABLE1["beta"], TABLE1["e_rc"], 0.0, H_P, AREA),
    "table1+linear": MrcParams(TABLE1["beta"] + (1.67796e6,), TABLE1["e_rc"] + (math.inf,),
                               0.0, H_P, AREA),
    "gamma": MrcParams(TABLE1["beta"], TABLE1["e_rc"], 0.1, H_P, AREA),
    "eight": MrcParams(tuple(1e5 * (i + 1) for i in range(8)),
                       tuple(2e4 * (i + 1) for i in range(8)), -0.2, H_P, AREA),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_double_build_matches_python_to_1e9(case):
    params = CASES[case]
    rng = np.random.default_rng(abs(hash(case)) % 2**32)
    # slip happens near Q ~ 0.5 mC for Table 1: drive up to 2 mC so every element slips
    qs = charge_sequence(rng, 20_000, 2e-3)
    c, py = models(params)
    fc = np.array(c.run(qs))
    fp = np.array([py.update(q) for q in qs])
    scale = np.max(np.abs(fp))
    assert scale > 0
    # the sequence must actually exercise the hysteresis: the loop is not single-valued
    assert np.ptp(fp) > 0.5 * scale
    np.testing.assert_allclose(fc, fp, rtol=1e-9, atol=1e-9 * scale)


def test_sequence_exercises_slip_and_reversal():
    """Guard for the test above: with this sequence the output departs from linear."""
    params = CASES["table1"]
    rng = np.random.default_rng(7)
    qs = charge_sequence(rng, 5000, 2e-3)
    _, py = models(params)
    fp = np.array([py.update(q) for q in qs])
    linear = H_P * sum(params.beta) * qs / AREA
    assert np.max(np.abs(fp - linear)) > 0.3 * np.max(np.abs(fp))


@pytest.mark.parametrize("case", sorted(CASES))
def test_float32_build_within_derived_bound(case):
    """Bound: each element computes d = D - D_b, E = beta (1 + gamma d) d. In float32,
    D = Q / area carries <= 2 eps relative error, the subtraction <= eps (|D| + |D_b|),
    the products a few eps more; a slip resets D_b from the current D, so errors do not
    accumulate across reversals. With |D_b| <= |D|max + e_rc/beta <= 2 |D|max on these
    sequences, |f32 - f64| <= 8 eps h_p sum_i beta_i (1 + |gamma| |d|) 2 |D|max. The
    sum over elements adds h_p n eps max|E|."""
    params = CASES[case]
    rng = np.random.default_rng(3)
    qs = charge_sequence(rng, 20_000, 2e-3)
    c32, py = models(params, "f32")
    f32 = np.array(c32.run(qs))
    f64 = np.array([py.update(q) for q in qs])
    d_max = np.max(np.abs(qs)) / AREA
    growth = 1 + abs(params.gamma) * 4 * d_max
    bound = 8 * F32_EPS * H_P * sum(params.beta) * growth * 2 * d_max + \
        len(params.beta) * F32_EPS * np.max(np.abs(f64))
    err = np.max(np.abs(f32 - f64))
    assert err <= bound, (err, bound)
    # and the bound is not vacuous: it is a small fraction of the signal
    assert bound < 1e-4 * np.ptp(f64)


def test_peek_does_not_change_memory():
    params = CASES["table1"]
    c, _ = models(params)
    c.update(1.5e-3)
    c.update(-0.2e-3)  # slip, then reverse: memory matters
    before = c.peek(0.3e-3)
    c.peek(5e-3)       # would slip everything if committed
    assert c.peek(0.3e-3) == before


def test_nonfinite_charge_gives_zero_and_keeps_memory():
    params = CASES["table1"]
    c, _ = models(params)
    c.update(1.5e-3)
    ref = c.peek(1.0e-3)
    for bad in (math.nan, math.inf, -math.inf):
        assert c.update(bad) == 0.0
    assert c.peek(1.0e-3) == ref


@pytest.mark.parametrize("bad", [
    dict(beta=(-1.0,), e_rc=(1.0,)), dict(beta=(math.nan,), e_rc=(1.0,)),
    dict(beta=(1.0,), e_rc=(0.0,)), dict(beta=(1.0,), e_rc=(math.nan,)),
    dict(beta=(1.0e5,), e_rc=(1.0e5,), gamma=0.5),  # slip field unreachable for d < 0
])
def test_c_rejects_invalid_parameters(bad):
    with pytest.raises(ValueError):
        MrcEstimator(MrcParams(bad["beta"], bad["e_rc"], bad.get("gamma", 0.0), H_P, AREA))
