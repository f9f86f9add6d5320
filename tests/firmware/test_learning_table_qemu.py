"""A saved learning table uploaded to the target (issue 21, docs/learning.md 'On the
target'): ``make hil-servo EXPERIMENT=scan_sine_10hz_strong_learn_fb`` with ``--set
learning.table=DIR`` (the ``target run`` option) in QEMU, 0.19 s: the table's harmonics go up
through WaveTable (WAVE_TABLE_SEL 2, every frame read back), the target starts from them;
its log equals the float32 twin started from the same table to the bit, and its first
learning period's error is the learned one, not the unlearned run's. And a fault (the 10 Hz
sine beyond the current channel once learned) freezes the learning on the target
(``frozen by the loop``) with the table it had. ~2 min of wall time."""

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

EXP = "scan_sine_10hz_strong_learn_fb"  # 5 um: inside the current channel, learned too


def _rms(r: np.ndarray, y: np.ndarray, a: int, b: int) -> float:
    e = np.asarray(r)[a:b] - np.asarray(y)[a:b]
    return float(np.sqrt(np.mean(e ** 2)))


def test_saved_table_uploaded_target_starts_learned_bit_identical(tmp_path):
    from piezoctl.engines import hil_servo
    from piezoctl.engines.learning_twin import learning_params, warm_periods
    from piezoctl.engines.servo_reference import simulate_servo
    from piezoctl.laws.learning import Ilc, save_table
    from piezoctl_core.experiment import Experiment
    from piezoctl_emulator.devices import DeviceConfig

    bench = DeviceConfig.from_dict(hil_servo.BENCH)
    # the saved table: 0.3 s on the twin (one warm period, two updates)
    exp = dataclasses.replace(Experiment.load(EXP), duration=0.3)
    params, _ = learning_params(exp, "strong_kalman")
    n, start = params.n, warm_periods(exp) * params.n
    ilc = Ilc(params, "f32")
    src = simulate_servo(exp, bench, observer="strong_kalman", learning=ilc, learn_from=start)
    saved = tmp_path / "saved"
    saved.mkdir()
    save_table(saved / "learning_table.csv", ilc.table(), exp.rate_hz)

    out = tmp_path / "hil"
    assert hil_servo.main([EXP, "--duration", "0.19", "--out", str(out), "--time-limit", "600",
                           "--set", f"learning.table={saved}"]) == 0
    cmp = json.loads((out / "compare.json").read_text())
    assert cmp["max_abs_du_V"] == 0.0 and cmp["max_abs_dy_m"] == 0.0  # the twin, same table
    m = json.loads((out / "metrics.json").read_text())
    assert m["learning"]["table"] == str(saved)
    log = np.genfromtxt(out / "log.csv", delimiter=",", names=True)
    short = dataclasses.replace(exp, duration=0.19)
    zero = simulate_servo(short, bench, observer="strong_kalman",
                          learning=Ilc(params, "f32"), learn_from=start)
    amp = float(np.max(np.abs(src["r"])))
    # the first period the table runs (after the warm one), up to the run's end (0.19 s: the
    # run stops before the next period's update)
    a, b = start, len(log["r"])
    assert b == 1900
    got = _rms(log["r"], log["y"], a, b) / amp
    unlearned = _rms(zero["r"], zero["y"], a, b) / amp
    learned = _rms(src["r"], src["y"], len(src["r"]) - n, len(src["r"]) - n + b - a) / amp
    print(f"first learning period, rms measured error / amplitude: loaded {got:.4f}, from "
          f"zero {unlearned:.4f}, the source run's last period {learned:.4f}")
    assert got < 0.8 * unlearned
    assert got < learned  # better than the source run got to (its table a step older)


def test_a_fault_freezes_the_learning_on_the_target(tmp_path):
    from piezoctl.engines import hil_servo
    from piezoctl.engines.learning_twin import learning_params
    from piezoctl.engines.servo_reference import simulate_servo
    from piezoctl.laws.learning import Ilc, load_table
    from piezoctl_core.experiment import Experiment
    from piezoctl_emulator.devices import DeviceConfig

    out = tmp_path / "hil"
    # 9.5 um at 10 Hz: the feedback law alone (lag, |P| 0.77) stays inside the +-102.4 uA
    # current channel, the learned motion does not: SENSOR_RANGE once the learning works
    code = hil_servo.main(["scan_sine_10hz_strong_learn_fb", "--duration", "0.6", "--out",
                           str(out), "--time-limit", "600", "--no-compare",
                           "--set", "reference.amplitude=9.5e-6"])
    assert code == 1
    m = json.loads((out / "metrics.json").read_text())
    assert "current channel out of range" in m["reason"]
    k = m["fault"]["sample"]
    lr = m["learning"]
    assert lr["frozen"] == "frozen by the loop"
    # it learned (one update a 1000-sample period after the warm one), then the fault froze
    # it: at sample 3040 after 2 updates (2152 after 1 while an update stepped c, issue 21.3)
    assert 2000 < k < 4000 and lr["updates"] == k // 1000 - 1
    # the table it kept: the twin's after the same updates, to the bit
    exp = dataclasses.replace(Experiment.load("scan_sine_10hz_strong_learn_fb",
                                              {"reference.amplitude": 9.5e-6}),
                              duration=(lr["updates"] + 1) * 0.1 + 0.05)
    params, _ = learning_params(exp, "strong_kalman")
    ilc = Ilc(params, "f32")
    simulate_servo(exp, DeviceConfig.from_dict(hil_servo.BENCH), observer="strong_kalman",
                   learning=ilc, learn_from=int(lr["start"]))
    assert ilc.updates == lr["updates"]
    kept = load_table(out / "learning_table.csv", params.n, params.limit)
    np.testing.assert_array_equal(kept, ilc.table())
    assert np.max(np.abs(kept)) > 1e-8
    print(f"fault at sample {k}: {lr['updates']} update, {lr['frozen']}, table kept")
