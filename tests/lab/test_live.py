"""--live, headless: the viewer process renders with Agg into a file (or prints the
status line) from what the recorder hands it; it sees every sample count and the end of
the run, and the run's log is the same with and without it."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
from piezoctl.cli import main
from piezoctl.engines.runner import EXIT_OK, run_experiment
from piezoctl.link.transport import InprocTransport
from piezoctl.logs.live import LiveFeed
from piezoctl.logs.logfiles import LogOptions
from piezoctl.logs.recorder import read_log
from piezoctl_core.experiment import Experiment


def test_sim_live_png_sees_the_whole_run_and_does_not_change_the_log(tmp_path):
    png = tmp_path / "live.png"
    assert main(["sim", "paper_step_disturbance", "--out", str(tmp_path / "a"), "-q",
                 "--duration", "0.5", "--live", str(png)]) == 0
    assert main(["sim", "paper_step_disturbance", "--out", str(tmp_path / "b"), "-q",
                 "--duration", "0.5"]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    info = json.loads((tmp_path / "live.png.json").read_text())
    assert info["frames"] >= 1 and info["samples"] == 5000
    assert info["last_t"] == 0.4999
    a, b = read_log(tmp_path / "a" / "log.csv"), read_log(tmp_path / "b" / "log.csv")
    for c in ("t", "r", "y", "u"):
        np.testing.assert_array_equal(a[c], b[c])


def test_run_feeds_the_viewer_from_the_recorder(tmp_path, capfd):
    from piezoctl_emulator.bench import EmulatedBench
    from piezoctl_emulator.devices import DeviceConfig

    exp = replace(Experiment.load("paper_step_disturbance"), duration=0.3,
                  observer="paper_kalman")
    bench = EmulatedBench(exp, DeviceConfig.ideal(), clock="lockstep", watchdog_ms=1000.0)
    live = LiveFeed("status", exp.Ts, "test")
    try:
        res = run_experiment(exp, InprocTransport(bench), tmp_path, observer="paper_kalman",
                             progress=False, log_options=LogOptions(live=live))
    finally:
        live.close()
    assert res.exit_code == EXIT_OK and res.steps == 3000
    assert live.samples == 3000 and live.sent >= 1
    err = capfd.readouterr().err
    assert "live: t 0.30 s" in err and "deadline misses" in err and "error" in err
    assert read_log(tmp_path / "log.csv")["t"].size == 3000
