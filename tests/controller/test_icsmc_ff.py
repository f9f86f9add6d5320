"""The C ICSMC with reference feedforward (kind icsmc_ff) against the independent Python
implementation in tests/reference/icsmc_ff_reference.py, its safety properties (|u| <= the
limit, NaN -> 0 V), and the host's feedforward reference (piezoctl.laws.ffref)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from piezoctl.laws.controller import FAULT_MASK, STATUS_BITS
from piezoctl.laws.ffref import feedforward_reference
from piezoctl.laws.icsmc_ff import IcsmcFf, IcsmcFfParams
from piezoctl_core.experiment import Experiment, Reference

from tests.controller.laws import EVERY_VARIANT, python_mrc, variant
from tests.controller.test_saturation_property import any_float
from tests.reference.icsmc_ff_reference import ReferenceICSMCFF

TS = 1e-4
# State magnitudes while tracking 10 um at up to 5 Hz on paper_strong (x_d of a 5 Hz sine:
# q ~ 2e-5 m, dq/dt ~ 3e-3 m/s, Q ~ 3e-7 C, dQ/dt ~ 7e-5 A) and derivative magnitudes of
# that sine: A w^j, w = 2 pi 5.
X_SCALE = np.array([2e-5, 3e-3, 3e-7, 7e-5])
W = 2 * math.pi * 5.0
RD_SCALE = 1e-5 * np.array([W, W**2, W**3, W**4])


@pytest.fixture(scope="module")
def ff_params() -> IcsmcFfParams:
    return IcsmcFfParams.from_toml("icsmc_auto_strong_ff", Ts=TS)


def _inputs(rng, n, params, scale=1.0):
    """References and derivatives of the tracking magnitudes, states near x_d: errors of
    1e-5 to 1 times the state magnitudes (the law's linear region to saturation)."""
    from tests.reference.icsmc_ff_reference import model_inverse

    r = rng.normal(size=n) * 1e-5
    rd = rng.normal(size=(n, 4)) * RD_SCALE * scale
    err = rng.normal(size=(n, 4)) * X_SCALE * 10.0 ** rng.uniform(-5, 0, size=(n, 1))
    x = np.array([model_inverse(params.model, params.phi_l, ri, di)[0]
                  for ri, di in zip(r, rd, strict=True)]) + err
    return x, r, rd


def _run_both(params, x, r, rd, precision="f64"):
    c = IcsmcFf(params, precision)
    ref = ReferenceICSMCFF.from_params(params)
    mrc = python_mrc(params)
    rows = []
    for xi, ri, di in zip(x, r, rd, strict=True):
        out = c.step_ff(xi, ri, di)
        fhat = mrc.update(xi[2]) if mrc is not None else 0.0
        rows.append((out, ref.step(xi, ri, di, fhat), c.feedforward_state))
    return rows


@EVERY_VARIANT
def test_same_output_as_reference_f64(ff_params, antiwindup, use_fhat):
    params = variant(ff_params, antiwindup, use_fhat)
    rng = np.random.default_rng(3)
    x, r, rd = _inputs(rng, 3000, params)
    rows = _run_both(params, x, r, rd)
    n_sat = n_held = 0
    for out, exp, (xd, u_lin) in rows:
        tol = 1e-9 * exp["scale"]  # double rounding: ~1e-15 relative, 1e-9 leaves 6 decades
        assert abs(out.u_unsat - exp["u_unsat"]) <= tol, (out, exp)
        assert abs(out.u - exp["u"]) <= tol
        assert abs(out.z - exp["z"]) <= 1e-9 * max(abs(exp["z"]), 1e-12)
        assert abs(u_lin - exp["u_lin"]) <= 1e-9 * exp["scale"]
        assert np.allclose(xd, exp["xd"], rtol=1e-9, atol=1e-30)
        n_sat += abs(exp["u_unsat"]) > 80
        n_held += exp["held"]
    # the inputs exercise the linear region and saturation
    assert 100 < n_sat < len(rows) - 100
    if antiwindup:
        assert n_held > 0


def test_float32_build_within_derived_bound(ff_params):
    """float32: each term of u carries the rounding of its parameters (the coefficients of
    the inverse are products of <= 4 rounded numbers) and of <= ~25 operations on its path
    (x_d: 5, e: 1, s: 5, w: 9, w s: 1, the sum of u: 5), so |u_f32 - u| <= ~32 eps times
    the sum of |terms| to first order; bound 64 eps * scale, eps = 2**-24 (as the ICSMC's
    own f32 test)."""
    rng = np.random.default_rng(7)
    x, r, rd = _inputs(rng, 2000, ff_params)
    f32 = [np.asarray(a, dtype=np.float32).astype(float) for a in (x, r, rd)]
    rows = _run_both(ff_params.with_(antiwindup=False), *f32, precision="f32")
    worst = max(abs(out.u_unsat - exp["u_unsat"]) / exp["scale"] for out, exp, _ in rows)
    assert worst < 64 * 2.0**-24, worst


def test_static_inverse_is_the_icsmc_reference_term(ff_params):
    """At constant r (derivatives 0) the inverse's voltage and state satisfy the identity of
    the header, u_lin + abar . x_d = -gbar c5 r (the feedback-only ICSMC's reference term:
    the nominal model's DC gain), and at x = x_d the law is u_lin - bbar (e = 0, z = 0)."""
    p = ff_params.with_(mrc=None)
    for r in (7e-6, -3e-6):
        ff = IcsmcFf(p)
        ff.step_ff([0.0] * 4, r, [0.0] * 4)
        xd, u_lin = ff.feedforward_state
        lin = float(np.dot(p.alpha_bar, xd))
        scale = abs(u_lin) + float(np.sum(np.abs(np.multiply(p.alpha_bar, xd))))
        # the preset prints alpha_bar, gamma_bar with 10 significant digits (5e-10 relative
        # each): the identity holds to ~1e-9 of the sum of |terms|
        assert abs(u_lin + lin + p.gamma_bar * p.c[4] * r) <= 1e-9 * scale
        ff.reset()
        out = ff.step_ff(xd, r, [0.0] * 4)
        assert out.u_unsat == pytest.approx(u_lin - p.beta_bar, rel=1e-9)


@settings(max_examples=1500, deadline=None)
@given(x=st.lists(any_float, min_size=4, max_size=4), r=any_float,
       rd=st.lists(any_float, min_size=4, max_size=4))
def test_output_always_finite_and_saturated(ff_params, x, r, rd):
    for prec in ("f64", "f32"):
        for p in (ff_params, ff_params.with_(antiwindup=False, mrc=None, u_limit=10.0)):
            c = _controllers(p, prec)
            out = c.step_ff(x, r, rd)
            assert math.isfinite(out.u) and abs(out.u) <= p.u_limit <= 80.0
            if not all(math.isfinite(v) for v in (*x, r, *rd)):
                assert out.u == 0.0 and out.status & STATUS_BITS["FAULT_INPUT"]


_CACHE: dict = {}


def _controllers(p, prec):
    key = (id(p), prec)
    if key not in _CACHE:
        _CACHE[key] = (p, IcsmcFf(p, prec))
    return _CACHE[key][1]


def test_nan_derivative_is_an_input_fault_and_leaves_the_integral(ff_params):
    c = IcsmcFf(ff_params)
    z1 = c.step_ff([0.0] * 4, 1e-5, [0.0] * 4).z
    bad = c.step_ff([0.0] * 4, 1e-5, [0.0, math.nan, 0.0, 0.0])
    assert bad.u == 0.0 and bad.status & STATUS_BITS["FAULT_INPUT"] and bad.z == z1
    assert c.step_ff([0.0] * 4, 1e-5, [0.0] * 4).z == pytest.approx(2 * z1)
    c._inst.z_hi = math.nan  # a corrupted integral outranks the bad input, latched
    assert c.step_ff([0.0] * 4, 1e-5, [math.inf] * 4).status & STATUS_BITS["FAULT_STATE"]
    assert c.step_ff([0.0] * 4, 1e-5, [0.0] * 4).status & STATUS_BITS["FAULT_STATE"]
    c.reset()
    assert c.step_ff([0.0] * 4, 1e-5, [0.0] * 4).status & FAULT_MASK == 0


def test_huge_finite_derivatives_are_numeric_not_input(ff_params):
    out = IcsmcFf(ff_params, "f32").step_ff([0.0] * 4, 1e-5, [3e38] * 4)
    assert out.u == 0.0 and out.status & STATUS_BITS["FAULT_NUMERIC"]


@pytest.mark.parametrize("field,value", [("m", 0.0), ("L", -1.0), ("k1", 0.0),
                                         ("k2", math.nan), ("R", math.inf)])
def test_invalid_model_rejected(ff_params, field, value):
    with pytest.raises(ValueError):
        IcsmcFf(ff_params.with_(model=replace(ff_params.model, **{field: value})))


def test_plain_step_on_an_ff_instance_is_the_static_inverse(ff_params):
    """pz_icsmc_step on an ff instance = pz_icsmc_ff_step with derivatives 0."""
    a, b = IcsmcFf(ff_params), IcsmcFf(ff_params)
    rng = np.random.default_rng(1)
    for _ in range(200):
        x, r = rng.normal(size=4) * X_SCALE, rng.normal() * 1e-5
        o1 = a.step_ff(x, r, [0.0] * 4)
        i, o = b._in, b._out
        i.x[0], i.x[1], i.x[2], i.x[3] = x
        i.r = r
        b.lib.pz_icsmc_step(b._inst, b.ffi.cast("pz_icsmc_input_t *", i), o)
        assert o.u_unsat == o1.u_unsat


def _fd(ref, t, j, h, smooth):
    """j-th derivative of r_f^(j-1) by a central difference (step h)."""
    p = feedforward_reference(ref, t + h, smooth)[j - 1]
    m = feedforward_reference(ref, t - h, smooth)[j - 1]
    return (p - m) / (2 * h)


@pytest.mark.parametrize("ref", [
    Reference(kind="sine", amplitude=1e-5, frequency=5.0, t0=0.1, phase=0.3, offset=2e-6),
    Reference(kind="step", amplitude=1e-5, t0=0.1, offset=-1e-6),
    Reference(kind="square", amplitude=1e-5, frequency=2.0, t0=0.1),
])
def test_feedforward_reference_is_consistent_and_ends_at_the_reference(ref):
    """Each derivative is the time derivative of the one before (central differences,
    relative 1e-4 of the derivative's scale), and r_f = r outside the smoothing windows."""
    T = 0.02
    scale = [max(abs(feedforward_reference(ref, t, T)[j]) for t in np.linspace(0, 1, 2001))
             for j in range(5)]
    for t in np.linspace(0.0, 1.0, 397):
        for j in range(1, 5):
            assert abs(_fd(ref, t, j, 1e-6, T) - feedforward_reference(ref, t, T)[j]) <= \
                1e-4 * scale[j] + 1e-3 * scale[j] * (j == 4), (t, j)
    for t in (0.05, 0.13, 0.3, 0.62, 0.97):
        assert feedforward_reference(ref, t, T)[0] == pytest.approx(ref(t), abs=1e-18)


def test_engines_identical_with_the_feedforward():
    """The C batch engine and the Python loop give the same log to the last bit."""
    from piezoctl.engines.sim import simulate

    for prec in ("f64", "f32"):
        exp = replace(Experiment.load("track_sine_5hz_strong"),
                      controller="icsmc_auto_strong_ff", duration=0.05, precision=prec)
        a, b = simulate(exp, engine="c").log, simulate(exp, engine="python").log
        for col in ("r", "y", "u", "u_unsat", "s", "z", "fhat", "status"):
            assert np.array_equal(a[col], b[col]), (prec, col)
