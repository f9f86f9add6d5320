"""Sustained loop rate and p50/p99 loop latency per transport, in real time.

For each transport the emulator runs on the wall clock (`--clock realtime`) and streams one
Measurement per period; the host loop (the real `piezoctl.engines.runner`, with the C observer and
the `open_loop` controller so that a lost sample cannot destabilise the beam and stop the
run) answers each with a command. Reported: achieved loop rate, latency from measurement
arrival to command sent (p50/p99), missed samples and deadline misses. CAN frames carry the
sequence number mod 256; the host measures a gap from the arrival times
(``piezoctl.link.can_transport.CanSeqUnwrapper``), so a gap of any length is counted as missed.
Also the lockstep round trip per period, which bounds how fast CI can run an experiment.
Ratios are against inproc in the same run.

    python benchmarks/bench_transports.py [--rate 1000] [--duration 2]
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

from piezoctl.engines.runner import run_experiment
from piezoctl.link.transport import CanTransport, InprocTransport, SerialTransport
from piezoctl_core.experiment import Experiment

BIN = Path(sys.executable).parent


EXP_FILE: Path | None = None  # the experiment at the benchmark's rate, for the emulator


def with_emulator(args: list[str], clock: str, fn):
    proc = subprocess.Popen([str(BIN / "piezoctl-emulator"), str(EXP_FILE), *args,
                             "--clock", clock, "--watchdog-ms", "1000", "--exit-after-idle", "5"],
                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        return fn(proc.stdout.readline().split()[3])  # the pty path (4th field)
    finally:
        proc.terminate()
        proc.wait(timeout=10)


def one(name: str, make, exp: Experiment, clock: str) -> dict:
    with tempfile.TemporaryDirectory() as d:
        t0 = time.monotonic()
        res = make(lambda tr: run_experiment(exp, tr, d, "paper_kalman", clock=clock,
                                             progress=False))
        wall = time.monotonic() - t0
    m = res.metrics
    return {"name": name, "exit": res.exit_code, "steps": res.steps, "wall": wall, **m}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rate", type=float, default=2000.0, help="loop rate [Hz]")
    ap.add_argument("--duration", type=float, default=2.0, help="seconds per transport")
    args = ap.parse_args()
    from piezoctl_emulator.bench import EmulatedBench
    from piezoctl_emulator.devices import DeviceConfig

    global EXP_FILE
    base = replace(Experiment.load("paper_step_disturbance"), duration=args.duration,
                   controller="open_loop")
    rt = replace(base, rate_hz=args.rate)
    src = Path(base.source).read_text().replace("rate_hz = 10000.0", f"rate_hz = {args.rate}")
    tmp = tempfile.NamedTemporaryFile("w", suffix=".toml", delete=False)
    tmp.write(src)
    tmp.close()
    EXP_FILE = Path(tmp.name)
    cases = {
        "inproc": lambda e, c: (lambda run: run(InprocTransport(
            EmulatedBench(e, DeviceConfig.ideal(), clock=c, watchdog_ms=1000)))),
        "serial (pty)": lambda e, c: (lambda run: with_emulator(
            ["--serial", "pty"], c, lambda p: run(SerialTransport(p)))),
        "CAN (slcan on pty)": lambda e, c: (lambda run: with_emulator(
            ["--can", "slcan-pty"], c, lambda p: run(CanTransport("slcan", p)))),
    }
    print(f"real time at {args.rate:g} Hz, {args.duration:g} s each (C observer + open-loop "
          "controller on the host)")
    print(f"{'transport':20s} {'loop Hz':>9s} {'lat p50':>9s} {'lat p99':>9s} {'missed':>7s} "
          f"{'misses':>7s} {'exit':>4s}")
    for name, mk in cases.items():
        r = one(name, mk(rt, "realtime"), rt, "realtime")
        print(f"{name:20s} {r.get('loop_rate_hz', 0):9.0f} {r.get('latency_p50_s', 0) * 1e6:7.0f}us "
              f"{r.get('latency_p99_s', 0) * 1e6:7.0f}us {r['missed_samples']:7d} "
              f"{r.get('deadline_misses', 0):7d} {r['exit']:4d}")
    lock = replace(rt, duration=min(args.duration, 1.0))
    print(f"\nlockstep at {args.rate:g} Hz, {lock.n_steps} periods each: wall time per period "
          "(x inproc)")
    ref = None
    for name, mk in cases.items():
        r = one(name, mk(lock, "lockstep"), lock, "lockstep")
        per = 1.0 / r["loop_rate_hz"]  # from the log's wall-clock stamps, setup excluded
        ref = ref or per
        print(f"{name:20s} {per * 1e6:9.1f} us/period {per / ref:6.1f}x")


if __name__ == "__main__":
    main()
