"""--live window under a virtual X server (Xvfb): the viewer opens a real TkAgg window,
draws blitted frames that see the whole run (its live.json: the last sample time is the
end of the run, every sample counted), and the run's log is the same as without --live.

Skipped only if Xvfb is missing AND PIEZOCTL_REQUIRE_ARM is unset (CI sets it, and
.ci/run installs xvfb).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess

import numpy as np
import pytest
from piezoctl.cli import main
from piezoctl.logs.recorder import read_log

_missing = shutil.which("Xvfb") is None
if _missing and not os.environ.get("PIEZOCTL_REQUIRE_ARM"):
    pytest.skip("Xvfb not installed (apt-get install xvfb)", allow_module_level=True)


@pytest.fixture(scope="module")
def display():
    """A display of our own: Xvfb picks a free number and writes it to a pipe."""
    assert not _missing, "PIEZOCTL_REQUIRE_ARM is set but Xvfb is missing"
    r, w = os.pipe()
    proc = subprocess.Popen(["Xvfb", "-displayfd", str(w), "-screen", "0", "1024x768x24",
                             "-nolisten", "tcp"], pass_fds=(w,),
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    os.close(w)
    try:
        with os.fdopen(r) as f:
            num = f.readline().strip()  # written once the server accepts clients
        assert num.isdigit(), "Xvfb did not start"
        yield f":{num}"
    finally:
        proc.terminate()
        proc.wait(10)


def _same_log(a, b):
    la, lb = read_log(a / "log.csv"), read_log(b / "log.csv")
    for c in ("t", "r", "y", "u", "q", "Q", "F_m"):
        np.testing.assert_array_equal(la[c], lb[c])


def test_sim_live_window_sees_the_whole_run(tmp_path, display, monkeypatch, capfd):
    monkeypatch.setenv("DISPLAY", display)  # the viewer process is spawned with it
    assert main(["sim", "paper_step_disturbance", "--out", str(tmp_path / "a"),
                 "--duration", "0.5", "--live", "window"]) == 0
    info = json.loads((tmp_path / "a" / "live.json").read_text())
    assert info["mode"] == "window" and info["blit"] is True and not info["window_closed"]
    assert info["frames"] >= 1 and info["frames_drawn"] == info["frames"]
    assert info["full_redraws"] >= 1  # the background was drawn (and kept) at least once
    assert info["samples"] == 5000 and info["last_t"] == 0.4999
    assert "live: window:" in capfd.readouterr().err  # the summary line
    assert main(["sim", "paper_step_disturbance", "--out", str(tmp_path / "b"), "-q",
                 "--duration", "0.5"]) == 0
    _same_log(tmp_path / "a", tmp_path / "b")
    assert not (tmp_path / "b" / "live.json").exists()


def test_run_live_window_sees_the_whole_run(tmp_path, display, monkeypatch):
    monkeypatch.setenv("DISPLAY", display)
    common = ["run", "paper_step_disturbance", "--transport", "inproc", "--duration", "0.3",
              "--watchdog-ms", "1000", "-q"]
    assert main([*common, "--out", str(tmp_path / "a"), "--live", "window"]) == 0
    info = json.loads((tmp_path / "a" / "live.json").read_text())
    assert info["mode"] == "window" and not info["window_closed"]
    assert info["frames"] >= 1 and info["samples"] == 3000 and info["last_t"] == 0.2999
    assert main([*common, "--out", str(tmp_path / "b")]) == 0  # lockstep: deterministic
    _same_log(tmp_path / "a", tmp_path / "b")
