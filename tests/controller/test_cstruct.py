"""piezoctl.cstruct.pack fills the C parameter structs by field name, and refuses gaps."""

from __future__ import annotations

from types import SimpleNamespace

import pytest
from piezoctl.cstruct import pack
from piezoctl.laws.baselines import LqrParams
from piezoctl.laws.controller import IcsmcParams, backend
from piezoctl.observer import load_observer_design


@pytest.mark.parametrize("precision", ["f64", "f32"])
def test_icsmc_struct_has_every_value_by_name(precision):
    ffi = backend(precision).ffi
    p = IcsmcParams.from_toml("icsmc_paper", Ts=1e-4)
    c = p.to_c(ffi)
    close = (lambda a, b: a == pytest.approx(b, rel=1e-7)) if precision == "f32" else \
        (lambda a, b: a == b)
    assert close(c.Ts, p.Ts) and close(getattr(c, "lambda"), p.lam)
    assert close(c.cb_bar, p.cb_bar) and close(c.gamma_inf, p.gamma_inf)
    assert [close(c.c[i], p.c[i]) for i in range(5)] == [True] * 5
    assert [close(c.alpha_sup[i], p.alpha_sup[i]) for i in range(4)] == [True] * 4
    assert c.antiwindup == 1 and c.use_fhat == 1
    assert c.mrc.n_elements == len(p.mrc.beta) == 4
    assert [close(c.mrc.beta[i], p.mrc.beta[i]) for i in range(4)] == [True] * 4
    assert c.mrc.beta[4] == 0.0  # unused elements stay zero
    assert close(c.mrc.area, p.mrc.area)


def test_no_mrc_leaves_the_struct_zero():
    ffi = backend("f64").ffi
    c = LqrParams.from_toml("lqr_paper", 1e-4).with_(mrc=None).to_c(ffi)
    assert c.use_fhat == 0 and c.mrc.n_elements == 0 and c.mrc.h_p == 0.0


def test_observer_matrices_are_filled_row_by_row():
    d = load_observer_design("paper_kalman", 1e-4)
    c = d.to_c(backend("f64").ffi)
    m = d.scaled()
    for i in range(4):
        assert [c.ad_delta[i][k] for k in range(4)] == [float(v) for v in m["ad_delta"][i]]
        assert [c.l[i][j] for j in range(3)] == [float(v) for v in m["l"][i]]
    assert [c.c[j][1] for j in range(3)] == [float(v) for v in m["c"][:, 1]]
    assert c.channel_mask == d.channel_mask


def test_a_field_nothing_provides_is_an_error():
    ffi = backend("f64").ffi
    src = SimpleNamespace(Ts=1e-4, phi_l=0.09, k=[1.0] * 5, u_limit=80.0, antiwindup=True)
    with pytest.raises(AttributeError, match=r"pz_lqr_params_t\.mrc"):
        pack(ffi, "pz_lqr_params_t", src, use_fhat=0)
    with pytest.raises(ValueError, match=r"pz_lqr_params_t\.k: 6 values"):
        pack(ffi, "pz_lqr_params_t", SimpleNamespace(**{**vars(src), "k": [1.0] * 6}),
             use_fhat=0, mrc=None)
