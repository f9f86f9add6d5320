"""The DAQ role (controller_c/firmware/daq.c) built for the host against a mock board
(tests/firmware/c/daq_harness.c): what it does with an in-time, a late, a missing, a stale
and a non-finite command, the amplifier watchdog, the voltage limit, the dead-peer bound
where the front end waits (QEMU) and its parameters. No ARM toolchain needed: cc only."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
FW = ROOT / "controller_c" / "firmware"
CC = shutil.which("cc") or shutil.which("gcc") or shutil.which("clang")
PARAM = {"WATCHDOG_MS": 0x0001, "CLOCK_MODE": 0x0004, "DAQ_LATE_COMMANDS": 0x0240,
         "DAQ_SAMPLES": 0x0241}
WATCHDOG, STALE_SEQ, BAD_PARAM = 5, 4, 10
STATUS_WATCHDOG = 0x1000
LSB = 80.0 / 32768  # the 16-bit DAC of the build


def q(v: float) -> float:
    """The DAC's output for a command of v volts (rounded to the code)."""
    return round(v / LSB) * LSB

pytestmark = pytest.mark.skipif(CC is None, reason="no C compiler")


@pytest.fixture(scope="module")
def harness(tmp_path_factory):
    """``run(script, waits=0) -> list of output lines`` for a build with DAQ_FE_WAITS."""
    exes = {}

    def build(waits: int) -> Path:
        if waits not in exes:
            exe = tmp_path_factory.mktemp("daq") / f"daq_{waits}"
            subprocess.run(
                [CC, "-std=c11", "-O1", "-Wall", "-Wextra", "-Werror", "-Wconversion",
                 "-Wno-sign-conversion", f"-DDAQ_FE_WAITS={waits}u", "-DDAQ_WAIT_MS=500u",
                 "-DFE_DAC_BITS=16u", "-DFE_ADC_BITS=16u",
                 f"-I{ROOT / 'controller_c' / 'include'}", f"-I{FW}",
                 str(ROOT / "tests/firmware/c/daq_harness.c"), str(FW / "daq.c"),
                 str(FW / "link.c"), str(ROOT / "controller_c/src/pz_frame.c"),
                 str(ROOT / "controller_c/src/pz_protocol.c"), "-o", str(exe)],
                check=True, capture_output=True, text=True)
            exes[waits] = exe
        return exes[waits]

    def run(script: str, waits: int = 0) -> list[list[str]]:
        res = subprocess.run([str(build(waits))], input=script, capture_output=True,
                             text=True, check=True, timeout=30)
        return [ln.split() for ln in res.stdout.splitlines()]

    return run


def of(lines, kind):
    return [ln[1:] for ln in lines if ln[0] == kind]


def test_in_time_command_drives_its_period_once(harness) -> None:
    out = harness("hb\ntick\npoll\ncmd 0 5.0\ntick\npoll\ncmd 1 -2.5\ntick\npoll\ncount\n")
    assert of(out, "START") == [["10000"]]
    dac = of(out, "DAC")
    assert [float(d[0]) for d in dac] == [5.0, -2.5]  # 16-bit DAC: both codes exact
    meas = of(out, "MEAS")
    assert [int(m[0]) for m in meas] == [0, 1, 2]
    assert [float(m[4]) for m in meas] == [0.0, 5.0, -2.5]  # amp_voltage: the period before
    assert of(out, "COUNT") == [["3", "2", "0", "0", "0", "0"]]
    assert not of(out, "FAULT")


def test_late_command_is_not_applied_and_is_stale(harness) -> None:
    # period 0's command arrives after tick 1: the output is held, the command refused
    out = harness("tick\ntick\ncmd 0 7.0\npoll\ncmd 1 4.0\ntick\npoll\ncount\n")
    assert [float(d[0]) for d in of(out, "DAC")] == [q(4.0)]
    faults = of(out, "FAULT")
    assert len(faults) == 1 and int(faults[0][1]) == STALE_SEQ
    assert int(faults[0][3]) == (1 << 16) | 0  # expected seq 1, received 0
    meas = of(out, "MEAS")
    assert [float(m[4]) for m in meas] == [0.0, 0.0, q(4.0)]  # period 0 and 1: held at 0 V
    assert of(out, "COUNT")[0][1:3] == ["1", "2"]  # 1 applied; period 0 missing + 1 stale
    # a second command for period 0 (already written) is stale too
    out = harness("tick\ncmd 0 3.0\ncmd 0 9.0\npoll\ncount\n")
    assert [float(d[0]) for d in of(out, "DAC")] == [q(3.0)]
    assert int(of(out, "FAULT")[0][3]) == (1 << 16) | 0
    assert of(out, "COUNT")[0][2] == "1"


def test_missing_command_holds_then_watchdog_trips(harness) -> None:
    # WATCHDOG_MS 20 at 10 kHz = 200 periods without an in-time command after the first one;
    # tick k closes period k-1: periods 1..199 missing by tick 200, the 200th at tick 201
    script = "tick\ncmd 0 6.0\n" + "tick\npoll\n" * 200 + "count\n"
    out = harness(script)
    assert [float(d[0]) for d in of(out, "DAC")] == [q(6.0)]  # held: no write for 1..199
    assert not of(out, "FAULT")
    assert of(out, "COUNT")[0][2] == "199"
    out = harness(script + "tick\npoll\ncount\ncmd 201 1.0\ntick\ncmd 202 2.0\ntick\npoll\n"
                  "count\n")
    dac = of(out, "DAC")
    assert [float(d[0]) for d in dac] == [q(6.0), 0.0, q(2.0)]
    assert int(dac[1][2]) == STATUS_WATCHDOG
    faults = of(out, "FAULT")
    assert len(faults) == 1 and int(faults[0][1]) == WATCHDOG and int(faults[0][3]) == 20
    status = {int(m[0]): int(m[5]) for m in of(out, "MEAS")}
    assert status[200] & STATUS_WATCHDOG == 0 and status[201] & STATUS_WATCHDOG
    # the command of period 201 clears the trip (its period is at 0 V already): not
    # applied; the one of period 202 is
    assert status[202] & STATUS_WATCHDOG == 0 and status[203] & STATUS_WATCHDOG == 0
    counts = of(out, "COUNT")
    assert counts[1][4] == "1" and counts[2][1] == "2"  # one trip; 2 commands applied
    assert counts[2][5] == "0"  # polled every tick: nothing dropped


def test_main_loop_behind_drops_samples_counted(harness) -> None:
    out = harness("tick\n" * 10 + "poll\ncount\n")
    assert [int(m[0]) for m in of(out, "MEAS")] == list(range(8))  # the queue holds 8
    assert of(out, "COUNT")[0][5] == "2"


def test_watchdog_ms_parameter(harness) -> None:
    out = harness(f"set {PARAM['WATCHDOG_MS']} 1\ntick\ncmd 0 1.0\n" + "tick\n" * 11 +
                  f"poll\nset {PARAM['WATCHDOG_MS']} 0\nget {PARAM['CLOCK_MODE']}\n"
                  f"set {PARAM['CLOCK_MODE']} 0\n")
    pv = of(out, "PV")
    assert pv[0] == [str(PARAM["WATCHDOG_MS"]), "1", "0"]
    assert pv[1] == [str(PARAM["WATCHDOG_MS"]), "1", str(BAD_PARAM)]  # 0 ms refused
    assert pv[2] == [str(PARAM["CLOCK_MODE"]), "1", "0"]  # free-running clock: real time
    assert pv[3][2] == "11"  # READ_ONLY
    faults = of(out, "FAULT")  # 1 ms = 10 periods: tick 11 closes the 10th missing one
    assert len(faults) == 1 and int(faults[0][1]) == WATCHDOG and int(faults[0][3]) == 1


def test_voltage_limit_and_nonfinite(harness) -> None:
    out = harness("lim 10\ntick\ncmd 0 50\ntick\ncmd 1 nan\npoll\ntick\ncmd 2 -50\n")
    dac = [float(d[0]) for d in of(out, "DAC")]
    assert dac[0] <= 10.0 and dac[0] > 10.0 - 80.0 / 32768 * 1.01
    assert dac[1] >= -10.0 and len(dac) == 2
    faults = of(out, "FAULT")
    assert [int(f[1]) for f in faults] == [BAD_PARAM] and int(faults[0][3]) == 0x02


def test_missed_conversion_is_a_nan_measurement(harness) -> None:
    out = harness("tick\ncmd 0 1.0\nmissed\npoll\ncount\n")
    meas = of(out, "MEAS")
    assert meas[1][1:4] == ["nan", "nan", "nan"] and int(meas[1][5]) & 0x8000
    assert of(out, "COUNT")[0][3] == "1"


def test_waiting_front_end_dead_peer_bound(harness) -> None:
    # DAQ_FE_WAITS (QEMU's bridge waits for the DAC code): no late command is possible, the
    # deadline is DAQ_WAIT_MS (500 ms here) of board time, then 0 V and the watchdog
    out = harness("hb\ntick\ncmd 0 2.0\ntick\nwait 499\npoll\nwait 2\npoll\ntick\npoll\n"
                  f"get {PARAM['CLOCK_MODE']}\nget {PARAM['DAQ_LATE_COMMANDS']}\n", waits=1)
    dac = of(out, "DAC")
    assert [float(d[0]) for d in dac] == [q(2.0), 0.0, 0.0]  # tripped: tick 2 at once
    faults = of(out, "FAULT")
    assert len(faults) == 1 and int(faults[0][1]) == WATCHDOG and int(faults[0][3]) == 500
    pv = of(out, "PV")
    assert pv[0][1] == "0"  # CLOCK_MODE lockstep
    assert pv[1][1] == "1"


def test_first_power_on_slew_and_current_limits(harness) -> None:
    # 1000 V/s at 10 kHz: 0.1 V per period at most; 20 uA current limit
    out = harness("limits 1000 20e-6\ntick\ncmd 0 5.0\ntick\ncmd 1 5.0\ntick\ncmd 2 -5.0\n"
                  "tickc 25e-6\npoll\ntickc 1e-6\ncmd 4 0.05\n")
    dac = [float(d[0]) for d in of(out, "DAC")]
    assert dac[:3] == [q(0.1), q(q(0.1) + 0.1), q(q(q(0.1) + 0.1) - 0.1)]
    assert dac[3] == 0.0 and int(of(out, "DAC")[3][2]) == 0x8000  # over the current limit
    faults = of(out, "FAULT")
    assert [(int(f[1]), int(f[3])) for f in faults] == [(6, 4)]  # SENSOR_RANGE, current
    assert dac[4:] == [0.0]  # tick 4: tripped, 0 V at the tick; its command clears the trip
