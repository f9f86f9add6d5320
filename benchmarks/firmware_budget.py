#!/usr/bin/env python3
"""Per-step budget of the firmware: instructions per control step measured on the target
(QEMU mps2-an386, -icount shift=0), implied time and maximum rate at 168 MHz, flash and
RAM of the control image for both boards, against the goal (< 2 us/step, < 16 KB flash,
< 4 KB RAM) with how far each number is from it.

Cases (selftest.c): pz_icsmc_step alone (three input regimes); the frame codec alone
(a 24-byte ControlRequest frame through pz_frame_decoder_feed + payload decode, the
ControlOutput payload + pz_frame_encode, 18 bytes); and the firmware's whole control step
= codec + pz_observer_correct + pz_icsmc_step + pz_observer_predict, with the paper preset
and with 5 slipping MRC elements in both the controller and the observer (worst case).
The observer's share is the whole step minus codec and ICSMC.

Method: the self-test image runs PZ_BENCH_N = 1000 steps per case, reading the 25 MHz
CMSDK timer before and after each call, and the same loop calling an empty function;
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
    "paper4_small": "ICSMC only: paper preset, 4 MRC elements, small signals",
    "paper4_sat": "ICSMC only: closed-loop magnitudes (saturation + anti-windup)",
    "mrc5_slip_worst": "ICSMC only: 5 finite MRC elements all slipping, saturating",
    "codec_only": "frame decode (24 B ControlRequest) + encode (18 B ControlOutput)",
    "full_paper4_sat": "codec + observer + ICSMC + predict, paper preset",
    "full_mrc5_worst": "codec + observer + ICSMC + predict, 5 slipping MRC elements",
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
            got = {}
            for name, what in CASES.items():
                n, t_step, t_base, mx_step, mx_base = st.bench[name][:5]
                instr = (t_step - t_base) * ipt / n
                got[name] = instr
                mx = (mx_step - mx_base) * ipt  # +-1 tick = +-40 instructions
                us = instr * a.cpi / a.mhz
                print(f"{name:<17} {instr:>10.0f} {mx:>10.0f} {us:>8.2f} {1e3 / us:>12.0f}  "
                      f"{'ok' if us < GOAL_US else f'OVER x{us / GOAL_US:.1f}'}   {what}")
            obs = got["full_mrc5_worst"] - got["codec_only"] - got["mrc5_slip_worst"]
            full = got["full_mrc5_worst"]
            goal_instr = GOAL_US * a.mhz / a.cpi
            print(f"  worst whole step {full:.0f} instructions = codec {got['codec_only']:.0f}"
                  f" + observer (+ its MRC) ~{obs:.0f} + ICSMC (+ MRC) "
                  f"{got['mrc5_slip_worst']:.0f}; the 2 us goal is {goal_instr:.0f} "
                  f"instructions at CPI {a.cpi}: {full / goal_instr:.1f}x over "
                  f"({full * a.cpi / a.mhz:.1f} us, "
                  f"{full * a.cpi / a.mhz * 1e-6 * 10000 * 100:.1f} % of a 10 kHz period)")
            print(f"{'image':<34} {'flash B':>8} {'RAM B':>7}  goal <{GOAL_FLASH} / <{GOAL_RAM}")
            for label, elf in (("mps2-an386 piezoctl_fw.elf", mps2 / "piezoctl_fw.elf"),
                               ("stm32f407  piezoctl_fw.elf", stm / "piezoctl_fw.elf")):
                s = fwrun.elf_size(elf)
                ok = s["flash"] < GOAL_FLASH and s["ram"] < GOAL_RAM
                print(f"{label:<34} {s['flash']:>8} {s['ram']:>7}  {'ok' if ok else 'OVER'}"
                      f" ({100 * s['flash'] / GOAL_FLASH:.0f} % / {100 * s['ram'] / GOAL_RAM:.0f}"
                      f" % of the goal; text {s['text']}, data {s['data']}, bss {s['bss']}"
                      " incl. 1 KB stack)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
