"""Real time over a pty: the machine's floor, the C host loop and the Python host loop, side
by side in one run, at 1, 2, 5 and 10 kHz; the lockstep rate against the floor's unpaced
exchange; the paper's experiment in real time at 10 kHz against its lockstep run.

* floor -- ``benchmarks/floor/pz_floor.c`` (compiled here): a C "DAQ" sends 26 bytes (a
  Measurement's wire size) at absolute deadlines, a C "host" answers each with 12 bytes
  (a VoltageCommand's); no control, no Python. Missed = periods without an answer by the
  next deadline; latency = the host's turnaround (arrival -> answer written) and the round
  trip seen by the DAQ.
* C loop / Python loop -- ``piezoctl-emulator --clock realtime --serial pty`` streams one
  Measurement per period; ``piezoctl.engines.runner.run_experiment(loop="c"|"python")`` answers
  with the C observer and the open-loop controller (a lost sample cannot destabilise the
  beam and stop the table's run). Achieved = samples acted on per second; missed = samples
  never acted on; overruns = commands sent after the end of their sample's period;
  latency = arrival -> command written; CPU per period of the host loop (its thread) and of
  the emulator process.

Figures only, never assertions (docs/realtime.md says how to read them).

    python benchmarks/bench_realtime.py [--duration 5] [--rates 1000,2000,5000,10000]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
from piezoctl.engines.runner import run_experiment
from piezoctl.link.transport import SerialTransport
from piezoctl.logs.recorder import read_log
from piezoctl_core.experiment import Experiment

HERE = Path(__file__).resolve().parent
BIN = Path(sys.executable).parent
PRIO = 80
#: Real-time link timeout here: the Python emulator stalls for tens of ms on a loaded
#: machine; the default (max(10 periods, 20 ms)) would stop the run there.
LINK_TIMEOUT = 0.5
EMU_PRIO = 0  # set in main(): SCHED_FIFO priority of the emulator process (0: SCHED_OTHER)


def build_floor(tmp: Path) -> Path:
    exe = tmp / "pz_floor"
    subprocess.run([os.environ.get("CC", "cc"), "-O2", "-Wall", "-Wextra", "-o", str(exe),
                    str(HERE / "floor" / "pz_floor.c")], check=True)
    return exe


def floor(exe: Path, rate: float, duration: float, prio: int) -> dict:
    out = subprocess.run([str(exe), "pty", f"{rate:g}", f"{duration:g}", str(prio)],
                         capture_output=True, text=True, timeout=duration + 60, check=True)
    return json.loads(out.stdout)


def exp_file(base: Experiment, rate: float, tmp: Path) -> Path:
    src = Path(base.source).read_text().replace("rate_hz = 10000.0", f"rate_hz = {rate}")
    p = tmp / f"exp_{int(rate)}.toml"
    p.write_text(src)
    return p


def with_emulator(exp_path: Path, clock: str, fn, watchdog_ms: float = 1000.0):
    """Run fn(pty path) against an emulator process; returns (fn's result, emulator CPU s)."""
    proc = subprocess.Popen([str(BIN / "piezoctl-emulator"), str(exp_path), "--serial", "pty",
                             "--clock", clock, "--watchdog-ms", f"{watchdog_ms:g}",
                             "--exit-after-idle", "30"],
                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        path = proc.stdout.readline().split()[-1]
        if EMU_PRIO:  # "both real time": the emulator gets SCHED_FIFO too when permitted
            os.sched_setscheduler(proc.pid, os.SCHED_FIFO, os.sched_param(EMU_PRIO))
        res = fn(path)
        cpu = proc_cpu(proc.pid)  # before it is told to stop
    finally:
        proc.terminate()
        proc.wait(timeout=10)
    return res, cpu


def proc_cpu(pid: int) -> float:
    """User + system CPU seconds of a live process (/proc/PID/stat)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def host_run(exp: Experiment, exp_path: Path, loop: str, clock: str, tmp: Path,
             watchdog_ms: float = 1000.0, link_timeout: float | None = None) -> dict:
    out = tmp / f"{exp.name}_{int(exp.rate_hz)}_{loop}_{clock}"

    def go(path: str):
        return run_experiment(exp, SerialTransport(path), out, "paper_kalman", clock=clock,
                              progress=False, loop=loop, read_timeout=link_timeout)

    t0 = time.monotonic()
    res, emu_cpu = with_emulator(exp_path, clock, go, watchdog_ms)
    m = dict(res.metrics)
    m.update(exit=res.exit_code, steps=res.steps, wall=time.monotonic() - t0,
             emu_cpu_per_period_s=emu_cpu / max(1, exp.n_steps), log=read_log(out / "log.csv"))
    return m


def fmt_us(s: float) -> str:
    return f"{s * 1e6:7.0f}" if s == s and s >= 0 else "      -"


def tracking(log: dict, t_dist: float) -> dict:
    e = log["y"] - log["r"]
    after = log["t"] >= t_dist
    return {"peak_u_V": float(np.max(np.abs(log["u"]))),
            "err_after_dist_m": float(np.max(np.abs(e[after]))) if after.any() else float("nan"),
            "final_err_m": float(e[-1])}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=5.0, help="seconds per case")
    ap.add_argument("--rates", default="1000,2000,5000,10000")
    ap.add_argument("--skip-closed-loop", action="store_true")
    ap.add_argument("--emulator-other", action="store_true",
                    help="leave the emulator at SCHED_OTHER (default: SCHED_FIFO when allowed)")
    args = ap.parse_args()
    rates = [float(r) for r in args.rates.split(",")]
    tmp = Path(tempfile.mkdtemp(prefix="bench_rt_"))
    exe = build_floor(tmp)
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
        prio = PRIO
    except (PermissionError, OSError):
        prio = 0
    global EMU_PRIO
    EMU_PRIO = prio - 10 if prio and not args.emulator_other else 0
    base = replace(Experiment.load("paper_step_disturbance"), controller="open_loop")
    print(f"real time over a pty, {args.duration:g} s per case; SCHED_FIFO {prio} for the floor "
          f"and the C loop ({'granted' if prio else 'not permitted: SCHED_OTHER'}), the "
          f"emulator {f'SCHED_FIFO {EMU_PRIO}' if EMU_PRIO else 'SCHED_OTHER'}, the Python "
          "loop SCHED_OTHER; "
          f"{os.cpu_count()} CPUs, load {os.getloadavg()[0]:.1f}")
    head = (f"{'rate':>6s} {'case':10s} {'achieved':>9s} {'missed':>7s} {'overrun':>7s} "
            f"{'p50 us':>7s} {'p99 us':>7s} {'max us':>7s} {'host cpu':>8s} {'emu cpu':>8s} "
            "note")
    print(head)
    rows = []
    for rate in rates:
        exp = replace(base, rate_hz=rate, duration=args.duration)
        path = exp_file(base, rate, tmp)
        f = floor(exe, rate, args.duration, prio)
        print(f"{rate:6.0f} {'floor':10s} {f['achieved_hz']:9.0f} {f['missed']:7d} {'':>7s} "
              f"{fmt_us(f['host_turn_p50_s'])} {fmt_us(f['host_turn_p99_s'])} "
              f"{fmt_us(f['host_turn_max_s'])} {fmt_us(f['host_cpu_per_period_s'])} "
              f"{fmt_us(f['daq_cpu_per_period_s'])} round trip p50 "
              f"{f['rtt_p50_s'] * 1e6:.0f} p99 {f['rtt_p99_s'] * 1e6:.0f} us")
        rows.append(("floor", rate, f))
        for loop in ("c", "python"):
            m = host_run(exp, path, loop, "realtime", tmp, link_timeout=LINK_TIMEOUT)
            note = f"exit {m['exit']}" + (f" {m['reason']}" if m["exit"] else "")
            if loop == "c":
                note += f"; {m.get('scheduling', '')}"
            print(f"{rate:6.0f} {loop + ' loop':10s} {m.get('loop_rate_hz', 0):9.0f} "
                  f"{m['missed_samples']:7d} {m.get('deadline_overruns', 0):7d} "
                  f"{fmt_us(m.get('latency_p50_s', -1))} {fmt_us(m.get('latency_p99_s', -1))} "
                  f"{fmt_us(m.get('latency_max_s', -1))} {fmt_us(m.get('cpu_per_period_s', -1))} "
                  f"{fmt_us(m['emu_cpu_per_period_s'])} {note}")
            rows.append((loop, rate, {k: v for k, v in m.items() if k != "log"}))
    # goals, as ratios to the floor of the same rate (reported, never asserted)
    print("\nagainst the floor (goal: achieved within 10 %, missed and p99 within 1.5x):")
    fl = {r: d for c, r, d in rows if c == "floor"}
    for c, r, d in rows:
        if c == "floor":
            continue
        f = fl[r]
        per = f["periods"]
        f_miss = f["missed"] / per
        miss = (d["missed_samples"] + d.get("deadline_overruns", 0)) / max(1, r * args.duration)
        print(f"{r:6.0f} {c + ' loop':10s} achieved {d.get('loop_rate_hz', 0) / f['achieved_hz']:5.2f}"
              f"x floor, missed+late {miss * 100:5.1f} % vs floor {f_miss * 100:5.1f} %, p99 "
              f"{d.get('latency_p99_s', 0) / f['host_turn_p99_s']:5.2f}x floor turnaround")
    # lockstep against the floor's unpaced exchange
    u = floor(exe, 0, min(args.duration, 3.0), prio)
    lock = replace(Experiment.load("paper_step_disturbance"), duration=1.0)
    lpath = exp_file(lock, 10000.0, tmp)
    print(f"\nlockstep over the pty (paper experiment, {lock.n_steps} steps), floor unpaced "
          f"exchange {u['exchanges_per_s']:.0f}/s (goal: >= 80 %):")
    for loop in ("c", "python"):
        m = host_run(lock, lpath, loop, "lockstep", tmp)
        print(f"  {loop} loop: {m['loop_rate_hz']:.0f} steps/s = "
              f"{m['loop_rate_hz'] / u['exchanges_per_s'] * 100:.0f} % of the floor; emulator "
              f"CPU {m['emu_cpu_per_period_s'] * 1e6:.0f} us/step, host loop CPU "
              f"{m['cpu_per_period_s'] * 1e6:.1f} us/step")
    if not args.skip_closed_loop:
        paper = Experiment.load("paper_step_disturbance")
        ppath = Path(paper.source)
        t_dist = float(paper.disturbance.get("t0", 2.5))
        print(f"\nthe paper's step + disturbance, {paper.duration:g} s at {paper.rate_hz:g} Hz, "
              f"ICSMC + Kalman observer, C loop (emulator watchdog 100 ms, link timeout "
              f"{LINK_TIMEOUT:g} s):")
        ref = host_run(paper, ppath, "c", "lockstep", tmp)
        rt = host_run(paper, ppath, "c", "realtime", tmp, watchdog_ms=100.0,
                      link_timeout=LINK_TIMEOUT)
        for name, m in (("lockstep", ref), ("real time", rt)):
            tr = tracking(m["log"], t_dist)
            extra = "" if name == "lockstep" else (
                f", achieved {m['loop_rate_hz']:.0f} Hz, missed {m['missed_samples']}, "
                f"overruns {m.get('deadline_overruns', 0)}, latency p99 "
                f"{m['latency_p99_s'] * 1e6:.0f} us, max {m['latency_max_s'] * 1e6:.0f} us")
            print(f"  {name:9s}: exit {m['exit']} ({m['reason']}), {m['steps']} samples, peak |u| "
                  f"{tr['peak_u_V']:.3f} V, max |e| after the disturbance "
                  f"{tr['err_after_dist_m'] * 1e6:.3f} um, final e {tr['final_err_m'] * 1e9:.2f} "
                  f"nm{extra}")
    shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
