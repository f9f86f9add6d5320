"""``make qemu-servo`` (issue 18.6): the servo image in QEMU with the emulator bridge as
its front end, for ``piezoctl target info`` / ``target run`` by hand over the TCP port it
prints. Run as the docs say: the port from make's output, ``target info``, ``target run``
twice (the bridge serves every arm from the experiment's x0: the same log twice), then
SIGTERM to make ends QEMU and the bridge."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "controller_c" / "firmware" / "tools"))
import fwrun  # noqa: E402

from tests.experiments import paper_variant  # noqa: E402

_missing = fwrun.tools_missing()
if _missing and not os.environ.get("PIEZOCTL_REQUIRE_ARM"):
    pytest.skip(f"ARM toolchain / QEMU not installed: {_missing}", allow_module_level=True)

PIEZOCTL = Path(sys.executable).parent / "piezoctl"


def test_make_qemu_servo_serves_target_info_and_run(tmp_path):
    port = fwrun.free_port()
    make = subprocess.Popen(
        ["make", "-C", str(ROOT / "controller_c" / "firmware"), "qemu-servo",
         f"QEMU_PORT={port}", f"BUILD={tmp_path / 'build'}", f"PYTHON={sys.executable}",
         f"PREFIX={fwrun.PREFIX}", f"QEMU={fwrun.QEMU}"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True)
    lines: list[str] = []
    found = threading.Event()

    def read() -> None:
        for line in make.stdout:
            lines.append(line)
            if "host link: socket://" in line:
                found.set()

    threading.Thread(target=read, daemon=True).start()
    try:
        assert found.wait(180), "".join(lines)
        url = re.search(r"host link: (socket://\S+)", "".join(lines)).group(1)
        assert url == f"socket://127.0.0.1:{port}"
        r = subprocess.run([str(PIEZOCTL), "target", "info", "--port", url,
                            "--connect-timeout", "30"], capture_output=True, text=True,
                           timeout=120)
        assert r.returncode == 0, r.stderr
        assert re.search(r"^state\s+idle$", r.stdout, re.M)
        exp = paper_variant(tmp_path, 0.05)
        logs = []
        for i in range(2):
            out = tmp_path / f"run{i}"
            r = subprocess.run([str(PIEZOCTL), "target", "run", str(exp), "--port", url,
                                "--out", str(out), "-q"], capture_output=True, text=True,
                               timeout=180)
            assert r.returncode == 0, r.stderr
            assert json.loads((out / "metrics.json").read_text())["records"] == 500
            logs.append((out / "log.csv").read_bytes())
        assert logs[0] == logs[1]
        os.kill(make.pid, signal.SIGTERM)
        make.wait(30)
        deadline = time.monotonic() + 30
        while True:  # QEMU (its argv names the port) and the bridge end within the bound
            left = subprocess.run(["pgrep", "-f", f"tcp:127.0.0.1:{port},"],
                                  capture_output=True, text=True).stdout.split()
            if not left or time.monotonic() > deadline:
                break
            time.sleep(0.1)
        assert not left, f"QEMU left behind: {left}"
    finally:
        if make.poll() is None:
            os.killpg(make.pid, signal.SIGKILL)
            make.wait()
