#!/usr/bin/env python3
"""Per-step budget of the firmware: instructions per pz_icsmc_step measured on the
target (QEMU mps2-an386, -icount shift=0), implied time and maximum rate at 168 MHz,
flash and RAM of the control image for both boards.

Method: the self-test image runs PZ_BENCH_N = 1000 steps, reading the 25 MHz CMSDK timer
before and after each pz_icsmc_step call, and the same loop calling an empty function;
the difference is the step. Under -icount shift=0 one guest instruction is 1 ns of virtual
time; the image's calibration loop (200000 instructions of subs/bne) confirms the ticks ->
instructions factor (40) instead of assuming it. Instruction counts are deterministic:
this is one run, not a timing.

Time at 168 MHz ASSUMES 1.3 cycles per instruction on the Cortex-M4F (most ALU/FPU ops
single-cycle, loads/stores pipelined, taken branches 2-4 cycles, flash at 5 wait states
hidden by the ART accelerator on straight-line code; VDIV/VSQRT 14 cycles only on the slip
path). Measure it on the board with the same image (DWT->CYCCNT) to replace the assumption.

Usage: python benchmarks/firmware_budget.py [--opt=-Os --opt=-O3] [--cpi 1.3] [--mhz 168]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "controller_c" / "firmware" / "tools"))
import fwrun  # noqa: E402

GOAL_US, GOAL_FLASH, GOAL_RAM = 2.0, 16 * 1024, 4 * 1024
CASES = {
    "paper4_small": "paper preset, 4 MRC elements, small signals (no saturation)",
    "paper4_sat": "paper preset, closed-loop magnitudes (saturation + anti-windup)",
    "mrc5_slip_worst": "5 finite MRC elements all slipping, saturating (worst case)",
}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--opt", action="append", help="optimisation level(s) (default: -Os)")
    ap.add_argument("--cpi", type=float, default=1.3, help="assumed cycles per instruction")
    ap.add_argument("--mhz", type=float, default=168.0)
    a = ap.parse_args()
    missing = fwrun.tools_missing()
    if missing:
        print(f"missing tools: {missing}", file=sys.stderr)
        return 2
    for opt in a.opt or ["-Os"]:
        with tempfile.TemporaryDirectory() as tmp:
            mps2, stm = Path(tmp) / "mps2", Path(tmp) / "stm32"
            fwrun.make(mps2, f"OPT={opt}")
            fwrun.make(stm, f"OPT={opt}", "BOARD=stm32f407")
            st = fwrun.run_selftest(mps2 / "piezoctl_selftest.elf")
            if st.returncode != 0 or not st.end:
                print(st.raw[-2000:], file=sys.stderr)
                return 1
            ipt = st.instr_per_tick()
            print(f"\n== OPT={opt}  (calibration: {st.cal[0]} instructions = {st.cal[1]} ticks"
                  f" -> {ipt:.2f} instructions/tick; CPI {a.cpi} assumed at {a.mhz:g} MHz)")
            print(f"{'case':<17} {'instr/step':>10} {'max 1 step':>10} {'us/step':>8} "
                  f"{'max rate kHz':>12}  goal <{GOAL_US:g} us")
            for name, what in CASES.items():
                n, t_step, t_base, mx_step, mx_base = st.bench[name]
                instr = (t_step - t_base) * ipt / n
                mx = (mx_step - mx_base) * ipt  # +-1 tick = +-40 instructions
                us = instr * a.cpi / a.mhz
                print(f"{name:<17} {instr:>10.0f} {mx:>10.0f} {us:>8.2f} {1e3 / us:>12.0f}  "
                      f"{'ok' if us < GOAL_US else 'OVER'}   {what}")
            print(f"{'image':<34} {'flash B':>8} {'RAM B':>7}  goal <{GOAL_FLASH} / <{GOAL_RAM}")
            for label, elf in (("mps2-an386 piezoctl_fw.elf", mps2 / "piezoctl_fw.elf"),
                               ("stm32f407  piezoctl_fw.elf", stm / "piezoctl_fw.elf")):
                s = fwrun.elf_size(elf)
                ok = s["flash"] < GOAL_FLASH and s["ram"] < GOAL_RAM
                print(f"{label:<34} {s['flash']:>8} {s['ram']:>7}  {'ok' if ok else 'OVER'}"
                      f"   (text {s['text']}, data {s['data']}, bss {s['bss']} incl. 1 KB stack)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
