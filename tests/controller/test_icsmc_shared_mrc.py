"""pz_icsmc_step_fhat (the MRC evaluated once per period and shared with the observer)
gives bit for bit what pz_icsmc_step gives with its own MRC, when the shared estimate is
the same MRC at the same charge; with use_fhat = 0 the estimate is ignored."""

from __future__ import annotations

import math

import numpy as np
import pytest
from piezoctl.laws.controller import IcsmcParams, backend

TS = 1e-4
SCALE = np.array([2e-4, 2e-2, 4e-6, 2e-4])  # closed-loop magnitudes (saturation, slips)


@pytest.mark.parametrize("prec", ["f64", "f32"])
@pytest.mark.parametrize("use_fhat", [1, 0])
def test_shared_estimate_equals_own_mrc(prec, use_fhat):
    mod = backend(prec)
    ffi, lib = mod.ffi, mod.lib
    p = IcsmcParams.from_toml("icsmc_paper", Ts=TS)
    pc = p.to_c(ffi)
    pc.use_fhat = use_fhat
    own, shared = ffi.new("pz_icsmc_t *"), ffi.new("pz_icsmc_t *")
    mrc = ffi.new("pz_mrc_t *")
    assert lib.pz_icsmc_init(own, pc) == lib.PZ_OK
    assert lib.pz_icsmc_init(shared, pc) == lib.PZ_OK
    assert lib.pz_mrc_init(mrc, ffi.addressof(pc, "mrc")) == lib.PZ_OK
    rng = np.random.default_rng(5)
    i = ffi.new("pz_ctrl_input_t *")
    oa, ob = ffi.new("pz_ctrl_output_t *"), ffi.new("pz_ctrl_output_t *")
    f = ffi.new("pz_real *")
    held = slipped = 0
    for k in range(3000):
        x = rng.standard_normal(4) * SCALE * (1 + 4 * math.sin(k / 300) ** 2)
        i.x = list(x)
        i.r = 1e-5 if k > 20 else 0.0
        sa = lib.pz_icsmc_step(own, i, oa)
        assert lib.pz_mrc_update(mrc, i.x[2], f) == lib.PZ_OK
        sb = lib.pz_icsmc_step_fhat(shared, i, f[0] if use_fhat else math.nan, ob)
        assert sa == sb
        assert [oa.u, oa.u_unsat, oa.s, oa.z, oa.fhat] == [ob.u, ob.u_unsat, ob.s, ob.z, ob.fhat]
        held += bool(sa & lib.PZ_STATUS_INT_HELD)
        slipped += abs(oa.fhat) > 0
    assert held > 0  # the anti-windup path ran
    if use_fhat:
        assert slipped > 0
        # a non-finite shared estimate is an input fault: 0 V
        assert lib.pz_icsmc_step_fhat(shared, i, math.inf, ob) == lib.PZ_FAULT_INPUT
        assert ob.u == 0.0
