"""The emulator's lockstep rate over a pty against the machine's floor, in one run.

* floor -- ``benchmarks/floor/pz_floor.c`` unpaced (lockstep's pattern: 12 bytes out, 26
  back, back to back, two C processes on a raw pty): exchanges per second.
* serial / slcan -- ``piezoctl-emulator --clock lockstep`` (``--serial pty`` or
  ``--can slcan-pty``) and ``piezoctl.engines.runner.run_experiment`` on the paper's experiment
  (ICSMC + Kalman; the C host loop on serial, the Python loop with python-can on slcan):
  steps per second from the log's wall-clock stamps, as a fraction of the floor, and the
  emulator's CPU per step (user + system, /proc, counted from its listening line to the
  end of the run, so its start-up is excluded).
* ``--baseline REV``: the same cases, interleaved, with the emulator (and piezoctl_core)
  Python sources of git revision REV (``git archive``; this checkout's compiled C plant,
  refused when ``hil_emulator/csrc`` differs), so before/after share the machine's load.
* in process: the per-step microseconds of the serial server's stages without a pty
  (frame decode, bench, reply encode) for this checkout.

Figures only, never assertions. The machine is shared: the load average is printed, and
each case is the median of ``--repeat`` runs.

    python benchmarks/bench_emulator.py [--steps 10000] [--can-steps 2000] [--repeat 3]
                                        [--baseline main]
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import subprocess
import sys
import tarfile
import tempfile
import time
from dataclasses import replace
from io import BytesIO
from pathlib import Path

from bench_realtime import build_floor, floor, proc_cpu
from piezoctl.engines.runner import run_experiment
from piezoctl.link.transport import CanTransport, SerialTransport
from piezoctl.logs.recorder import COLUMNS, read_log
from piezoctl_core.experiment import Experiment

ROOT = Path(__file__).resolve().parent.parent
EXP = ROOT / "config/experiments/paper_step_disturbance.toml"


def export_rev(rev: str, tmp: Path) -> dict[str, str]:
    """The environment that runs REV's emulator sources (this checkout's C plant)."""
    if subprocess.run(["git", "-C", str(ROOT), "diff", "--quiet", rev, "--",
                       "hil_emulator/csrc"]).returncode != 0:
        sys.exit(f"--baseline {rev}: hil_emulator/csrc differs from this checkout; its C plant "
                 "would have to be built")
    blob = subprocess.run(["git", "-C", str(ROOT), "archive", rev, "core_py/src",
                           "hil_emulator/src"], capture_output=True, check=True).stdout
    dest = tmp / "baseline"
    with tarfile.open(fileobj=BytesIO(blob)) as tf:
        tf.extractall(dest)  # noqa: S202 - our own repository
    import piezoctl_emulator

    pkg = Path(piezoctl_emulator.__file__).parent
    for so in pkg.glob("_pz_plant*.so"):
        shutil.copy(so, dest / "hil_emulator/src/piezoctl_emulator" / so.name)
    env = dict(os.environ)
    env["PYTHONPATH"] = f"{dest / 'core_py/src'}{os.pathsep}{dest / 'hil_emulator/src'}"
    return env


def lockstep(kind: str, steps: int, env: dict[str, str] | None, tmp: Path) -> dict:
    """One lockstep run against a fresh emulator: steps/s and emulator CPU per step."""
    exp = replace(Experiment.load("paper_step_disturbance"), observer="paper_kalman")
    exp = replace(exp, duration=steps / exp.rate_hz)
    link = ["--serial", "pty"] if kind == "serial" else ["--can", "slcan-pty"]
    proc = subprocess.Popen([sys.executable, "-m", "piezoctl_emulator.cli", str(EXP), *link,
                             "--clock", "lockstep", "--watchdog-ms", "1000",
                             "--exit-after-idle", "30"],
                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
                            env=env)
    try:
        path = proc.stdout.readline().split()[3]
        cpu0 = proc_cpu(proc.pid)
        tr = SerialTransport(path) if kind == "serial" else CanTransport("slcan", path)
        out = tmp / f"run_{kind}"
        res = run_experiment(exp, tr, out, "paper_kalman", clock="lockstep", progress=False,
                             loop="c" if kind == "serial" else "python")
        cpu = proc_cpu(proc.pid) - cpu0
        log = read_log(out / "log.csv")
        det = b"".join(log[c].tobytes() for c in COLUMNS if c not in ("t_wall", "latency"))
    finally:
        proc.terminate()
        proc.wait(timeout=10)
    if res.exit_code != 0:
        raise RuntimeError(f"{kind}: exit {res.exit_code} ({res.reason})")
    return {"rate": res.metrics["loop_rate_hz"], "cpu": cpu / max(1, res.steps), "log": det}


def in_process(n: int) -> dict[str, float]:
    """Per-step seconds of the serial server's stages, in process, without a pty."""
    from piezoctl_core.protocol import FrameDecoder, decode_message, encode_message
    from piezoctl_emulator.bench import EmulatedBench
    from piezoctl_emulator.devices import DeviceConfig
    from piezoctl_emulator.serial_server import SerialServer

    exp = Experiment.load("paper_step_disturbance")
    srv = SerialServer(EmulatedBench(exp, DeviceConfig.ideal(), watchdog_ms=1000), "pty")
    proto = srv.protocol
    frames = [encode_message("VoltageCommand", {"voltage": 1e-3 * k}, k, proto)
              for k in range(n)]
    out: dict[str, float] = {}
    dec = FrameDecoder(proto)
    t0 = time.process_time()
    msgs = [decode_message(dec.feed(f)[0], proto) for f in frames]
    out["decode (frame + payload)"] = time.process_time() - t0
    bench = EmulatedBench(exp, DeviceConfig.ideal(), watchdog_ms=1000)
    t0 = time.process_time()
    replies = [bench.handle(m.name, fields, k, 0.0) for k, (m, fields) in enumerate(msgs)]
    out["bench (VoltageCommand -> Measurement)"] = time.process_time() - t0
    flat = [r for rs in replies for r in rs]
    t0 = time.process_time()
    for r in flat:
        srv._encode(*r)
    out["encode (Measurement frame)"] = time.process_time() - t0
    srv.close()
    srv = SerialServer(EmulatedBench(exp, DeviceConfig.ideal(), watchdog_ms=1000), "pty")
    srv._holder = srv.in_session = True
    srv._write = len  # type: ignore[method-assign]
    t0 = time.process_time()
    for f in frames:
        srv._feed(f, 0.0)
    out["whole server path (no syscalls)"] = time.process_time() - t0
    srv.close()
    return {k: v / n for k, v in out.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=10000, help="lockstep steps over serial")
    ap.add_argument("--can-steps", type=int, default=2000, help="lockstep steps over slcan")
    ap.add_argument("--repeat", type=int, default=3, help="runs per case (median)")
    ap.add_argument("--baseline", metavar="REV", help="also run REV's emulator sources")
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="bench_emu_"))
    exe = build_floor(tmp)
    variants: dict[str, dict[str, str] | None] = {}
    if args.baseline:
        variants[f"baseline {args.baseline}"] = export_rev(args.baseline, tmp)
    variants["this checkout"] = None
    print(f"lockstep over a pty, paper experiment; {os.cpu_count()} CPUs, load "
          f"{' '.join(f'{x:.1f}' for x in os.getloadavg())}; median of {args.repeat}")
    rows: dict[tuple[str, str], list[dict]] = {}
    floors = []
    for _ in range(args.repeat):
        floors.append(floor(exe, 0, 2.0, 0)["exchanges_per_s"])
        for name, env in variants.items():
            for kind, n in (("serial", args.steps), ("slcan", args.can_steps)):
                rows.setdefault((name, kind), []).append(lockstep(kind, n, env, tmp))
    fl = statistics.median(floors)
    print(f"floor (C, unpaced pty exchange): {fl:.0f}/s "
          f"(runs: {', '.join(f'{f:.0f}' for f in floors)})")
    print(f"{'emulator':22s} {'link':7s} {'steps/s':>8s} {'x floor':>8s} {'emu CPU/step':>13s}")
    for (name, kind), rs in rows.items():
        rate = statistics.median(r["rate"] for r in rs)
        cpu = statistics.median(r["cpu"] for r in rs)
        print(f"{name:22s} {kind:7s} {rate:8.0f} {rate / fl:7.0%} {cpu * 1e6:10.0f} us")
    for kind in ("serial", "slcan"):
        logs = {r["log"] for (_, k), rs in rows.items() if k == kind for r in rs}
        print(f"{kind}: the logs of all runs (wall-clock columns aside) are "
              f"{'bit-identical' if len(logs) == 1 else 'DIFFERENT'}")
    print(f"load after: {' '.join(f'{x:.1f}' for x in os.getloadavg())}")
    print("\nin process, this checkout, serial server, per step (no pty, no syscalls):")
    for k, v in in_process(20000).items():
        print(f"  {k:40s} {v * 1e6:6.1f} us")
    shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
