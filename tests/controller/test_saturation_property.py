"""|u| <= 80 V and finite, always: random, huge, tiny, NaN and infinite inputs."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from piezoctl.laws.controller import FAULT_MASK, STATUS_BITS, Icsmc, backend

ADVERSARIAL = [0.0, -0.0, 1e-300, -1e-300, 5e-324, 1e-45, 1e-30, 1e30, -1e30, 3.4e38, -3.4e38,
               1e300, -1e300, 1.7976931348623157e308, math.nan, math.inf, -math.inf]
any_float = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.sampled_from(ADVERSARIAL))


@pytest.fixture(scope="module")
def controllers(precision, paper_params):
    prec = precision
    return [Icsmc(paper_params, prec), Icsmc(paper_params.with_(antiwindup=False), prec),
            Icsmc(paper_params.with_(mrc=None, u_limit=10.0), prec)]


@settings(max_examples=3000, deadline=None)
@given(x=st.lists(any_float, min_size=4, max_size=4), r=any_float)
def test_output_always_finite_and_saturated(controllers, baselines, x, r):
    """The ICSMC and the baselines (CSMC, IVSC, LQR; conftest.py), both builds."""
    for c in controllers + baselines:
        out = c.step(x, r)
        assert math.isfinite(out.u)
        assert abs(out.u) <= c.params.u_limit <= 80.0
        if not all(math.isfinite(v) for v in (*x, r)):
            assert out.u == 0.0 and out.status & STATUS_BITS["FAULT_INPUT"]


def test_random_sequences_keep_limits_and_recover(paper_params):
    rng = np.random.default_rng(0)
    for prec in ("f64", "f32"):
        c = Icsmc(paper_params, prec)
        for k in range(20000):
            exp = rng.uniform(-12, 3)
            x = rng.normal(size=4) * 10.0**exp
            if k % 97 == 0:
                x[rng.integers(4)] = rng.choice([math.nan, math.inf, -math.inf])
            out = c.step(x, rng.normal() * 1e-5)
            assert math.isfinite(out.u) and abs(out.u) <= 80.0
        # after all that abuse, normal inputs give normal (unfaulted) output again
        c.reset()
        out = c.step([0, 0, 0, 0], 1e-5)
        assert out.status & FAULT_MASK == 0 and 0 < abs(out.u) < 80


def test_nan_input_does_not_touch_integral(paper_params):
    c = Icsmc(paper_params)
    z1 = c.step([0, 0, 0, 0], 1e-5).z
    bad = c.step([math.nan, 0, 0, 0], 1e-5)
    assert bad.u == 0.0 and bad.z == z1
    assert c.step([0, 0, 0, 0], 1e-5).z == pytest.approx(2 * z1)


@pytest.mark.parametrize("field,value", [
    ("Ts", math.nan), ("Ts", 0.0), ("lam", -1e-5), ("lam", math.inf), ("u_limit", 80.1),
    ("u_limit", 0.0), ("beta_bar", math.nan), ("c", (1, 2, 3, math.inf, 5)),
    ("delta", (0.1, 0.1, 0.0, 0.1)), ("cb_bar", 0.0),
])
def test_invalid_parameters_rejected(paper_params, field, value):
    with pytest.raises(ValueError):
        Icsmc(paper_params.with_(**{field: value}))


def test_failed_init_outputs_zero_volts(paper_params):
    """Straight at the C API: a rejected init leaves an instance that outputs 0 V."""
    for prec in ("f64", "f32"):
        mod = backend(prec)
        p = paper_params.with_(u_limit=500.0).to_c(mod.ffi)
        inst = mod.ffi.new("pz_icsmc_t *")
        assert mod.lib.pz_icsmc_init(inst, p) == mod.lib.PZ_FAULT_PARAM
        i = mod.ffi.new("pz_icsmc_input_t *", {"x": [1e-4, 0, 0, 0], "r": 1e-5})
        o = mod.ffi.new("pz_icsmc_output_t *")
        assert mod.lib.pz_icsmc_step(inst, i, o) & mod.lib.PZ_FAULT_PARAM
        assert o.u == 0.0


def test_corrupted_state_latches_until_reset(paper_params):
    c = Icsmc(paper_params)
    c.step([0, 0, 0, 0], 1e-5)
    c._inst.z_hi = math.nan  # e.g. a memory upset
    out = c.step([0, 0, 0, 0], 1e-5)
    assert out.u == 0.0 and out.status & STATUS_BITS["FAULT_STATE"]
    assert c.step([0, 0, 0, 0], 1e-5).status & STATUS_BITS["FAULT_STATE"]
    c.reset()
    assert c.step([0, 0, 0, 0], 1e-5).status & FAULT_MASK == 0


def test_lower_limit_respected(paper_params):
    c = Icsmc(paper_params.with_(u_limit=5.0))
    out = c.step([1e-3, 0, 0, 0], 0.0)
    assert abs(out.u) == 5.0 and out.status & STATUS_BITS["STATUS_SATURATED"]
