"""Excitation waveforms (piezoctl_core.waveform): shapes, the ±limit, bad CSV files, and the
same sequence on the C batch engine and the Python loop."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from piezoctl.cli import main
from piezoctl.engines.sim import simulate
from piezoctl_core.config import ConfigError, Table
from piezoctl_core.experiment import Experiment, Reference
from piezoctl_core.waveform import Waveform

TS = 1e-4


def _wave(limit: float = 80.0, path: str = "x.toml", **fields) -> Waveform:
    return Waveform.from_table(Table(fields, path), limit, "V")


def _series(w: Waveform, T: float) -> np.ndarray:
    return np.array([w(k * TS) for k in range(int(round(T / TS)))])


def test_linear_chirp_zero_crossings_follow_the_sweep():
    w = _wave(kind="chirp", amplitude=2.0, f0=5.0, f1=50.0, sweep_time=2.0)
    x = _series(w, 2.0)
    assert np.max(np.abs(x)) == pytest.approx(2.0, rel=1e-3)
    # zero crossings = 2 * integral of f(t) = 5 + 22.5 t: 32.5 in [0, 1] s, 77.5 in [1, 2] s
    n1 = np.count_nonzero(np.diff(np.signbit(x[:10000])))
    n2 = np.count_nonzero(np.diff(np.signbit(x[10000:])))
    assert n1 == pytest.approx(32.5, abs=1.5) and n2 == pytest.approx(77.5, abs=1.5)


def test_log_chirp_spends_equal_time_per_decade():
    w = _wave(kind="chirp", amplitude=1.0, f0=1.0, f1=100.0, sweep_time=2.0, sweep="log")
    x = _series(w, 2.0)
    n1 = np.count_nonzero(np.diff(np.signbit(x[:10000])))   # 1 -> 10 Hz in the first second
    n2 = np.count_nonzero(np.diff(np.signbit(x[10000:])))   # 10 -> 100 Hz in the second
    # crossings = 2 * integral of f: (10-1)/ln(10) * 2 and (100-10)/ln(10) * 2
    assert n1 == pytest.approx(2 * 9 / np.log(10), abs=2)
    assert n2 == pytest.approx(2 * 90 / np.log(10), abs=2)


def test_multisine_peak_and_lines_only_in_band():
    w = _wave(kind="multisine", amplitude=10.0, f_min=3.0, f_max=40.0, period=1.0)
    x = _series(w, 1.0)
    assert np.max(np.abs(x)) == pytest.approx(10.0, rel=1e-3)
    spec = np.abs(np.fft.rfft(x)) / x.size
    lines = np.flatnonzero(spec > 1e-6 * spec.max())
    assert lines.tolist() == list(range(3, 41))
    # Schroeder phases: flat amplitude spectrum, crest factor well below sqrt(2 N)
    assert np.ptp(spec[3:41]) < 1e-9 * spec.max() + 1e-12
    assert np.max(np.abs(x)) / np.sqrt(np.mean(x**2)) < 2.0


def test_prbs_is_a_maximum_length_sequence():
    w = _wave(kind="prbs", amplitude=3.0, clock_hz=1000.0, order=7)
    bits = np.array([w((i + 0.5) / 1000.0) for i in range(2 * 127)])
    assert set(np.unique(bits)) == {-3.0, 3.0}
    assert np.array_equal(bits[:127], bits[127:])
    # the circular autocorrelation of an m-sequence is N at lag 0 and -1 elsewhere
    b = bits[:127] / 3.0
    ac = np.array([np.dot(b, np.roll(b, k)) for k in range(127)])
    assert ac[0] == 127 and np.all(ac[1:] == -1)


def test_triangle_peaks_grow_then_hold():
    w = _wave(kind="triangle", amplitude=80.0, frequency=1.0, levels=4)
    x = _series(w, 6.0)
    peaks = [np.max(x[i * 10000:(i + 1) * 10000]) for i in range(6)]
    np.testing.assert_allclose(peaks, [20, 40, 60, 80, 80, 80], rtol=1e-3)
    assert x[0] == 0.0 and np.min(x[:10000]) == pytest.approx(-20.0, rel=1e-3)


def test_csv_waveform_is_interpolated_at_the_control_rate(tmp_path: Path):
    f = tmp_path / "w.csv"
    f.write_text("time,value\n0,0\n0.01,10\n0.02,-10\n")
    w = _wave(kind="csv", file="w.csv", path=str(tmp_path / "c.toml"))
    assert w(0.005) == pytest.approx(5.0)
    assert w(0.015) == pytest.approx(0.0)
    assert w(1.0) == -10.0  # last value held


@pytest.mark.parametrize(("text", "needle"), [
    ("time,value\n0,1\n", "at least 2 rows"),
    ("time,value\n0,1\n0,2\n", "increase strictly"),
    ("time,value\n0,1\n0.1,abc\n", "not 'time,value' numbers"),
    ("time,value\n0,1\n0.1,nan\n", "non-finite"),
    ("time,value\n0,1\n0.1,200\n", "exceeds the limit"),
])
def test_bad_csv_is_a_one_line_config_error(tmp_path: Path, text: str, needle: str):
    (tmp_path / "w.csv").write_text(text)
    with pytest.raises(ConfigError) as ei:
        _wave(kind="csv", file="w.csv", path=str(tmp_path / "c.toml"))
    assert needle in str(ei.value) and "\n" not in str(ei.value)
    assert "file" in str(ei.value)


def test_drive_above_80_V_is_refused():
    with pytest.raises(ConfigError, match="exceeds the limit"):
        _wave(kind="chirp", amplitude=60.0, offset=30.0, f0=1.0, f1=2.0, sweep_time=1.0)


def _write_drive(tmp_path: Path, drive: str, plant: str = "paper", dur: float = 0.3) -> Path:
    (tmp_path / "drive.toml").write_text(
        '[controller]\nkind = "open_loop"\n[controller.drive]\n' + drive)
    exp = tmp_path / "exp.toml"
    exp.write_text(f'[experiment]\nname = "d"\nplant = "{plant}"\ncontroller = "drive.toml"\n'
                   f'duration = {dur}\nrate_hz = 10000.0\n[reference]\nkind = "zero"\n'
                   '[disturbance]\nkind = "none"\n')
    return exp


def test_open_loop_drive_outputs_the_waveform(tmp_path: Path):
    exp = Experiment.load(_write_drive(
        tmp_path, 'kind = "multisine"\namplitude = 50.0\nf_min = 10.0\nf_max = 100.0\n'
        'period = 0.1\n'))
    res = simulate(exp)
    w = _wave(kind="multisine", amplitude=50.0, f_min=10.0, f_max=100.0, period=0.1)
    np.testing.assert_array_equal(res.log["u"], [w(k * TS) for k in range(3000)])
    assert np.max(np.abs(res.log["u"])) <= 80.0
    assert np.max(np.abs(res.log["y"])) > 0  # the beam moved


def test_bad_csv_drive_exits_2_with_one_line(tmp_path: Path, capsys):
    (tmp_path / "w.csv").write_text("t,v\n0,1\n")
    exp = _write_drive(tmp_path, 'kind = "csv"\nfile = "w.csv"\n')
    out = tmp_path / "out"
    assert main(["sim", str(exp), "--out", str(out), "-q"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "controller.drive.file" in err
    assert not out.exists()


@pytest.mark.parametrize("ref", [
    {"kind": "chirp", "amplitude": 2e-5, "f0": 1.0, "f1": 20.0, "sweep_time": 0.3},
    {"kind": "prbs", "amplitude": 1e-5, "clock_hz": 50.0, "order": 5},
    {"kind": "triangle", "amplitude": 2e-5, "frequency": 5.0, "levels": 2},
])
def test_reference_kinds_same_on_c_and_python_engines(ref):
    exp = Experiment.load("paper_step_disturbance")
    r = Reference.from_table(Table(dict(ref), "x.toml"))
    exp = replace(exp, duration=0.3, reference=r, disturbance={"kind": "none"})
    a, b = simulate(exp, engine="c"), simulate(exp, engine="python")
    for c in ("r", "u", "y", "Q"):
        np.testing.assert_array_equal(a.log[c], b.log[c], err_msg=c)
    assert np.ptp(a.log["r"]) > 0
