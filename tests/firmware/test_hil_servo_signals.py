"""Killing ``make hil-servo`` leaves no QEMU behind (issue 18.7).

``make -C controller_c/firmware hil-servo`` (what the top-level ``make hil-servo`` runs) is
started in its own session; once its qemu-system-arm runs, it gets SIGTERM (make, which
passes it to its shell only, or the Python driver), or a terminal's Ctrl-C (SIGINT to the
whole process group, here with SIGINT ignored from the start, as in a background job).
Within a bounded wait every process it started must be gone: QEMU under its ``timeout``
wrapper (its own process group: a Ctrl-C never reaches it), the front-end bridge, the
driver. Before the fix QEMU stayed, waiting on its port, until the 900 s time limit.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "controller_c" / "firmware" / "tools"))
import fwrun  # noqa: E402

_missing = fwrun.tools_missing()
if _missing and not os.environ.get("PIEZOCTL_REQUIRE_ARM"):
    pytest.skip(f"ARM toolchain / QEMU not installed: {_missing}", allow_module_level=True)


def _procs() -> dict[int, tuple[int, list[str]]]:
    """pid -> (parent pid, argv) of every process."""
    out = {}
    for p in os.listdir("/proc"):
        if not p.isdigit():
            continue
        try:
            stat = Path(f"/proc/{p}/stat").read_text()
            argv = Path(f"/proc/{p}/cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        out[int(p)] = (int(stat[stat.rindex(")") + 2:].split()[1]),
                       [a.decode(errors="replace") for a in argv if a])
    return out


def _tree(root: int, ps: dict[int, tuple[int, list[str]]]) -> set[int]:
    kids, grown = {root}, True
    while grown:
        grown = False
        for pid, (ppid, _) in ps.items():
            if ppid in kids and pid not in kids:
                kids.add(pid)
                grown = True
    return kids


def _alive(pid: int, argv0: str) -> bool:
    """The process still runs (a zombie has no argv) with the same program."""
    try:
        argv = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
    except OSError:
        return False
    return bool(argv[0]) and argv[0].decode(errors="replace") == argv0


@pytest.mark.parametrize(("who", "sig"), [("make", signal.SIGTERM),
                                          ("driver", signal.SIGTERM),
                                          ("group", signal.SIGINT)])
def test_killing_make_hil_servo_leaves_no_qemu(tmp_path, who, sig):
    cmd = ["make", "-C", str(ROOT / "controller_c" / "firmware"), "hil-servo",
           f"PYTHON={sys.executable}", f"HIL_SERVO_OUT={tmp_path / 'out'}",
           f"PREFIX={fwrun.PREFIX}", f"QEMU={fwrun.QEMU}"]

    def background_job() -> None:  # as `make hil-servo &` in a script: SIGINT ignored
        if who == "group":
            signal.signal(signal.SIGINT, signal.SIG_IGN)

    log = tmp_path / "make.log"
    with open(log, "wb") as f:
        make = subprocess.Popen(cmd, stdout=f, stderr=subprocess.STDOUT, start_new_session=True,
                                preexec_fn=background_job)
    started: dict[int, str] = {}
    try:
        deadline = time.monotonic() + 180
        qemu: list[int] = []
        while not qemu and time.monotonic() < deadline and make.poll() is None:
            ps = _procs()
            tree = _tree(make.pid, ps)
            qemu = [p for p in tree if ps[p][1] and
                    os.path.basename(ps[p][1][0]) == os.path.basename(fwrun.QEMU)]
            time.sleep(0.1)
        assert qemu, f"QEMU never started: {log.read_text()[-2000:]}"
        time.sleep(0.5)  # the bridge connects, the run begins
        ps = _procs()
        started = {p: ps[p][1][0] for p in _tree(make.pid, ps) - {make.pid} if ps[p][1]}
        driver = [p for p in started if "piezoctl.engines.hil_servo" in ps[p][1][1:3]]
        assert len(driver) == 1, started
        if who == "make":
            os.kill(make.pid, sig)
        elif who == "driver":
            os.kill(driver[0], sig)
        else:  # a terminal's Ctrl-C: the whole foreground group
            os.killpg(make.pid, sig)
        deadline = time.monotonic() + 30
        left = dict(started)
        while left and time.monotonic() < deadline:
            left = {p: a for p, a in left.items() if _alive(p, a)}
            time.sleep(0.1)
        assert not left, f"left behind after {sig.name} to {who}: {left}"
        make.wait(30)
        assert make.returncode != 0
    finally:
        for p, a in started.items():
            if _alive(p, a):
                os.kill(p, signal.SIGKILL)
        if make.poll() is None:
            os.killpg(make.pid, signal.SIGKILL)
            make.wait()
