"""Fixtures of the controller tests: the baselines' paper presets and the C baselines in
the variants the safety properties run over."""

from __future__ import annotations

import pytest
from piezoctl.laws.baselines import Csmc, CsmcParams, Ivsc, IvscParams, Lqr, LqrParams

TS = 1e-4


@pytest.fixture(scope="module")
def csmc_params():
    return CsmcParams.from_toml("csmc_paper", Ts=TS)


@pytest.fixture(scope="module")
def ivsc_params():
    return IvscParams.from_toml("ivsc_paper", Ts=TS)


@pytest.fixture(scope="module")
def lqr_params():
    return LqrParams.from_toml("lqr_paper", Ts=TS)


@pytest.fixture(scope="module", params=["f64", "f32"])
def precision(request) -> str:
    """The controller build: each test using it runs with both."""
    return request.param


@pytest.fixture(scope="module")
def baselines(precision, csmc_params, ivsc_params, lqr_params):
    """CSMC, IVSC and LQR as in the paper and with the limiter, fhat, anti-windup off and a
    10 V limit."""
    prec = precision
    return [
        Csmc(csmc_params, prec),
        Csmc(csmc_params.with_(r_rate_max=0.0, mrc=None, u_limit=10.0), prec),
        Ivsc(ivsc_params, prec),
        Ivsc(ivsc_params.with_(antiwindup=False, mrc=None, u_limit=10.0), prec),
        Lqr(lqr_params, prec),
        Lqr(LqrParams.from_toml("lqr_paper", TS, use_fhat=True).with_(antiwindup=False,
                                                                       u_limit=10.0), prec),
    ]
