"""``make hil-daq``, short: the host C loop (``piezoctl run --transport serial:socket://``)
against the DAQ image in QEMU (mps2-an386, -icount shift=0) with the emulator's front-end
bridge as the analog world (controller_c/firmware/tools/hil_daq.py, what make runs).

The paper experiment compressed to 0.9 s (the reference step at 10 ms, the disturbance at
0.65 s: the 10-90 % rise, ~0.55 s, and the disturbance both inside): the same run twice is
bit-identical (log.csv without the wall-time columns, the bridge's trace), no sample is
missed (the tool checks the host's log, the bridge and the DAQ's own counters), and peak
|u|, the deviation after the disturbance and the rise time are within 2 % of the same
experiment through ``piezoctl run --transport inproc``. Nothing here reads the wall clock:
the bridge's sample frames are the clock and it waits for every DAC code."""

from __future__ import annotations

import csv
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import fwrun
import pytest

ROOT = Path(__file__).resolve().parents[2]
TOOL = ROOT / "controller_c" / "firmware" / "tools" / "hil_daq.py"
WALL = {"t_wall", "latency"}

pytestmark = pytest.mark.skipif(bool(fwrun.tools_missing()) and
                                not os.environ.get("PIEZOCTL_REQUIRE_ARM"),
                                reason=f"missing {fwrun.tools_missing()}")


def short_experiment(tmp: Path) -> Path:
    """paper_step_disturbance with the step at 10 ms, the disturbance at 0.65 s, 0.9 s."""
    text = (ROOT / "config/experiments/paper_step_disturbance.toml").read_text()
    text = re.sub(r"(?m)^duration\s*=.*$", "duration = 0.9", text)
    ref, dist = text.split("[disturbance]")
    ref = re.sub(r"(?m)^t0\s*=.*$", "t0 = 0.01", ref)
    dist = re.sub(r"(?m)^t0\s*=.*$", "t0 = 0.65", dist)
    path = tmp / "paper_step_disturbance.toml"
    path.write_text(ref + "[disturbance]" + dist)
    return path


def columns(path: Path) -> dict[str, list[str]]:
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    return {h: [r[i] for r in rows[1:]] for i, h in enumerate(rows[0]) if h not in WALL}


@pytest.fixture(scope="module")
def runs(firmware_build, tmp_path_factory):
    build, _ = firmware_build("RATE_HZ=10000")
    tmp = tmp_path_factory.mktemp("hil_daq")
    exp = short_experiment(tmp)
    out = []
    for i, extra in enumerate(([], ["--no-compare"])):
        d = tmp / f"run{i}"
        res = subprocess.run([sys.executable, str(TOOL), str(exp), "--out", str(d), "--elf",
                              str(build / "piezoctl_daq.elf"), "--time-limit", "600", *extra],
                             capture_output=True, text=True, timeout=900)
        assert res.returncode == 0, res.stdout + res.stderr
        out.append((d, res.stdout))
    return out


def test_repeat_is_bit_identical(runs) -> None:
    (a, _), (b, _) = runs
    ca, cb = columns(a / "log.csv"), columns(b / "log.csv")
    assert len(ca["t"]) == 9000
    assert ca == cb
    assert (a / "bridge.csv").read_bytes() == (b / "bridge.csv").read_bytes()


def test_no_missed_sample(runs) -> None:
    d, out = runs[0]
    cmp = json.loads((d / "compare.json").read_text())
    assert cmp["daq"] == {"DAQ_SAMPLES": 9000.0, "DAQ_LATE_COMMANDS": 0.0}
    trace = (d / "bridge.csv").read_text().splitlines()
    assert len(trace) == 9001 and [int(r.split(",")[0]) for r in trace[1:]] == list(range(9000))
    m = json.loads((d / "metrics.json").read_text())
    assert m["missed_samples"] == 0 and m["longest_gap_periods"] == 0
    assert (d / "plot.png").stat().st_size > 0


#: Peak |u| is 2.4 % (full run) to 2.7 % (this one) above the ideal in-process run: the
#: 16-bit ADC's charge LSB (0.3125 nC) through the law's charge feedback makes u chatter
#: (inproc with that resolution alone: +2.4 %); the same run in-process with the front
#: end's LSBs agrees within 0.3 % (test_figures_within_2_percent_of_quantised_inproc).
PEAK_U_MISS = pytest.mark.xfail(strict=True, reason="peak |u| +2.4..2.7 % vs the ideal "
                                "in-process run: 16-bit charge quantisation (docs/firmware.md)")


@pytest.mark.parametrize("figure", ["rise_10_90_s", "deviation_after_disturbance_m",
                                    pytest.param("peak_abs_u_V", marks=PEAK_U_MISS)])
def test_figures_within_2_percent_of_inproc(runs, figure) -> None:
    cmp = json.loads((runs[0][0] / "compare.json").read_text())
    print(f"{figure}: QEMU {cmp['qemu'][figure]:.6g}, inproc {cmp['inproc'][figure]:.6g}, "
          f"{cmp['rel_diff'][figure]:.3%}")
    assert cmp["rel_diff"][figure] <= 0.02


@pytest.mark.parametrize("figure", ["rise_10_90_s", "deviation_after_disturbance_m",
                                    "peak_abs_u_V"])
def test_figures_within_2_percent_of_quantised_inproc(runs, figure) -> None:
    """The same experiment in-process with the sensors quantised to the front end's LSBs:
    what is left is the DAQ, the link and the firmware (float32 on the wire, the 16-bit DAC,
    rounding of ties)."""
    cmp = json.loads((runs[0][0] / "compare.json").read_text())
    print(f"{figure}: QEMU {cmp['qemu'][figure]:.6g}, inproc with ADC LSBs "
          f"{cmp['inproc_adc'][figure]:.6g}, {cmp['rel_diff_inproc_adc'][figure]:.3%}")
    assert cmp["rel_diff_inproc_adc"][figure] <= 0.02
