"""`piezoctl run --remote firmware:...` is judged on the columns its engine logs (issue 18
point 5): the state estimate stays on the target, so q, qdot, Q, Qdot (and the law's
internals) are NaN by construction and marked "not logged", not read as divergence.

The firmware runs in QEMU (the image of tests/firmware/test_hil_qemu.py, built with a 1 s
watchdog: a QEMU step takes ~2 ms of wall time); the bench is the inproc emulator; the run
is the README's `piezoctl run` in a subprocess, 0.2 s of the paper's experiment.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "controller_c" / "firmware" / "tools"))
import fwrun  # noqa: E402

BIN = Path(sys.executable).parent

_missing = fwrun.tools_missing()
if _missing and not os.environ.get("PIEZOCTL_REQUIRE_ARM"):
    pytest.skip(f"ARM toolchain / QEMU not installed: {_missing}", allow_module_level=True)


def _listening(port: int, wait_s: float = 20.0) -> bool:
    """Whether a socket listens on 127.0.0.1:port (from /proc/net/tcp: a probe connection
    would be the one QEMU's wait=on server accepts)."""
    deadline = time.monotonic() + wait_s
    needle = f"0100007F:{port:04X}"
    while time.monotonic() < deadline:
        rows = Path("/proc/net/tcp").read_text().splitlines()[1:]
        if any(r.split()[1] == needle and r.split()[3] == "0A" for r in rows):
            return True
        time.sleep(0.05)
    return False


def test_healthy_remote_firmware_run_is_ok(firmware_build, tmp_path):
    elf = firmware_build("RATE_HZ=10000", "WATCHDOG_MS=1000")[0] / "piezoctl_fw.elf"
    out = tmp_path / "fw"
    with fwrun.QemuFirmware(elf, timeout_s=120) as q:
        assert _listening(q.port), "QEMU does not listen"
        r = subprocess.run([str(BIN / "piezoctl"), "run", "paper_step_disturbance",
                            "--transport", "inproc", "--remote", f"firmware:{q.url}",
                            "--duration", "0.2", "--out", str(out), "--quiet"],
                           capture_output=True, text=True, timeout=120, cwd=ROOT)
    text = r.stdout + r.stderr
    assert r.returncode == 0, text  # was 6: "unstable (non-finite state or command ...)"
    assert "verdict: ok" in r.stdout, text
    m = json.loads((out / "metrics.json").read_text())
    assert m["verdict"] == "ok" and m["n_samples"] == 2000
    assert {"q", "qdot", "Q", "Qdot"} <= set(m["columns_not_logged"])
    meta = json.loads((out / "log.meta.json").read_text())
    assert {"q", "qdot", "Q", "Qdot"} <= set(meta["columns_not_logged"])
    log = np.genfromtxt(out / "log.csv", delimiter=",", names=True)
    assert np.all(np.isnan(log["q"]))  # not logged: the estimate is on the target
    assert np.all(np.isfinite(log["u"])) and np.all(np.isfinite(log["y"]))
    assert np.max(np.abs(log["u"])) > 0.1  # the firmware did control
