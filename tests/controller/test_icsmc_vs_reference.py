"""The C ICSMC against the independent Python implementation in tests/reference."""

from __future__ import annotations

import numpy as np
import pytest
from piezoctl.laws.controller import Icsmc

from tests.controller.laws import EVERY_VARIANT, python_mrc, variant
from tests.reference.icsmc_reference import ReferenceICSMC

# Typical magnitudes at the paper's operating point (10 um tip step): q ~ 1e-4 m,
# dq/dt ~ 1e-2 m/s, Q ~ 2e-6 C, dQ/dt ~ 1e-4 A.
SCALE = np.array([2e-4, 2e-2, 4e-6, 2e-4])


def random_inputs(rng, n, scale=SCALE):
    x = rng.normal(size=(n, 4)) * scale
    r = rng.choice([0.0, 1e-5, -1e-5], size=n) + rng.normal(size=n) * 2e-6 * (rng.random(n) < 0.5)
    return x, r


def run_both(params, x, r, precision="f64"):
    c = Icsmc(params, precision)
    ref = ReferenceICSMC.from_params(params)
    mrc = python_mrc(params)
    rows = []
    for xi, ri in zip(x, r):
        out = c.step(xi, ri)
        fhat = mrc.update(xi[2]) if mrc is not None else 0.0
        exp = ref.step(xi, ri, fhat)
        rows.append((out, exp, fhat))
    return rows


@EVERY_VARIANT
def test_same_output_on_random_states(paper_params, antiwindup, use_fhat):
    params = variant(paper_params, antiwindup, use_fhat)
    rng = np.random.default_rng(11)
    x, r = random_inputs(rng, 4000)
    rows = run_both(params, x, r)
    n_sat = n_held = 0
    for out, exp, fhat in rows:
        tol = 1e-9 * exp["scale"]
        assert abs(out.u_unsat - exp["u_unsat"]) <= tol, (out, exp)
        assert abs(out.u - exp["u"]) <= tol
        assert abs(out.z - exp["z"]) <= 1e-9 * max(abs(exp["z"]), 1e-12)
        assert abs(out.fhat - fhat) <= 1e-9 * max(abs(fhat), 1e-9)
        n_sat += abs(exp["u_unsat"]) > 80
        n_held += exp["held"]
    # the random states must exercise both the linear region and saturation
    assert n_sat > 100 and n_sat < len(rows) - 100
    if antiwindup:
        assert n_held > 0


def test_large_states_hit_fhat_slip(paper_params):
    """Charges in the mC range make the MRC elements slip: fhat is non-linear there."""
    rng = np.random.default_rng(5)
    x, r = random_inputs(rng, 2000, scale=np.array([1e-4, 1e-2, 1e-3, 1e-4]))
    rows = run_both(paper_params, x, r)
    for out, exp, _ in rows:
        assert abs(out.u_unsat - exp["u_unsat"]) <= 1e-9 * exp["scale"]


def test_float32_build_close_to_reference(paper_params):
    """float32: relative error of u ~ a few eps times the sum of |terms| (the terms of
    about +-500 V cancel to ~10 V): bound 64 eps * scale, eps = 2**-24."""
    rng = np.random.default_rng(2)
    x, r = random_inputs(rng, 2000, scale=SCALE * 0.2)
    rows = run_both(paper_params.with_(antiwindup=False), x.astype(np.float32).astype(float),
                    r.astype(np.float32).astype(float), precision="f32")
    worst = max(abs(out.u_unsat - exp["u_unsat"]) / exp["scale"] for out, exp, _ in rows)
    assert worst < 64 * 2.0**-24, worst


def test_reference_step_jump_is_linear_in_r(paper_params):
    """Eq. (23): at x = 0, z = 0 the reference enters u only through
    -(gbar c5 r) - (gtilde - gbar) c5 r s CB/lambda with s = c5 Ts r: check the C value
    against the closed form for one step."""
    c = Icsmc(paper_params.with_(mrc=None))
    p = paper_params
    r = 1e-5
    out = c.step([0, 0, 0, 0], r)
    s = p.c[4] * p.Ts * r
    sg = s * p.cb_bar / p.lam
    c5r = p.c[4] * r
    g_t = p.gamma_inf if c5r < 0 else p.gamma_sup
    u_d = p.beta_bar + p.gamma_bar * c5r + ((p.beta_sup - p.beta_bar) + (g_t - p.gamma_bar) * c5r
                                            + p.delta_d) * sg
    assert out.u == pytest.approx(-u_d, rel=1e-12)
