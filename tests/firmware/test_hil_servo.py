"""``make hil-servo``: the full paper experiment with the loop on the target in QEMU.

Runs piezoctl.engines.hil_servo (python -m) exactly as the make target does:
config/experiments/paper_step_disturbance.toml, 5 s at 10 kHz (50 000 samples), the
emulator bridge as the analog front end, the host only configuring and recording. Asserts
what the tool asserts (no missed sample, gap-free recorder, the log equal to the float32
twin within the derived bound 0) and that it wrote log.csv / metrics.json / plot.png with
every sample. 3-4 minutes of wall time here (the QEMU UART moves one byte per main-loop
turn), over the suite's budget: it runs only with PIEZOCTL_HIL_SERVO_FULL=1 (the house rule:
long variants behind a make target -- ``make hil-servo`` runs the same tool);
PIEZOCTL_HIL_SERVO_DURATION shortens it. The short closed-loop runs (twin, repeat, safety)
are in test_servo_qemu.py and always run.
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "controller_c" / "firmware" / "tools"))
import fwrun  # noqa: E402

if not os.environ.get("PIEZOCTL_HIL_SERVO_FULL"):
    pytest.skip("the full paper run is `make hil-servo` (PIEZOCTL_HIL_SERVO_FULL=1 here)",
                allow_module_level=True)
_missing = fwrun.tools_missing()
if _missing and not os.environ.get("PIEZOCTL_REQUIRE_ARM"):
    pytest.skip(f"ARM toolchain / QEMU not installed: {_missing}", allow_module_level=True)


def test_hil_servo_paper_run(tmp_path):
    from piezoctl.engines import hil_servo
    from piezoctl.logs.recorder import read_log

    args = ["--out", str(tmp_path / "hil_servo"), "--time-limit", "900"]
    duration = os.environ.get("PIEZOCTL_HIL_SERVO_DURATION")
    if duration:
        args += ["--duration", duration]
    assert hil_servo.main(args) == 0
    out = tmp_path / "hil_servo"
    log = read_log(out / "log.csv")
    n = round(float(duration or 5.0) * 10000)
    assert len(log["t"]) == n
    m = json.loads((out / "metrics.json").read_text())
    assert m["records"] == n and m["recorder_dropped"] == 0 and m["mode"] == "target"
    cmp = json.loads((out / "compare.json").read_text())
    assert cmp["max_abs_du_V"] == 0.0 and cmp["max_abs_dy_m"] == 0.0
    assert (out / "plot.png").stat().st_size > 10_000
    if not duration:  # the paper's claims hold on the target: step tracked, disturbance rejected
        assert m["rms_error_m"] < 2.5e-6 and abs(m["final_error_m"]) < 1e-7
