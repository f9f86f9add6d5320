"""``piezoctl frf EXP --target SPEC`` (issue 22.2, the target path): the firmware servo plays
the experiment's open-loop drive (``SERVO_DRIVE`` 1: the wave generator's output is the
command, the law skipped) from its wave table, the recorder streams every sample, and the
frequency response is estimated as on the other paths. In QEMU with the emulator bridge as
front end (sensor noise 1 nm / 0.1 nC / 1 uA, 16-bit ADC, 12-bit DAC). On 8e7f357 ``frf``
had no ``--target`` (exit 2) and the firmware no open-loop drive.

One short run (2000 samples): the beam of ``paper`` with its mode and its shunt near
critical damping (g 0.2, R 35 kOhm), so that one 0.05 s period settles it; a 20-500 Hz
multisine of 2.5 V peak (10 V would leave the current channel's +-102.4 uA)."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from piezoctl_core.config import config_dir

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "controller_c" / "firmware" / "tools"))
import fwrun  # noqa: E402

_missing = fwrun.tools_missing()
if _missing:
    pytest.skip(f"ARM toolchain / QEMU not installed: {_missing}", allow_module_level=True)

PIEZOCTL = Path(sys.executable).parent / "piezoctl"
BENCH = '{"seed": 1, "sensor_noise_m": 1e-9, "charge_noise_c": 1e-10, "current_noise_a": 1e-6}'


def _experiment(tmp: Path) -> Path:
    plant = (config_dir() / "plants" / "paper.toml").read_text()
    plant = re.sub(r"(?m)^g = .*$", "g = 0.2", plant)
    plant = re.sub(r"(?m)^R = .*$", "R = 35000.0", plant)
    (tmp / "paper_damped.toml").write_text(plant)
    (tmp / "drive_short.toml").write_text(
        '[controller]\nkind = "open_loop"\nname = "drive_short"\n[controller.drive]\n'
        'kind = "multisine"\namplitude = 2.5\nf_min = 20.0\nf_max = 500.0\nperiod = 0.05\n')
    exp = tmp / "frf_short.toml"
    exp.write_text(f'[experiment]\nname = "frf_short"\nplant = "{tmp / "paper_damped.toml"}"\n'
                   f'controller = "{tmp / "drive_short.toml"}"\nduration = 0.2\n'
                   'rate_hz = 10000.0\n[reference]\nkind = "zero"\n[disturbance]\n'
                   'kind = "none"\n')
    return exp


@pytest.fixture(scope="module")
def frf_on_target(firmware_build, tmp_path_factory):
    build, _ = firmware_build("RATE_HZ=10000")
    tmp = tmp_path_factory.mktemp("frf_target")
    exp = _experiment(tmp)
    out = tmp / "frf"
    with fwrun.QemuServo(build / "piezoctl_fw.elf", timeout_s=300, host_link="tcp",
                         host_wait=False) as q:
        q.start_bridge(str(exp), bench=BENCH, serve=True, timeout=30.0)
        r = subprocess.run([str(PIEZOCTL), "frf", str(exp), "--target", q.url, "--out",
                            str(out), "--settle", "0.05", "--timeout", "10", "-q"],
                           capture_output=True, text=True, timeout=240)
        from piezoctl.engines.target_link import open_target

        tg = open_target(q.url, timeout=5.0, connect_timeout=10.0)
        try:
            after = (tg.state(), tg.get("SERVO_DRIVE"))
        finally:
            tg.close()
    return exp, out, r, after


def test_frf_through_the_target_meets_the_model(frf_on_target):
    exp, out, r, after = frf_on_target
    assert r.returncode == 0, (r.stdout, r.stderr)
    s = json.loads((out / "frf.json").read_text())
    assert s["path"] == "target" and s["lines"] == 25 and s["averages"] == 3
    tip, q = s["vs_model"]["tip"], s["vs_model"]["charge"]
    # measured here: tip 8 lines 20-160 Hz (above, the 1 nm sensor noise), 0.31 dB 1.5 deg;
    # charge 25 of 25, 0.13 dB 0.77 deg (the goal of the ideal bench: 0.5 dB, 3 deg)
    assert tip["lines"] >= 6 and tip["band_hz"][0] == 20.0
    assert tip["max_mag_err_db"] < 0.5 and tip["max_phase_err_deg"] < 3.0
    assert q["lines"] == 25
    assert q["max_mag_err_db"] < 0.5 and q["max_phase_err_deg"] < 3.0
    m = json.loads((out / "metrics.json").read_text())
    assert m["records"] == 2000 and m["recorder_dropped"] == 0 and m["exit_code"] == 0
    rows = (out / "frf.csv").read_text().splitlines()
    assert len(rows) == 26


def test_the_target_played_the_drive_open_loop(frf_on_target):
    """The recorded command is the drive's table, each point on a whole DAC step (what the
    DAC puts out), sample for sample (the law was not in the loop), and SERVO_DRIVE is 0
    again after the run."""
    from piezoctl.engines.sim import build_controller
    from piezoctl.logs.recorder import read_log
    from piezoctl_core.experiment import Experiment

    exp_file, out, r, after = frf_on_target
    exp = Experiment.load(str(exp_file))
    drive = build_controller(exp).params.drive
    log = read_log(out / "log.csv")
    lsb = 80.0 / 2048  # FE_DAC_LSB of the 12-bit DAC
    want = np.float32([round(drive(k * exp.Ts) / lsb) * lsb for k in range(500)])
    np.testing.assert_array_equal(np.float32(log["u"][:2000]), np.tile(want, 4))
    assert np.all(np.isfinite(log["Q"])) and np.max(np.abs(log["Q"])) > 0.0
    assert after == ("idle", 0.0)
