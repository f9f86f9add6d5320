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

Servo ISR (servobench.c, the loop closed on the target): instructions per part of the
sample ISR -- front end (codes -> SI, plausibility, DAC code), observer (correct + predict
with its MRC), ICSMC + MRC (pz_icsmc_step with its own MRC; the ISR shares the observer's
estimate through pz_icsmc_step_fhat instead), wave (step), recorder (12 channels) -- and
the whole ISR, against the goal of half a 20 us period at 168 MHz = 1680 cycles (the 50 kHz
d-Drive rate). Cycles again ASSUME the CPI; on the board the same image's counter is
DWT->CYCCNT and gives cycles directly.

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
SERVO_GOAL_CYCLES = 1680
REC_WORDS = {"mps2": 524288, "stm32": 24576}  # controller_c/firmware/Makefile
SERVO_DOC = {
    "frontend": "3 codes -> SI, plausibility, DAC code",
    "observer": "pz_observer_correct + pz_observer_predict (incl. its MRC)",
    "icsmc_mrc": "pz_icsmc_step with its own MRC (the ISR shares the observer's instead)",
    "wave": "wave_next (step)",
    "recorder": "recorder_sample, 12 channels every sample",
    "isr": "servo_fe_complete: all of the above, MRC once, clamp, status",
    "filt2": "pz_filter_step, 2 biquads (the filter stage's chain alone)",
    "isr_filt2": "servo_fe_complete with the filter stage on (2 biquads, notches)",
    "ilc_h10": "pz_ilc_step, 10 harmonics, a 400-sample period (two updates)",
    "isr_ilc10": "servo_fe_complete with the learning (10 harmonics)",
    "icsmc_ff": "pz_icsmc_ff_step (ICSMC + MRC + the reference feedforward)",
    "isr_ff": "servo_fe_complete with the feedforward (FF_ENABLE, icsmc_ff)",
    "isr_ff_ilc10": "servo_fe_complete with the feedforward and the learning (issue 21)",
}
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
            sb = fwrun.run_servobench(mps2 / "piezoctl_servobench.elf")
            sipt = sb["_cal"][0] / sb["_cal"][1]
            n0, base = sb["base"]
            print(f"servo ISR per part ({n0} samples each; instructions/sample; cycles at CPI "
                  f"{a.cpi}; goal: whole ISR <= {SERVO_GOAL_CYCLES} cycles = half of 20 us at "
                  f"{a.mhz:g} MHz)")
            parts = {}
            for name in ("frontend", "observer", "icsmc_mrc", "wave", "recorder", "isr",
                         "filt2", "isr_filt2", "ilc_h10", "isr_ilc10", "icsmc_ff", "isr_ff",
                         "isr_ff_ilc10"):
                n, t = sb[name]
                parts[name] = (t - base) * sipt / n
                cyc = parts[name] * a.cpi
                print(f"  {name:<10} {parts[name]:>7.0f} instr {cyc:>7.0f} cycles "
                      f"{cyc / a.mhz:>6.2f} us  {SERVO_DOC[name]}")
            isr_cyc = parts["isr"] * a.cpi
            print(f"  whole ISR {parts['isr']:.0f} instructions ~ {isr_cyc:.0f} cycles: "
                  f"{'within' if isr_cyc <= SERVO_GOAL_CYCLES else 'OVER'} the "
                  f"{SERVO_GOAL_CYCLES}-cycle goal ({100 * isr_cyc / SERVO_GOAL_CYCLES:.0f} %); "
                  f"max rate {a.mhz * 1e3 / isr_cyc:.0f} kHz at 100 % load")
            print(f"{'image':<34} {'flash B':>8} {'RAM B':>7}  goal <{GOAL_FLASH} / <{GOAL_RAM}")
            for label, elf in (("mps2-an386 piezoctl_fw.elf", mps2 / "piezoctl_fw.elf"),
                               ("stm32f407  piezoctl_fw.elf", stm / "piezoctl_fw.elf")):
                s = fwrun.elf_size(elf)
                ring = REC_WORDS["stm32" if "stm32" in label else "mps2"] * 4
                s["ram"] -= ring  # the recorder ring is sized to the board's RAM on purpose
                print(f"  (recorder ring {ring} B not counted below)")
                ok = s["flash"] < GOAL_FLASH and s["ram"] < GOAL_RAM
                print(f"{label:<34} {s['flash']:>8} {s['ram']:>7}  {'ok' if ok else 'OVER'}"
                      f" ({100 * s['flash'] / GOAL_FLASH:.0f} % / {100 * s['ram'] / GOAL_RAM:.0f}"
                      f" % of the goal; text {s['text']}, data {s['data']}, bss {s['bss']}"
                      " incl. 1 KB stack)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
