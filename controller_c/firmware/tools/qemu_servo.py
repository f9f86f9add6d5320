#!/usr/bin/env python3
"""``make qemu-servo``: the servo image in QEMU with the emulator as its analog front end,
for ``piezoctl target info`` / ``target run`` by hand.

Boots ``piezoctl_fw.elf`` on mps2-an386 with UART0 (the host link) on TCP
``127.0.0.1:PORT`` (``nodelay=on``; QEMU does not wait for it: connect any time, as often
as you like) and UART1 on a second port for ``piezoctl_emulator.frontend_bridge
EXPERIMENT --serve`` (the plant, devices and ADC/DAC of EXPERIMENT; every arm of the servo
starts a run from its x0 with the same seeded noise). Prints the port to connect to, then
serves until Ctrl-C / SIGTERM / SIGHUP, which end QEMU and the bridge (both also die with
this process). Usage:

    qemu_servo.py ELF [EXPERIMENT] [--port PORT] [--fe-port PORT] [--bench JSON]
"""

from __future__ import annotations

import argparse
import signal
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import fwrun  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("elf", help="piezoctl_fw.elf (mps2-an386)")
    ap.add_argument("experiment", nargs="?",
                    default=str(fwrun.REPO / "config/experiments/paper_step_disturbance.toml"),
                    help="the experiment whose plant the bridge emulates")
    ap.add_argument("--port", type=int, default=4321, help="host link TCP port")
    ap.add_argument("--fe-port", type=int, default=0, help="front-end TCP port (default: free)")
    ap.add_argument("--bench", default=None, help="JSON of a [bench] table for the bridge")
    a = ap.parse_args(argv)

    def stop(signum: int, _frame) -> None:
        raise KeyboardInterrupt(signal.Signals(signum).name)

    fwrun.popen_kwargs()
    fwrun.die_with_parent()
    for s in (signal.SIGTERM, signal.SIGHUP, signal.SIGINT):
        signal.signal(s, stop)
    url = f"socket://127.0.0.1:{a.port}"
    try:
        with fwrun.QemuServo(Path(a.elf), timeout_s=0, host_link="tcp", host_port=a.port,
                             fe_port=a.fe_port or None, host_wait=False) as q:
            q.start_bridge(a.experiment, bench=a.bench, timeout=30.0, serve=True,
                           capture=False)
            print(f"qemu-servo: {Path(a.elf).name} in QEMU mps2-an386, front end = emulator "
                  f"bridge ({Path(a.experiment).name})\n"
                  f"  host link: {url}\n"
                  f"    piezoctl target info --port {url}\n"
                  f"    piezoctl target run {a.experiment} --port {url} --out runs/qemu_servo\n"
                  "  Ctrl-C ends QEMU and the bridge", flush=True)
            code = q.proc.wait()
            print(f"qemu-servo: QEMU ended (exit {code}): {q.close().strip()[-500:]}",
                  file=sys.stderr)
            return 1
    except KeyboardInterrupt:
        print("qemu-servo: stopped: QEMU and the bridge ended", file=sys.stderr)
        return 0


if __name__ == "__main__":
    sys.exit(main())
