"""The learning feedforward on the target (issue 21): ``make hil-servo
EXPERIMENT=scan_triangle_10hz_strong_learn_fb`` shortened to 0.3 s (one warm period, two
learning periods of 1000 samples): the servo ISR runs pz_ilc on the target in QEMU, the log
equals the float32 twin with the same C learning to the bit (u and y), the learning's
parameters were uploaded and read back, and the table read back from the target after the
run (ILC_TABLE_INDEX / ILC_TABLE_VALUE) equals the twin's to the bit. ~40 s of wall time."""

from __future__ import annotations

import dataclasses
import json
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

EXP = "scan_triangle_10hz_strong_learn_fb"


def test_learning_on_the_target_equals_the_twin_to_the_bit(tmp_path):
    from piezoctl.engines import hil_servo
    from piezoctl.engines.learning_twin import learning_params, warm_periods
    from piezoctl.engines.servo_reference import simulate_servo
    from piezoctl.laws.learning import Ilc, load_table
    from piezoctl_core.experiment import Experiment
    from piezoctl_emulator.devices import DeviceConfig

    out = tmp_path / "hil"
    assert hil_servo.main([EXP, "--duration", "0.3", "--out", str(out),
                           "--time-limit", "600"]) == 0
    cmp = json.loads((out / "compare.json").read_text())
    assert cmp["max_abs_du_V"] == 0.0 and cmp["max_abs_dy_m"] == 0.0
    m = json.loads((out / "metrics.json").read_text())
    learning = m["metrics"]["learning"] if "metrics" in m else m["learning"]
    assert learning["updates"] == 2 and learning["frozen"] == ""
    # the twin's learning after the same run, against the table the target gave back
    exp = dataclasses.replace(Experiment.load(EXP), duration=0.3)
    params, _ = learning_params(exp, "strong_kalman")
    ilc = Ilc(params, "f32")
    simulate_servo(exp, DeviceConfig.from_dict(hil_servo.BENCH), observer="strong_kalman",
                   learning=ilc, learn_from=warm_periods(exp) * params.n)
    target_table = load_table(out / "learning_table.csv", params.n, params.limit)
    np.testing.assert_array_equal(target_table, ilc.table())
    assert np.max(np.abs(target_table)) > 1e-8  # it learned something
