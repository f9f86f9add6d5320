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


def _until_idle(tg, seconds: float = 30.0) -> None:
    for _ in range(int(seconds / 0.05)):
        if tg.state() == "idle":
            return
        tg.poll(0.05)
    raise AssertionError(f"the servo is {tg.state()}, not idle")


def test_a_new_wave_is_a_new_arm_that_learns_from_the_uploaded_table(tmp_path,
                                                                      firmware_build):
    """Issue 21.3 / docs/learning.md 'On the target': the wave's parameters are written only
    while the servo is idle (a write while it runs is refused and reads back unchanged), so
    a wave change is a new arm, and each arm starts the learning again from the uploaded
    table (0 without learning.table). One QEMU session, the bridge serving two runs from the
    same plant state: a 50 Hz, 1 um sine that learns (1 update), then the same sine at
    0.6 um: its log equals the float32 twin's from a zero table to the bit, ILC_UPDATES
    counts from 0 again and its table reads back 0 (no update yet). ~10 s."""
    from piezoctl.engines import hil_servo
    from piezoctl.engines.remote import RemoteError
    from piezoctl.engines.servo_reference import twin_deviation
    from piezoctl.engines.target import CMD_ARM, CMD_STOP, open_target, run_on_target
    from piezoctl.laws.learning import load_table
    from piezoctl_core.experiment import Experiment

    elf = firmware_build("RATE_HZ=10000")[0] / "piezoctl_fw.elf"
    over = {"reference.frequency": 50.0, "reference.amplitude": 1e-6}
    exp_a = dataclasses.replace(Experiment.load(EXP.replace("triangle", "sine"), over),
                                duration=0.045)  # n = 200: a warm period, then 1 update
    exp_b = dataclasses.replace(exp_a, reference=dataclasses.replace(exp_a.reference,
                                                                    amplitude=0.6e-6),
                                duration=0.025)  # the warm period and a quarter
    exp_file = tmp_path / "exp.toml"
    exp_file.write_text(Path(exp_a.source).read_text())
    with fwrun.QemuServo(elf, timeout_s=300) as q:
        q.start_bridge(str(exp_file), bench=json.dumps(hil_servo.BENCH), serve=True)
        tg = open_target(q.host_url(), timeout=30.0, connect_timeout=30.0)
        try:
            fast = {"SERVO_RAMP_V_PER_S": 1e5}  # the ends' ramps: a few samples
            a = run_on_target(exp_a, tg, tmp_path / "a", observer="strong_kalman", extra=fast)
            la = a.metrics["learning"]
            learned = load_table(tmp_path / "a" / "learning_table.csv", 200, 1.5e-5)
            assert la["updates"] == 1 and np.max(np.abs(learned)) > 1e-9
            _until_idle(tg)  # the run's end: the ramp to 0 V, then idle
            b = run_on_target(exp_b, tg, tmp_path / "b", observer="strong_kalman", extra=fast)
            # while it runs, the wave's parameters are refused (read back unchanged). Checked
            # after run b: an arm stopped by hand runs for as long as the host takes (wall
            # time), and the bridge's plant carries that into the next run.
            amp = tg.get("WAVE_AMPLITUDE")
            _until_idle(tg)
            tg.command(CMD_ARM)
            with pytest.raises(RemoteError):
                tg.set("WAVE_AMPLITUDE", 0.5e-6)
            assert tg.get("WAVE_AMPLITUDE") == amp and tg.state() in ("armed", "running")
            tg.command(CMD_STOP)
            _until_idle(tg)
        finally:
            tg.close()
    lb = b.metrics["learning"]
    table_b = load_table(tmp_path / "b" / "learning_table.csv", 200, 1.5e-5)
    assert lb["updates"] == 0 and np.all(table_b == 0.0)
    dev = twin_deviation(exp_b, hil_servo.BENCH, b.log, observer="strong_kalman",
                         learning=lb)
    assert dev["max_abs_du_V"] == 0.0 and dev["max_abs_dy_m"] == 0.0
