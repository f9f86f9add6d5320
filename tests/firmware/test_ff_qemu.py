"""The reference feedforward on the target (issue 21.1): ``make hil-servo
EXPERIMENT=scan_sine_10hz_strong_learn_ff`` shortened: the servo steps ``icsmc_ff`` (the
nominal inverse along the host's table of r_f and its derivatives, the MRC estimate, ICSMC
on x - x_d) in QEMU, with and without the learning, and the log equals the float32 twin fed
the same table to the bit (u and y). The table was uploaded and read back (FF_N rows: the
smoothed first period, then one period looped from FF_LOOP); the second period tracks to
well under 1 % where the feedback law alone lags by ~96 %. ~60 s of wall time."""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "controller_c" / "firmware" / "tools"))
import fwrun  # noqa: E402

_missing = fwrun.tools_missing()
if _missing:
    pytest.skip(f"ARM toolchain / QEMU not installed: {_missing}", allow_module_level=True)

EXP = ROOT / "config" / "experiments" / "scan_sine_10hz_strong_learn_ff.toml"
AMPLITUDE = 5e-6


def _run(exp: str, duration: float, out: Path) -> tuple[dict, dict, np.ndarray]:
    from piezoctl.engines import hil_servo

    assert hil_servo.main([exp, "--duration", str(duration), "--out", str(out),
                           "--time-limit", "600"]) == 0
    cmp = json.loads((out / "compare.json").read_text())
    m = json.loads((out / "metrics.json").read_text())
    log = np.genfromtxt(out / "log.csv", delimiter=",", names=True)
    return cmp, m.get("metrics", m), log


def _peak_pct(log: np.ndarray, period: int, n: int = 1000) -> float:
    e = log["r"] - log["y"]
    return float(np.max(np.abs(e[period * n:(period + 1) * n])) / AMPLITUDE * 100)


def test_feedforward_with_learning_on_the_target_equals_the_twin(tmp_path):
    cmp, m, log = _run(str(EXP), 0.3, tmp_path / "hil")
    assert cmp["max_abs_du_V"] == 0.0 and cmp["max_abs_dy_m"] == 0.0
    assert m["feedforward"] == {"rows": 2000, "loop": 1000}
    assert m["learning"]["updates"] == 2
    assert _peak_pct(log, 1) < 0.5  # feedback alone: ~96 % (docs/learning.md)


def test_feedforward_without_learning_on_the_target_equals_the_twin(tmp_path):
    exp = tmp_path / "scan_ff_only.toml"
    text = EXP.read_text().split("[learning]")[0]  # [learning] is the last table but one
    exp.write_text(re.sub(r'(?m)^name = ".*"$', 'name = "scan_ff_only"', text))
    cmp, m, log = _run(str(exp), 0.2, tmp_path / "hil")
    assert cmp["max_abs_du_V"] == 0.0 and cmp["max_abs_dy_m"] == 0.0
    assert m["feedforward"] == {"rows": 2000, "loop": 1000} and "learning" not in m
    assert _peak_pct(log, 1) < 2.0
