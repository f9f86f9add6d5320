"""The DAQ role's sample ISR within a quarter of a 20 us period (issue 23 goal): the
piezoctl_daqbench.elf image (controller_c/firmware/daqbench.c) in QEMU -icount shift=0
(1 instruction = 1 ns of virtual time, calibrated by the CAL line), 1000 samples through
daq_fe_complete, each answered in time. Cycles assume CPI 1.3 on the STM32F407 at 168 MHz
(docs/firmware.md "Budget"); on the board the same image's counter is DWT->CYCCNT."""

from __future__ import annotations

import os
import subprocess

import fwrun
import pytest

pytestmark = pytest.mark.skipif(bool(fwrun.tools_missing()) and
                                not os.environ.get("PIEZOCTL_REQUIRE_ARM"),
                                reason=f"missing {fwrun.tools_missing()}")
CPI, CORE_HZ, PERIOD_S = 1.3, 168e6, 20e-6


def test_daq_isr_within_a_quarter_of_20us(firmware_build) -> None:
    build, _ = firmware_build("RATE_HZ=10000")
    res = subprocess.run(fwrun.qemu_cmd(build / "piezoctl_daqbench.elf", "-semihosting-config",
                                        "enable=on,target=native", "-serial", "stdio"),
                         capture_output=True, text=True, timeout=120, **fwrun.popen_kwargs())
    assert res.returncode == 0, res.stdout + res.stderr
    parts, cal = {}, None
    for line in res.stdout.splitlines():
        f = line.split()
        if f[:1] == ["CAL"]:
            cal = int(f[1]) / int(f[2])
        elif f[:1] == ["PART"]:
            parts[f[1]] = [int(v) for v in f[2:]]
    assert cal and {"isr", "drain", "command", "base"} <= parts.keys()
    n = parts["isr"][0]
    assert parts["isr"][2] == n and parts["isr"][3] == 0  # every sample answered in time
    instr = {k: (v[1] - parts["base"][1]) * cal / n for k, v in parts.items() if k != "base"}
    print({k: round(v) for k, v in instr.items()})
    budget = 0.25 * PERIOD_S * CORE_HZ / CPI  # 646 instructions
    assert 50 < instr["isr"] <= budget
    # the whole per-sample work (ISR + the main loop's Measurement frame and command)
    # still fits one 20 us period at the assumed CPI
    total = instr["isr"] + instr["drain"] + instr["command"]
    assert total * CPI / CORE_HZ < PERIOD_S
