"""The learning feedforward's C (controller_c/src/pz_ilc.c, through cffi) against the
independent FFT reference tests/reference/ilc_reference.py: the same corrections sample by
sample, the same freeze decisions, the clamp, and the table read back, saved and loaded."""

from __future__ import annotations

import numpy as np
import pytest
from piezoctl.laws.learning import (
    Ilc,
    IlcParams,
    LearningError,
    convergence,
    learning_filter,
    load_table,
    save_table,
)

from tests.reference.ilc_reference import FROZEN_DONE, FROZEN_GROWTH, ReferenceIlc

N = 64


def _pair(precision="f64", H=6, gain=0.6, lead=3, **kw):
    L = learning_filter(None, gain, lead, N, H)
    p = dict(n=N, L=tuple(L), Q=(1.0,) * (H + 1), limit=3e-6, grow=0.0, periods=0)
    p.update(kw)
    ref = ReferenceIlc(n=p["n"], L=np.array(p["L"]), Q=np.array(p["Q"]), limit=p["limit"],
                       grow=p["grow"], periods=p["periods"])
    return Ilc(IlcParams(**p), precision), ref


def _drive(c_ilc, ref, errors):
    return np.array([(c_ilc.step(e), ref.step(e)) for e in errors])


def _periodic(periods, seed=0, noise=2e-7):
    rng = np.random.default_rng(seed)
    k = np.arange(N)
    base = 1e-6 * (np.sin(2 * np.pi * k / N) + 0.3 * np.cos(2 * np.pi * 3 * k / N + 0.4) + 0.2)
    return np.tile(base, periods) + rng.normal(0, noise, periods * N)


@pytest.mark.parametrize("H,lead", [(0, 0), (6, 3), (31, 10)])
def test_c_equals_the_reference_sample_by_sample_f64(H, lead):
    c_ilc, ref = _pair(H=H, lead=lead, Q=tuple(np.linspace(1.0, 0.5, H + 1)))
    out = _drive(c_ilc, ref, _periodic(9, seed=H))
    np.testing.assert_allclose(out[:, 0], out[:, 1], rtol=0, atol=1e-18)
    assert c_ilc.updates == ref.updates == 9
    np.testing.assert_allclose(c_ilc.table(), ref.table(), rtol=0, atol=1e-18)
    assert np.max(np.abs(out[N:, 0])) > 1e-7  # it learned something


def test_f32_build_follows_the_reference():
    c_ilc, ref = _pair("f32")
    out = _drive(c_ilc, ref, _periodic(6, seed=3))
    np.testing.assert_allclose(out[:, 0], out[:, 1], rtol=0, atol=2e-12)


def test_learning_converges_on_a_loop_it_inverts():
    """A loop y = P c + y0 with P = 0.8 e^{-j w 2} per harmonic, learned with L = 1 / P:
    the error at the learned harmonics falls to the noise (the point of the learning)."""
    H = 8
    h = np.arange(H + 1)
    P = 0.8 * np.exp(-1j * 2 * np.pi * h * 2 / N)
    L = learning_filter(P, 0.8, 0, N, H)
    assert convergence(P, L, np.ones(H + 1)).max() == pytest.approx(0.2)
    c_ilc = Ilc(IlcParams(n=N, L=tuple(L), Q=(1.0,) * (H + 1), limit=1e-5, grow=0.0,
                          periods=0), "f64")
    r = _periodic(1, noise=0)[:N]
    peaks = []
    for _ in range(8):
        c = c_ilc.table()  # what this period applies; y from it
        y = np.fft.irfft(np.fft.rfft(c) * np.r_[P, np.zeros(N // 2 + 1 - H - 1)], N)
        e = r - y
        applied = np.array([c_ilc.step(v) for v in e])
        # the update switches in at sample H + 1, its step blended out over N // 8 samples,
        # then the whole new table runs
        m = N // 8
        np.testing.assert_allclose(applied[H + 1 + m:], c[H + 1 + m:], rtol=0, atol=1e-18)
        peaks.append(np.max(np.abs(e)))
    assert peaks[-1] < 1e-4 * peaks[0]


def test_table_never_exceeds_the_limit():
    c_ilc, ref = _pair(limit=1e-6, gain=2.0)
    out = _drive(c_ilc, ref, np.full(N * 5, 1e-3))  # an error far beyond the limit
    assert np.max(np.abs(out[:, 0])) <= 1e-6
    assert np.max(np.abs(out[:, 0])) == pytest.approx(1e-6, rel=1e-12)
    np.testing.assert_allclose(out[:, 0], out[:, 1], rtol=0, atol=1e-15)


def test_learning_freezes_after_periods_and_replays():
    c_ilc, ref = _pair(periods=3)
    out = _drive(c_ilc, ref, _periodic(7, seed=5))
    assert c_ilc.updates == 3 and c_ilc.frozen == FROZEN_DONE == ref.frozen
    np.testing.assert_array_equal(out[-2 * N:-N, 0], out[-N:, 0])
    np.testing.assert_allclose(out[:, 0], out[:, 1], rtol=0, atol=1e-18)


def test_growing_error_freezes_the_learning_and_says_so():
    c_ilc, ref = _pair(grow=1.5)
    base = _periodic(1, noise=0)[:N]
    e = np.concatenate([base, base * 0.5, base * 1.0, base * 2.0, base, base])
    out = _drive(c_ilc, ref, e)
    assert c_ilc.frozen & FROZEN_GROWTH and ref.frozen & FROZEN_GROWTH
    # periods 0 and 1 taught; period 2's peak is 2x the best (period 1): frozen untaught
    assert c_ilc.updates == ref.updates == 2
    assert "error grew" in c_ilc.frozen_why()
    np.testing.assert_allclose(out[:, 0], out[:, 1], rtol=0, atol=1e-18)
    np.testing.assert_array_equal(out[-N:, 0], out[-2 * N:-N, 0])


def test_non_finite_and_held_samples_teach_nothing():
    c_ilc, _ = _pair()
    for _ in range(N):
        c_ilc.step(float("nan"))
    for _ in range(N):
        c_ilc.step(1e-6, hold=True)
    np.testing.assert_array_equal(c_ilc.table(), 0.0)


def test_table_saved_and_loaded_starts_a_run_already_learned(tmp_path):
    c_ilc, _ = _pair(limit=1e-5)  # not clipped: the table is its harmonics exactly
    for e in _periodic(6, seed=7):
        c_ilc.step(e)
    learned = c_ilc.table()
    assert np.max(np.abs(learned)) < 1e-5
    path = save_table(tmp_path, learned, 10000.0)
    assert path.name == "learning_table.csv"
    np.testing.assert_array_equal(load_table(tmp_path, N, 1e-5), learned)
    L = learning_filter(None, 0.6, 3, N, 6)
    later = Ilc(IlcParams(n=N, L=tuple(L), Q=(1.0,) * 7, limit=1e-5, table=str(path)), "f64")
    first = np.array([later.step(0.0) for _ in range(N)])
    np.testing.assert_allclose(first, learned, rtol=0, atol=1e-15)  # already learned
    with pytest.raises(LearningError, match="has 64 samples, the period has 65"):
        load_table(path, 65, 3e-6)
    with pytest.raises(LearningError, match="beyond learning.limit"):
        load_table(path, N, 1e-9)


def test_restart_drops_the_partial_period():
    c_ilc, ref = _pair()
    _drive(c_ilc, ref, _periodic(3, seed=9))
    before = c_ilc.table()
    for e in np.full(10, 1e-6):  # a reference jump mid-period
        c_ilc.step(e)
    c_ilc.restart()
    np.testing.assert_array_equal(c_ilc.table(), before)
    replay = np.array([c_ilc.step(0.0) for _ in range(N)])
    np.testing.assert_allclose(replay, before, rtol=0, atol=1e-18)


@pytest.mark.parametrize("kw", [dict(Q=(1.5,) * 7), dict(n=13), dict(limit=0.0),
                                dict(grow=0.5), dict(L=(0.5 + 0.1j,) + (0.5,) * 6)])
def test_invalid_parameters_are_refused(kw):
    L = learning_filter(None, 0.6, 3, N, 6)
    p = dict(n=N, L=tuple(L), Q=(1.0,) * 7, limit=3e-6)
    p.update(kw)
    with pytest.raises(LearningError, match="refused by the C"):
        Ilc(IlcParams(**p), "f64")
