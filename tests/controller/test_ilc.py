"""The learning feedforward's C (controller_c/src/pz_ilc.c, through cffi) against the
independent batch reference tests/reference/ilc_reference.py: the same corrections sample by
sample, the same freeze decisions, the clamp, and the table read back, saved and loaded."""

from __future__ import annotations

import numpy as np
import pytest
from piezoctl.laws.learning import Ilc, IlcParams, LearningError, load_table, save_table

from tests.reference.ilc_reference import FROZEN_DONE, FROZEN_GROWTH, ReferenceIlc


def _pair(precision="f64", **kw):
    p = dict(n=64, gain=0.6, lead=5, half=3, limit=3e-6, grow=0.0, periods=0)
    p.update(kw)
    return Ilc(IlcParams(**p), precision), ReferenceIlc(**p)


def _drive(c_ilc, ref, errors):
    out = []
    for e in errors:
        out.append((c_ilc.step(e), ref.step(e)))
    return np.array(out)


@pytest.mark.parametrize("lead,half", [(0, 0), (5, 3), (63, 31), (17, 32)])
def test_c_equals_the_reference_sample_by_sample_f64(lead, half):
    c_ilc, ref = _pair(lead=lead, half=half, n=80 if half == 32 else 64)
    rng = np.random.default_rng(lead + half)
    # a periodic error plus noise: what a tracking loop measures
    n = ref.n
    e = np.tile(1e-6 * np.sin(2 * np.pi * np.arange(n) / n), 9) + rng.normal(0, 2e-7, 9 * n)
    out = _drive(c_ilc, ref, e)
    np.testing.assert_allclose(out[:, 0], out[:, 1], rtol=0, atol=1e-18)
    assert c_ilc.updates == ref.updates == 8
    np.testing.assert_allclose(c_ilc.table(), ref.table, rtol=0, atol=1e-18)
    assert np.any(out[n:, 0] != 0)  # it learned something


def test_f32_build_follows_the_reference():
    c_ilc, ref = _pair("f32")
    rng = np.random.default_rng(3)
    out = _drive(c_ilc, ref, rng.normal(0, 1e-6, 64 * 6))
    np.testing.assert_allclose(out[:, 0], out[:, 1], rtol=1e-5, atol=1e-12)


def test_table_never_exceeds_the_limit():
    c_ilc, ref = _pair(limit=1e-6, gain=2.0)
    out = _drive(c_ilc, ref, np.full(64 * 5, 1e-3))  # an error far beyond the limit
    assert np.max(np.abs(out[:, 0])) == pytest.approx(1e-6, rel=1e-12)
    np.testing.assert_array_equal(out[:, 0], out[:, 1])


def test_learning_freezes_after_periods_and_replays():
    c_ilc, ref = _pair(periods=3)
    rng = np.random.default_rng(5)
    out = _drive(c_ilc, ref, rng.normal(0, 1e-6, 64 * 7))
    assert c_ilc.updates == 3 and c_ilc.frozen == FROZEN_DONE == ref.frozen
    # after the freeze every period replays the same table
    last = out[-64:, 0]
    np.testing.assert_array_equal(out[-128:-64, 0], last)
    np.testing.assert_allclose(out[:, 0], out[:, 1], rtol=0, atol=1e-18)


def test_growing_error_freezes_the_learning():
    c_ilc, ref = _pair(grow=1.5)
    base = 1e-6 * np.sin(2 * np.pi * np.arange(64) / 64)
    e = np.concatenate([base, base, base * 1.2, base * 2.0, base * 2.0, base])
    out = _drive(c_ilc, ref, e)
    assert c_ilc.frozen & FROZEN_GROWTH and ref.frozen & FROZEN_GROWTH
    assert "error grew" in c_ilc.frozen_why()
    np.testing.assert_allclose(out[:, 0], out[:, 1], rtol=0, atol=1e-18)
    np.testing.assert_array_equal(out[-64:, 0], out[-128:-64, 0])


def test_non_finite_and_held_samples_teach_nothing():
    c_ilc, _ = _pair()
    for _ in range(64):
        c_ilc.step(float("nan"))
    for _ in range(64):
        c_ilc.step(1e-6, hold=True)
    np.testing.assert_array_equal(c_ilc.table(), 0.0)


def test_table_saved_and_loaded_starts_a_run_already_learned(tmp_path):
    c_ilc, _ = _pair()
    rng = np.random.default_rng(7)
    for e in np.tile(np.linspace(-1e-6, 1e-6, 64), 6) + rng.normal(0, 1e-8, 384):
        c_ilc.step(e)
    learned = c_ilc.table()
    path = save_table(tmp_path, learned, 10000.0)
    assert path.name == "learning_table.csv"
    loaded = load_table(tmp_path, 64, 3e-6)
    np.testing.assert_array_equal(loaded, learned)
    later = Ilc(IlcParams(n=64, gain=0.6, lead=5, half=3, limit=3e-6, table=str(path)), "f64")
    first = np.array([later.step(0.0) for _ in range(64)])
    np.testing.assert_array_equal(first, learned)  # period 0 replays the loaded table
    with pytest.raises(LearningError, match="has 64 samples, the period has 65"):
        load_table(path, 65, 3e-6)
    with pytest.raises(LearningError, match="beyond learning.limit"):
        load_table(path, 64, 1e-9)


def test_restart_replays_the_last_whole_period():
    c_ilc, ref = _pair()
    rng = np.random.default_rng(9)
    _drive(c_ilc, ref, rng.normal(0, 1e-6, 64 * 3))
    whole = c_ilc.table()  # at a period boundary: what the next period applies
    for e in rng.normal(0, 1e-6, 64):
        c_ilc.step(e)
    prev = c_ilc.table()
    for e in rng.normal(0, 1e-6, 10):  # a reference jump mid-period
        c_ilc.step(e)
    c_ilc.restart()
    replay = np.array([c_ilc.step(0.0) for _ in range(64)])
    # the table the last whole period applied, not the half-applied update after it
    np.testing.assert_array_equal(replay, whole)
    assert not np.array_equal(prev, whole)


@pytest.mark.parametrize("kw", [dict(gain=0.0), dict(gain=2.5), dict(lead=64), dict(half=33),
                                dict(n=5, half=3, lead=0), dict(limit=0.0), dict(grow=0.5)])
def test_invalid_parameters_are_refused(kw):
    p = dict(n=64, gain=0.6, lead=5, half=3, limit=3e-6)
    p.update(kw)
    with pytest.raises(LearningError, match="refused by the C"):
        Ilc(IlcParams(**p), "f64")
