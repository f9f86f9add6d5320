"""``piezoctl frf --target`` without a target (issue 22.2): what the wave generator plays for
a drive (``engines.target_frf.drive_wave``: the multisine's table and rate divider, the
chirp's parameters), and the refusals, one line with exit 2, before any port is opened.
On 8e7f357 frf had no --target."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

PIEZOCTL = str(Path(sys.executable).parent / "piezoctl")


def _drive(**kw):
    from piezoctl_core.config import Table
    from piezoctl_core.waveform import Waveform

    return Waveform.from_table(Table(kw, "drive.toml", "controller.drive."), 80.0, "V")


def test_drive_wave_multisine_table_and_chirp():
    from piezoctl.engines.target_frf import drive_wave

    ms = _drive(kind="multisine", amplitude=0.4, f_min=2.0, f_max=500.0, period=2.0)
    p, table = drive_wave(ms, 10000.0)
    assert p["WAVE_RATE_DIV"] == 5 and p["WAVE_TABLE_LEN"] == 4000 and len(table) == 4000
    assert p["WAVE_KIND"] == 5 and p["WAVE_REPEAT"] == 0
    np.testing.assert_array_equal(table[:3], [ms(0.0), ms(5e-4), ms(1e-3)])
    lsb = 80.0 / 2048
    q = drive_wave(ms, 10000.0, lsb)[1]
    np.testing.assert_array_equal(np.round(np.array(q) / lsb) * lsb, q)
    assert max(abs(a - b) for a, b in zip(q, table, strict=True)) <= lsb / 2
    short = _drive(kind="multisine", amplitude=1.0, f_min=20.0, f_max=500.0, period=0.05)
    assert drive_wave(short, 10000.0)[0]["WAVE_RATE_DIV"] == 1
    ch = _drive(kind="chirp", amplitude=1.0, f0=2.0, f1=500.0, sweep_time=2.0)
    p, table = drive_wave(ch, 10000.0)
    assert table is None and p["WAVE_KIND"] == 4 and p["WAVE_PERIOD"] == 20000.0
    assert p["WAVE_CHIRP_F0"] == pytest.approx(2e-4) and p["WAVE_CHIRP_F1"] == 0.05
    with pytest.raises(ValueError, match="linear chirp"):
        drive_wave(_drive(kind="chirp", amplitude=1.0, f0=2.0, f1=500.0, sweep_time=2.0,
                          sweep="log"), 10000.0)
    with pytest.raises(ValueError, match="below twice"):  # 8 s: D = 20, 500 points/s
        drive_wave(_drive(kind="multisine", amplitude=1.0, f_min=395.0, f_max=400.0,
                          period=8.0), 10000.0)


@pytest.mark.parametrize("extra, word", [(["--transport", "inproc"], "--transport"),
                                         (["--clock", "realtime"], "--clock")])
def test_frf_target_refuses_another_path_in_one_line(tmp_path, extra, word):
    r = subprocess.run([PIEZOCTL, "frf", "frf_paper_target", "--target",
                        "socket://127.0.0.1:1", "--out", str(tmp_path / "o"), *extra],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2, (r.stdout, r.stderr)
    err = r.stderr.strip().splitlines()
    assert len(err) == 1 and word in err[0] and "--target" in err[0], err
