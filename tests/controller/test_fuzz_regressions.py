"""Regression tests for the edge cases the fuzzers found (issue 8.5), and the C API
conventions of pz/pz_control.h (issue 9.5): never-initialised instances are refused,
parameters that would fault every step are refused at init, an overflowing observer says
so, and the Python message decoder raises the protocol's error.
"""

from __future__ import annotations

import math

import pytest
from piezoctl.laws.baselines import CsmcParams, IvscParams, LqrParams
from piezoctl.laws.controller import IcsmcParams, MrcParams, backend
from piezoctl.observer import load_observer_design
from piezoctl_core.protocol import Frame, ProtocolError, decode_message

TS = 1e-4
PRECISIONS = ("f64", "f32")
KINDS = ("icsmc", "csmc", "ivsc", "lqr")
TABLE1 = MrcParams(beta=(0.30868e6, 0.23188e6, 0.18356e6, 0.41700e6),
                   e_rc=(0.08996e6, 0.13515e6, 0.16048e6, 0.16529e6),
                   gamma=0.0, h_p=0.000267, area=0.0343 * 0.0524)


def _params(kind: str):
    return {"icsmc": lambda: IcsmcParams.from_toml("icsmc_paper", Ts=TS),
            "csmc": lambda: CsmcParams.from_toml("csmc_paper", Ts=TS),
            "ivsc": lambda: IvscParams.from_toml("ivsc_paper", Ts=TS),
            "lqr": lambda: LqrParams.from_toml("lqr_paper", Ts=TS)}[kind]()


@pytest.mark.parametrize("prec", PRECISIONS)
@pytest.mark.parametrize("kind", KINDS)
def test_zeroed_controller_is_refused_until_init(kind, prec):
    mod = backend(prec)
    ffi, lib = mod.ffi, mod.lib
    inst = ffi.new(f"pz_{kind}_t *")  # zeroed memory: init never ran
    i = ffi.new("pz_ctrl_input_t *", {"x": [1e-4, 0, 0, 0], "r": 1e-5})
    o = ffi.new("pz_ctrl_output_t *", {"u": 7.0})
    step = getattr(lib, f"pz_{kind}_step")
    assert step(inst, i, o) == lib.PZ_FAULT_UNINIT
    assert o.u == 0.0 and o.status == lib.PZ_FAULT_UNINIT
    assert getattr(lib, f"pz_{kind}_reset")(inst) == lib.PZ_FAULT_UNINIT
    assert step(inst, i, o) == lib.PZ_FAULT_UNINIT  # reset does not make it initialised
    assert getattr(lib, f"pz_{kind}_reset")(ffi.NULL) == lib.PZ_FAULT_UNINIT
    assert getattr(lib, f"pz_{kind}_init")(ffi.NULL, ffi.NULL) == lib.PZ_FAULT_UNINIT
    assert getattr(lib, f"pz_{kind}_init")(inst, ffi.NULL) == lib.PZ_FAULT_PARAM
    assert step(inst, i, o) == lib.PZ_FAULT_PARAM and o.u == 0.0
    assert getattr(lib, f"pz_{kind}_init")(inst, _params(kind).to_c(ffi)) == lib.PZ_OK
    assert step(inst, i, o) & lib.PZ_FAULT_MASK == 0


@pytest.mark.parametrize("prec", PRECISIONS)
def test_zeroed_observer_and_mrc_are_refused(prec):
    mod = backend(prec)
    ffi, lib = mod.ffi, mod.lib
    obs = ffi.new("pz_observer_t *")
    meas = ffi.new("pz_observer_meas_t *", {"y": [0.0, 0.0, 0.0]})
    out = ffi.new("pz_observer_output_t *")
    assert lib.pz_observer_correct(obs, meas, out) == lib.PZ_FAULT_UNINIT
    assert all(math.isnan(v) for v in out.x)
    assert lib.pz_observer_predict(obs, 1.0) == lib.PZ_FAULT_UNINIT
    assert lib.pz_observer_reset(obs, ffi.NULL) == lib.PZ_FAULT_UNINIT
    x = ffi.new("pz_real[4]")
    lib.pz_observer_get_state(obs, x)
    assert all(math.isnan(v) for v in x)

    mrc = ffi.new("pz_mrc_t *")
    f = ffi.new("pz_real *", 3.0)
    assert lib.pz_mrc_update(mrc, 1e-6, f) == lib.PZ_FAULT_UNINIT and f[0] == 0.0
    assert lib.pz_mrc_peek(mrc, 1e-6, f) == lib.PZ_FAULT_UNINIT
    assert lib.pz_mrc_reset(mrc) == lib.PZ_FAULT_UNINIT
    assert lib.pz_mrc_init(mrc, TABLE1.to_c(ffi)) == lib.PZ_OK
    assert lib.pz_mrc_update(mrc, 1e-6, f) == lib.PZ_OK and f[0] != 0.0
    assert lib.pz_mrc_update(mrc, math.nan, f) == lib.PZ_FAULT_INPUT and f[0] == 0.0


@pytest.mark.parametrize("prec", PRECISIONS)
def test_subnormal_mrc_area_is_rejected_at_init(prec):
    """float32 area = 1e-45 is a subnormal: 1/area = inf, so every step used to fault."""
    mod = backend(prec)
    ffi, lib = mod.ffi, mod.lib
    bad = MrcParams(TABLE1.beta, TABLE1.e_rc, TABLE1.gamma, TABLE1.h_p, area=1e-45)
    c = bad.to_c(ffi)
    if prec == "f32":
        assert lib.pz_mrc_check_params(c) == lib.PZ_FAULT_PARAM
        assert lib.pz_mrc_init(ffi.new("pz_mrc_t *"), c) == lib.PZ_FAULT_PARAM
        p = IcsmcParams.from_toml("icsmc_paper", Ts=TS)
        pc = p.to_c(ffi)
        pc.mrc = c[0]
        pc.use_fhat = 1
        assert lib.pz_icsmc_init(ffi.new("pz_icsmc_t *"), pc) == lib.PZ_FAULT_PARAM
    else:
        # in double 1e-45 is a normal number with a finite reciprocal: valid, and it runs
        m = ffi.new("pz_mrc_t *")
        assert lib.pz_mrc_init(m, c) == lib.PZ_OK
        f = ffi.new("pz_real *")
        assert lib.pz_mrc_update(m, 1e-6, f) == lib.PZ_OK and math.isfinite(f[0])


@pytest.mark.parametrize("prec", PRECISIONS)
@pytest.mark.parametrize("scale", ["max", 1e300, 2.0**101, 0.0, 2.0**-101])
def test_observer_scales_outside_the_range_are_rejected(prec, scale):
    mod = backend(prec)
    ffi, lib = mod.ffi, mod.lib
    d = load_observer_design("paper_kalman", TS)
    c = d.to_c(ffi)
    big = 1.7976931348623157e308 if prec == "f64" else 3.4028234663852886e38
    c.x_scale[1] = big if scale == "max" else scale
    assert lib.pz_observer_check_params(c) == lib.PZ_FAULT_PARAM
    assert lib.pz_observer_init(ffi.new("pz_observer_t *"), c) == lib.PZ_FAULT_PARAM


@pytest.mark.parametrize("prec", PRECISIONS)
def test_observer_never_outputs_inf_with_status_ok(prec):
    """The largest allowed scale and measurements up to 1e300: the estimate is finite, or
    the status says why not."""
    mod = backend(prec)
    ffi, lib = mod.ffi, mod.lib
    d = load_observer_design("paper_kalman", TS)
    c = d.to_c(ffi)
    for i in range(4):
        c.x_scale[i] = 2.0**100
    obs = ffi.new("pz_observer_t *")
    assert lib.pz_observer_init(obs, c) == lib.PZ_OK
    out = ffi.new("pz_observer_output_t *")
    for y in (1e-6, 1e30, 1e38, 1e300, -1e300, 3e38):
        meas = ffi.new("pz_observer_meas_t *", {"y": [y, y, y]})
        st = lib.pz_observer_correct(obs, meas, out)
        finite = all(math.isfinite(v) for v in list(out.x) + list(out.innov) + [out.fhat])
        assert finite or st & lib.PZ_FAULT_MASK, (y, st, list(out.x))
        st = lib.pz_observer_predict(obs, 80.0)
        x = ffi.new("pz_real[4]")
        lib.pz_observer_get_state(obs, x)
        assert all(math.isfinite(v) for v in x) or st & lib.PZ_FAULT_MASK


def test_status_strings():
    lib = backend("f64").lib
    ffi = backend("f64").ffi
    s = lambda v: ffi.string(lib.pz_status_str(v)).decode()  # noqa: E731
    assert s(lib.PZ_OK) == "ok"
    assert s(lib.PZ_FAULT_UNINIT | lib.PZ_FAULT_INPUT).startswith("not initialised")
    assert s(lib.PZ_FAULT_INPUT | lib.PZ_STATUS_SATURATED) == "non-finite input"
    assert s(lib.PZ_STATUS_SATURATED) == "saturated"
    assert s(0x0080) == "unknown fault"


@pytest.mark.parametrize("frame", [Frame(0x05, 0, b""), Frame(0x7F, 3, b"\x01\x02")])
def test_decode_message_unknown_id_raises_protocol_error(frame):
    with pytest.raises(ProtocolError, match="UNKNOWN_MSG"):
        decode_message(frame)
