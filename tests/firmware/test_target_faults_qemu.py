"""``piezoctl target run`` is honest about a fault and keeps its data (issue 18.6).

The servo runs in QEMU (piezoctl_fw.elf, UART0 = the host link as a pty or as QEMU's
``-serial tcp:``, UART1 = the front-end bridge); the bridge injects a fault at a fixed
sample (a rail code on the current channel, an invalid charge conversion, a silent front
end), so every number here is deterministic. The command, run as the docs say, must print
the fault in one line of words, exit with the sensor-fault code, and write log.csv (the
records up to and including the fault sample), metrics.json and plot.png. Over TCP the
records used to come at ~3 per second and the Fault frame was lost behind them: the run
with a fault at sample 1002 never ended (here it would hit the subprocess bound).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "controller_c" / "firmware" / "tools"))
import fwrun  # noqa: E402

from tests.experiments import paper_variant  # noqa: E402

_missing = fwrun.tools_missing()
if _missing and not os.environ.get("PIEZOCTL_REQUIRE_ARM"):
    pytest.skip(f"ARM toolchain / QEMU not installed: {_missing}", allow_module_level=True)

PIEZOCTL = Path(sys.executable).parent / "piezoctl"
FLAG_FAULT = 0x01 << 16
EXIT_SENSOR = 4


@pytest.fixture(scope="module")
def elf(firmware_build):
    return firmware_build("RATE_HZ=10000")[0] / "piezoctl_fw.elf"


@pytest.mark.parametrize(("link", "inject", "k", "words"), [
    ("pty", {"rail": {"60": 2}}, 60, "current channel out of range (\u00b1102.4 \u00b5A)"),
    ("tcp", {"rail": {"1002": 2}}, 1002, "current channel out of range (\u00b1102.4 \u00b5A)"),
    ("pty", {"invalid": {"60": 1}}, 60, "charge channel invalid (NaN: a failed conversion)"),
    ("pty", {"missing": [100, 10]}, 101, "front end silent: no completed conversion for 2 "
                                         "sample periods (FE_WATCHDOG_PERIODS 2), output at 0 V"),
], ids=["range-pty", "range-tcp", "nan", "frontend-silent"])
def test_target_run_fault_in_words_with_the_data_up_to_it(elf, tmp_path, link, inject, k,
                                                          words):
    from piezoctl.logs.recorder import read_log

    exp = paper_variant(tmp_path, 0.15)  # 1500 samples
    out = tmp_path / "out"
    with fwrun.QemuServo(elf, timeout_s=300, host_link=link) as q:
        q.start_bridge(str(exp), inject=json.dumps(inject), timeout=20.0)
        r = subprocess.run([str(PIEZOCTL), "target", "run", str(exp), "--port", q.host_url(),
                            "--out", str(out), "--connect-timeout", "30", "-q"],
                           capture_output=True, text=True, timeout=240)
        rc, bout, _ = q.bridge_result(30)
    assert r.returncode == EXIT_SENSOR, r.stderr
    assert r.stderr == f"piezoctl: error: target fault: {words} at sample {k}\n"
    assert rc == 0 and f"stopped by the firmware at sample {k + 1}" in bout
    log = read_log(out / "log.csv")
    assert len(log["t"]) == k + 1  # every sample up to and including the fault
    np.testing.assert_array_equal(log["t"], np.arange(k + 1) * 1e-4)
    status = log["status"].astype(np.int64)
    assert status[k] & FLAG_FAULT and not np.any(status[:k] & FLAG_FAULT)
    assert log["u"][k] == 0.0 and np.max(np.abs(log["u"][:k])) > 0.1
    m = json.loads((out / "metrics.json").read_text())
    assert m["records"] == k + 1 and m["exit_code"] == EXIT_SENSOR
    assert m["fault"]["sample"] == k and m["fault"]["words"] == f"{words} at sample {k}"
    assert (out / "plot.png").stat().st_size > 10_000
    faults = json.loads((out / "target_faults.json").read_text())
    assert [f["code"] for f in faults] == [6 if "channel" in words else 5]
