"""``piezoctl target run`` stopped by SIGTERM does what Ctrl-C does (issue 18.7): the
target is stopped (the firmware ramps its output to 0 V and stops the front end's clock)
and the command exits 143 with one line, no traceback, after writing log.csv,
metrics.json (verdict interrupted) and plot.png of the records up to the stop.

The servo runs in QEMU (UART0 = the host link on a pty, UART1 = the front-end bridge, as
``make qemu-servo``); the signal is sent once the command has printed its first progress
line (the records are coming).
"""

from __future__ import annotations

import json
import os
import signal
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


@pytest.fixture(scope="module")
def elf(firmware_build):
    return firmware_build("RATE_HZ=10000")[0] / "piezoctl_fw.elf"


def test_target_run_sigterm_stops_the_target_and_exits_143(elf, tmp_path):
    exp = paper_variant(tmp_path, 2.0)  # 20000 samples: still running at the signal
    trace = tmp_path / "bridge.csv"
    with fwrun.QemuServo(elf, timeout_s=300, host_link="pty") as q:
        q.start_bridge(str(exp), trace=trace, timeout=20.0)
        p = subprocess.Popen([str(PIEZOCTL), "target", "run", str(exp), "--port",
                              q.host_url(), "--out", str(tmp_path / "out"),
                              "--connect-timeout", "30"],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            line = p.stdout.readline()  # "target NAME: k/n records": the run is under way
            assert "records" in line, (line, p.stderr.read() if p.poll() is not None else "")
            p.send_signal(signal.SIGTERM)
            stdout, stderr = p.communicate(timeout=120)
        finally:
            p.kill()
        rc, bout, berr = q.bridge_result(60)
    assert p.returncode == 143, stdout + stderr
    assert "Traceback" not in stderr
    assert stderr.strip().splitlines()[-1] == \
        "piezoctl: terminated (SIGTERM): target stopped (ramp to 0 V)"
    # the firmware stopped the front end's clock before the end of the experiment, at 0 V
    assert rc == 0 and "stopped by the firmware at sample" in bout, bout + berr
    k_stop = int(bout.split("stopped by the firmware at sample")[1].split(")")[0])
    assert 0 < k_stop < 20_000
    volts = np.loadtxt(trace, delimiter=",", skiprows=1, usecols=3, ndmin=1)
    assert np.max(np.abs(volts)) > 0.1 and volts[-1] == 0.0
    # the records up to the stop are written, as run and sim do (on c14103b: no files)
    out = tmp_path / "out"
    with open(out / "log.csv") as f:
        header = f.readline().strip().split(",")
    log = np.loadtxt(out / "log.csv", delimiter=",", skiprows=1, ndmin=2)
    t, u = log[:, header.index("t")], log[:, header.index("u")]
    rows = len(log)
    assert 0 < rows < 20_000
    # gap-free from sample 0 at 10 kHz, up to the stop: the ramp's last command is 0 V
    np.testing.assert_allclose(t, np.arange(rows) * 1e-4, rtol=0, atol=1e-9)
    assert np.max(np.abs(u)) > 0.1 and u[-1] == 0.0
    assert rows <= k_stop + 1
    m = json.loads((out / "metrics.json").read_text())
    assert m["verdict"] == "interrupted"
    assert m["exit_code"] == 143 and m["verdict_exit_code"] == 143
    assert m["reason"] == "terminated (SIGTERM)"
    assert m["records"] == rows and m["samples_planned"] == 20_000
    assert m["verdict_reason"] == f"terminated (SIGTERM) at sample {rows} of 20000"
    assert (out / "plot.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert f"verdict: interrupted (terminated (SIGTERM) at sample {rows} of 20000)" in stdout
