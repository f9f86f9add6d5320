"""The biquad chain in C (controller_c/src/pz_filter.c, float32 and double builds) against
the independent direct-form-I reference tests/reference/filter_reference.py, the designs of
piezoctl.laws.filters against scipy.signal, and the chain's guards."""

from __future__ import annotations

import math

import numpy as np
import pytest
from piezoctl.laws.filters import (
    BiquadChain,
    chain_response,
    leadlag,
    lowpass,
    notch,
    notches_from_frf,
)
from scipy import signal

from tests.reference.filter_reference import ReferenceChain

FS = 10_000.0


def _chain():
    return [notch(180.0, FS, 36.0, 40.0), notch(501.6, FS, 100.0, 30.0),
            lowpass(2000.0, FS), leadlag(50.0, 150.0, FS)]


def _input(n=20_000, seed=1):
    rng = np.random.default_rng(seed)
    t = np.arange(n) / FS
    return (3.0 * np.sin(2 * np.pi * 7.0 * t) + 1.5 * np.sin(2 * np.pi * 180.0 * t)
            + rng.normal(0.0, 0.5, n))


def test_c_chain_equals_the_reference_f64_and_f32():
    x = _input()
    secs = _chain()
    c64 = BiquadChain(secs, "f64").run(x)
    ref = ReferenceChain(secs)
    r64 = np.array([ref.step(v) for v in x])
    assert np.max(np.abs(c64 - r64)) <= 1e-9 * np.max(np.abs(r64))
    # scipy's sosfilt (a third, unrelated implementation) agrees too
    sos = np.array([[b0, b1, b2, 1.0, a1, a2] for b0, b1, b2, a1, a2 in secs])
    assert np.max(np.abs(signal.sosfilt(sos, x) - r64)) <= 1e-9 * np.max(np.abs(r64))
    # float32 as on the MCU: against the float64 reference, within float32 rounding
    c32 = BiquadChain(secs, "f32").run(x)
    assert np.max(np.abs(c32 - r64)) <= 2e-4 * np.max(np.abs(r64))
    ref32 = ReferenceChain(secs, np.float32)
    r32 = np.array([float(ref32.step(np.float32(v))) for v in x])
    assert np.max(np.abs(c32 - r32)) <= 2e-4 * np.max(np.abs(r64))


def test_designs_match_scipy_and_their_specs():
    f = np.array([10.0, 180.0, 1000.0, 2000.0])
    # notch: -40 dB at f0, unity far away, -3 dB points at f0 -+ width/2
    h = chain_response([notch(180.0, FS, 36.0, 40.0)], f, FS)
    assert 20 * np.log10(abs(h[1])) == pytest.approx(-40.0, abs=0.01)
    assert abs(h[0]) == pytest.approx(1.0, abs=2e-3)
    # its -3 dB points are width apart, and it is within 1e-3 of scipy's iirnotch (whose
    # width is defined in the digital domain)
    fine = np.linspace(120.0, 240.0, 120_001)
    hf = np.abs(chain_response([notch(180.0, FS, 36.0, 300.0)], fine, FS))
    below = fine[hf < 10 ** (-3.0103 / 20)]
    assert below[-1] - below[0] == pytest.approx(36.0, rel=0.01)
    b, a = signal.iirnotch(180.0, 180.0 / 36.0, FS)
    hs = signal.freqz(b, a, worN=f, fs=FS)[1]
    hd = chain_response([notch(180.0, FS, 36.0, 300.0)], f, FS)
    assert np.max(np.abs(hd - hs)) < 1e-3 and abs(hd[1]) < 1e-12
    # Butterworth low-pass = scipy.signal.butter(2)
    b, a = signal.butter(2, 2000.0, fs=FS)
    assert np.allclose(chain_response([lowpass(2000.0, FS)], f, FS),
                       signal.freqz(b, a, worN=f, fs=FS)[1], rtol=1e-9)
    # lead: unit DC gain, the most phase at the geometric mean of zero and pole
    hl = chain_response([leadlag(50.0, 150.0, FS)], [1e-3, math.sqrt(50 * 150)], FS)
    assert abs(hl[0]) == pytest.approx(1.0, abs=1e-9)
    assert math.degrees(np.angle(hl[1])) == pytest.approx(
        math.degrees(math.asin((3 - 1) / (3 + 1))), abs=0.05)


def test_chain_guards():
    with pytest.raises(ValueError, match="unit circle"):
        BiquadChain([(1.0, 0.0, 0.0, 0.0, 1.0)], "f32")  # pole on the unit circle
    with pytest.raises(ValueError, match="at most 8"):
        BiquadChain([lowpass(100.0, FS)] * 9)
    with pytest.raises(ValueError, match="below Nyquist"):
        notch(6000.0, FS)
    ch = BiquadChain(_chain(), "f32")
    y, st = ch.step(math.nan)
    assert y == 0.0 and st == 0x0001  # PZ_FAULT_INPUT, the state untouched
    y1, st1 = ch.step(1.0)
    ch.reset()
    assert (y1, st1) == ch.step(1.0) and st1 == 0
    ident = BiquadChain([], "f32")
    assert ident.step(0.25) == (0.25, 0)


def test_notches_from_a_measured_frf(tmp_path):
    from piezoctl.analysis.frf import FrfResult, model_response
    from piezoctl.logs.frf_csv import write_frf_csv
    from piezoctl_emulator.presets import load_plant

    params, hyst = load_plant("euler_bernoulli_3modes")
    f = np.arange(2.0, 600.0, 0.5)
    tip, q = model_response(params, hyst, f, 1.0 / FS)
    one = np.ones_like(f)
    write_frf_csv(tmp_path / "frf.csv", FrfResult(f, tip, q, one, one, 11, 3, 2.0))
    placed = notches_from_frf(tmp_path / "frf.csv", FS, above_hz=60.0)
    assert [round(fp, 0) for fp, _ in placed] == [180.0, 502.0]
    for fp, sec in placed:
        assert 20 * np.log10(abs(chain_response([sec], [fp], FS)[0])) < -35.0
