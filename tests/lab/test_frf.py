"""``piezoctl frf`` (issue 22, point 2), through the CLI as the README runs it: the measured
frequency response against the analytic linear model, computed here independently of
piezoctl.analysis.frf (scipy.signal.cont2discrete on the modal matrices)."""

from __future__ import annotations

import csv
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from piezoctl_core.plant_model import modal_linear_model
from piezoctl_emulator.devices import DeviceConfig
from piezoctl_emulator.presets import load_plant
from scipy import signal

ROOT = Path(__file__).resolve().parents[2]
TS = 1e-4
COLUMNS = ["f_hz", "mag_m_per_v", "phase_deg", "coherence", "q_mag_c_per_v", "q_phase_deg",
           "q_coherence"]


def _frf(out: Path, *extra: str, timeout: float = 600) -> subprocess.CompletedProcess:
    env = {**os.environ, "MPLBACKEND": "Agg"}
    return subprocess.run([sys.executable, "-m", "piezoctl.cli", "frf", "frf_paper", "--out",
                           str(out), "-q", *extra], cwd=ROOT, env=env, capture_output=True,
                          text=True, timeout=timeout)


def _read(out: Path) -> dict[str, np.ndarray]:
    with open(out / "frf.csv", newline="") as fh:
        rows = list(csv.reader(fh))
    assert rows[0] == COLUMNS
    data = np.array(rows[1:], dtype=float)
    return {c: data[:, i] for i, c in enumerate(COLUMNS)}


def _model(plant: str, f: np.ndarray, amp: DeviceConfig | None = None
           ) -> tuple[np.ndarray, np.ndarray]:
    """tip/u and Q/u of the plant's linear part (hysteresis slope at the origin in k2),
    zero-order hold at TS (scipy's cont2discrete), the measurement before the command
    acts; the bench amplifier
    v_k = a v_(k-1) + (1 - a) gain u_k."""
    params, hyst = load_plant(plant)
    slope = hyst.slope_at_origin() if hyst is not None else 0.0
    A, B, _, C = modal_linear_model(params, k2_extra=slope)
    Ad, Bd, Cd, _, _ = signal.cont2discrete((A, B, C, np.zeros((2, 1))), TS, method="zoh")
    z = np.exp(2j * np.pi * f * TS)
    # C (zI - Ad)^-1 Bd per frequency (a transfer-function form loses the charge's zeros
    # to rounding at 10 kHz)
    h = np.array([Cd @ np.linalg.solve(zk * np.eye(Ad.shape[0]) - Ad, Bd) for zk in z])[:, :, 0]
    out = [h[:, 0], h[:, 1]]
    if amp is not None:
        a = math.exp(-2 * math.pi * amp.amp_bandwidth_hz * TS)
        g = amp.amp_gain * (1 - a) / (1 - a / z)
        out = [x * g for x in out]
    return out[0], out[1]


def _errors(d: dict[str, np.ndarray], m_tip: np.ndarray, m_q: np.ndarray, c_min: float = 0.99
            ) -> dict[str, tuple[float, float, int]]:
    """max |dB| and |deg| errors (and lines judged) where coherence >= c_min."""
    out = {}
    for name, mag, ph, coh, m in (("tip", "mag_m_per_v", "phase_deg", "coherence", m_tip),
                                  ("q", "q_mag_c_per_v", "q_phase_deg", "q_coherence", m_q)):
        ok = d[coh] >= c_min
        h = d[mag][ok] * np.exp(1j * np.radians(d[ph][ok]))
        r = h / m[ok]
        out[name] = (float(np.max(np.abs(20 * np.log10(np.abs(r))))),
                     float(np.max(np.abs(np.degrees(np.angle(r))))), int(ok.sum()))
    return out


def _peaks(f: np.ndarray, mag: np.ndarray) -> list[float]:
    idx, _ = signal.find_peaks(20 * np.log10(mag), prominence=6.0)
    return [float(f[i]) for i in idx]


@pytest.fixture(scope="module")
def paper_ideal(tmp_path_factory):
    out = tmp_path_factory.mktemp("frf") / "paper"
    return out, _frf(out)


def test_frf_paper_ideal_bench_matches_the_linear_model(paper_ideal):
    out, p = paper_ideal
    assert p.returncode == 0, p.stderr
    d = _read(out)
    # the excited band only: every harmonic of 1/2 s from 2 to 500 Hz
    assert d["f_hz"][0] == 2.0 and d["f_hz"][-1] == 500.0 and d["f_hz"].size == 997
    m_tip, m_q = _model("paper", d["f_hz"])
    err = _errors(d, m_tip, m_q)
    assert err["tip"][2] == err["q"][2] == 997  # coherence >= 0.99 everywhere (no noise)
    assert err["tip"][0] <= 0.5 and err["tip"][1] <= 3.0, err
    assert err["q"][0] <= 0.5 and err["q"][1] <= 3.0, err
    summary = json.loads((out / "frf.json").read_text())
    assert summary["bench_time_s"] <= 30.0 and summary["averages"] == 11
    assert (out / "frf.png").stat().st_size > 10_000 and (out / "log.csv").is_file()
    assert "frf.csv" in p.stdout and "dB" in p.stdout


def test_frf_locates_the_three_modes_of_the_beam(tmp_path):
    out = tmp_path / "eb3"
    p = _frf(out, "--set", "experiment.plant=euler_bernoulli_3modes",
             "--set", "controller.drive.f_max=600")
    assert p.returncode == 0, p.stderr
    d = _read(out)
    assert d["f_hz"][-1] == 600.0
    m_tip, m_q = _model("euler_bernoulli_3modes", d["f_hz"])
    err = _errors(d, m_tip, m_q)
    assert err["tip"][0] <= 0.5 and err["tip"][1] <= 3.0, err
    assert err["q"][0] <= 0.5 and err["q"][1] <= 3.0, err
    fine = np.linspace(2.0, 600.0, 300_000)
    model_peaks = _peaks(fine, np.abs(_model("euler_bernoulli_3modes", fine)[0]))
    assert len(model_peaks) == 3  # 28.8, 180.1, 501.6 Hz
    found = [m["f_measured_hz"] for m in json.loads((out / "frf.json").read_text())["modes"]]
    assert len(found) == 3
    for fm, fx in zip(model_peaks, found, strict=True):
        assert abs(fx - fm) / fm < 0.01, (fm, fx)


def test_frf_realistic_bench_through_run(tmp_path):
    out = tmp_path / "real"
    p = _frf(out, "--bench", "realistic")
    assert p.returncode == 0, p.stderr
    d = _read(out)
    m_tip, m_q = _model("paper", d["f_hz"], DeviceConfig.realistic())
    err = _errors(d, m_tip, m_q)
    # the sensor noise (2 nm rms) hides the tip above ~200 Hz: judged where coherent
    assert err["tip"][2] >= 300 and err["q"][2] == 997, err
    assert err["tip"][0] <= 1.0 and err["tip"][1] <= 5.0, err
    assert err["q"][0] <= 1.0 and err["q"][1] <= 5.0, err
    assert json.loads((out / "frf.json").read_text())["path"] == "run"


def test_frf_refuses_a_closed_loop_experiment(tmp_path):
    env = {**os.environ, "MPLBACKEND": "Agg"}
    p = subprocess.run([sys.executable, "-m", "piezoctl.cli", "frf", "paper_step_disturbance",
                        "--out", str(tmp_path / "x")], cwd=ROOT, env=env, capture_output=True,
                       text=True, timeout=120)
    assert p.returncode == 2
    assert "experiment.controller" in p.stderr and "open-loop drive" in p.stderr
    assert "Traceback" not in p.stderr and not (tmp_path / "x").exists()


def test_frf_help_names_the_columns():
    p = subprocess.run([sys.executable, "-m", "piezoctl.cli", "frf", "--help"], cwd=ROOT,
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 0
    text = " ".join(p.stdout.split())
    for c in COLUMNS:
        assert c in text
    assert "--bench" in text and "--transport" in text
