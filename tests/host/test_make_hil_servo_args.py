"""``make hil-servo ARGS='...'`` reaches ``python -m piezoctl.engines.hil_servo`` (issue 22
point 2c: before, ``--set learning.table=DIR`` needed the module by hand). ``make -n``
prints the command without running QEMU (a recursive make line runs under -n too)."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]


def _hil_servo_line(*make_args: str) -> str:
    res = subprocess.run(["make", "--no-print-directory", "-n", "hil-servo", *make_args],
                         cwd=REPO, capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    text = res.stdout.replace("\\\n", " ")
    return next(s for s in text.splitlines() if "-m piezoctl.engines.hil_servo" in s)


@pytest.mark.skipif(shutil.which("make") is None, reason="needs make")
def test_make_hil_servo_passes_args_and_experiment():
    line = _hil_servo_line("EXPERIMENT=scan_sine_10hz_strong_learn_fb",
                           "ARGS=--set learning.table=/abs/runs/scan_learn --duration 0.5")
    assert "piezoctl.engines.hil_servo scan_sine_10hz_strong_learn_fb " in line
    assert line.split()[-4:] == ["--set", "learning.table=/abs/runs/scan_learn",
                                 "--duration", "0.5"]


@pytest.mark.skipif(shutil.which("make") is None, reason="needs make")
def test_make_hil_servo_without_args_is_unchanged():
    line = _hil_servo_line()
    assert line.split()[-4:] == ["--out", str(REPO / "runs/hil_servo"), "--time-limit", "900"]
