"""``piezoctl-emulator``: the emulated bench as its own process, speaking the real protocol.

Prints exactly one line to stdout as soon as it listens (then flushes): the link, then
the client and idle policy::

    PIEZOCTL-EMULATOR serial pty /dev/pts/5 policy: one client at a time; ...
    PIEZOCTL-EMULATOR serial tcp 127.0.0.1 40123 policy: ...
    PIEZOCTL-EMULATOR can slcan /dev/pts/6 policy: ...

The connection target is always the 4th field (pty path) or the 4th and 5th (TCP host
and port). It serves client after client (one at a time, each from a reset bench) until
Ctrl-C (SIGINT), SIGTERM or SIGHUP or, with ``--exit-after-idle S``, S seconds after the
last client left. On exit, one summary line of counters goes to stderr. Exit status (the
table of ``piezoctl --help``): 0 after the idle exit; 130 after Ctrl-C, 143 after SIGTERM,
129 after SIGHUP (128 + the signal: the server stopped cleanly, the summary printed); 2 for
a usage or configuration error. An ignored SIGHUP (``nohup``) stays ignored.
"""

from __future__ import annotations

import argparse
import signal
import sys
from typing import Any

from .options import add_bench_arguments, make_bench
from .server_loop import CLIENT_TIMEOUT_S

__all__ = ["build_server", "main"]

EPILOG = """\
examples:
  piezoctl-emulator config/experiments/paper_step_disturbance.toml --serial pty
  piezoctl-emulator paper_step_disturbance --serial tcp:0 --bench realistic
  piezoctl-emulator paper_step_disturbance --can slcan-pty --clock realtime

The listening line (stdout, one line, flushed), then the policy in words:
  PIEZOCTL-EMULATOR serial pty PATH policy: ...       host: serial:PATH
  PIEZOCTL-EMULATOR serial tcp HOST PORT policy: ...  host: serial:socket://HOST:PORT
  PIEZOCTL-EMULATOR can slcan PATH policy: ...        host: can:slcan:PATH (python-can)

Clients: one at a time. TCP: the bench is claimed by a client's first valid frame, not
by its connection: a connection that has sent none (silent, or garbage only) locks
nobody out, and is closed with Fault LINK_LOST after --client-timeout seconds; a
connection while another client holds the bench gets a Fault BUSY frame and is closed
(backlog 64). A pty is locked by the host that opens it (a second host exits 3). A
client silent for --client-timeout seconds is dropped (TCP: Fault LINK_LOST, closed).
Every session starts from a reset bench (sample 0). The emulator keeps serving after a
client leaves; --exit-after-idle S ends it S seconds after the last client left (never
before the first one connected).

Exit status: 0 after the idle exit; 130 after Ctrl-C, 143 after SIGTERM, 129 after
SIGHUP (stopped cleanly, summary printed: the table of piezoctl --help); 2 for a usage
or configuration error.

Watchdog: wall clock in realtime; in lockstep it counts bench time, and only a dead-peer
check (--link-timeout, default 2 s of wall clock without a command: Fault LINK_LOST)
reads the wall clock, so a loaded machine does not change a lockstep run.

lockstep: a VoltageCommand with seq k is answered by the Measurement seq k+1 (the plant
advanced one period); a Heartbeat by a Heartbeat and the Measurement of the current
sample. realtime: the plant runs on the wall clock from the first message received and
streams one Measurement per period.

--bench FILE.toml reads a [bench] table: preset = "ideal"|"realistic" plus any of the
DeviceConfig fields (seed, amp_gain, amp_rail_v, amp_slew_v_per_s, amp_bandwidth_hz,
current_noise_a, current_resolution_a, charge_gain_error, charge_offset_c,
charge_drift_c_per_s, charge_noise_c, charge_resolution_c, sensor_noise_m,
sensor_resolution_m, sensor_range_m).
"""


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="piezoctl-emulator",
        description="Emulated piezo bench (HV amplifier, charge amplifier, displacement "
                    "sensor around the plant) behind the piezoctl wire protocol.",
        epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("experiment", help="experiment TOML file or preset name "
                   "(plant, rate, x0, substeps, disturbance are used)")
    link = p.add_mutually_exclusive_group(required=True)
    link.add_argument("--serial", metavar="pty|tcp:PORT",
                      help="framed serial protocol on a new pseudo-terminal, or on TCP "
                           "127.0.0.1:PORT (0: ephemeral port, reported in the line)")
    link.add_argument("--can", metavar="slcan-pty",
                      help="slcan (Lawicel) CAN adapter emulated on a new pseudo-terminal")
    p.add_argument("--clock", choices=("lockstep", "realtime"), default="lockstep",
                   help="lockstep (deterministic, default) or realtime")
    add_bench_arguments(p)
    p.add_argument("--pace-can", action="store_true",
                   help="CAN only: deliver replies at the adapter's bit rate (the S command "
                   "python-can sends), worst-case bit stuffing")
    p.add_argument("--latency", type=float, default=0.0, metavar="S",
                   help="delay of every reply in seconds (default 0)")
    p.add_argument("--baud", type=float, default=None,
                   help="serial only: pace replies at this baud rate, 8N1 (default: none)")
    p.add_argument("--exit-after-idle", type=float, default=0.0, metavar="S",
                   help="exit S seconds after the last client left, never before the first "
                        "client (default 0: never)")
    p.add_argument("--client-timeout", type=float, default=CLIENT_TIMEOUT_S, metavar="S",
                   help="drop a client silent for S seconds (default "
                        f"{CLIENT_TIMEOUT_S:g}; 0: never)")
    return p


def build_server(args: argparse.Namespace) -> Any:
    """The server for parsed arguments (raises ValueError/FileNotFoundError on bad config)."""
    from piezoctl_core.experiment import Experiment

    from .servers import SerialServer, SlcanServer

    exp = Experiment.load(args.experiment)
    common = {"latency": args.latency, "exit_after_idle": args.exit_after_idle,
              "client_timeout": args.client_timeout}
    if args.can is not None:
        if args.can != "slcan-pty":
            raise ValueError(f"--can: only 'slcan-pty' is supported, got {args.can!r}")
        if args.baud is not None:
            raise ValueError("--baud applies to --serial only")
        bench = make_bench(exp, args, args.clock, seq_bits=8)
        return SlcanServer(bench, pace=args.pace_can, **common)
    spec = args.serial
    if spec == "pty":
        mode, port = "pty", 0
    elif spec.startswith("tcp:"):
        try:
            port = int(spec[4:])
        except ValueError:
            raise ValueError(f"--serial tcp:PORT: bad port {spec[4:]!r}") from None
        if not 0 <= port <= 65535:
            raise ValueError(f"--serial tcp:PORT: port out of range: {port}")
        mode = "tcp"
    else:
        raise ValueError(f"--serial: expected 'pty' or 'tcp:PORT', got {spec!r}")
    bench = make_bench(exp, args, args.clock, seq_bits=16)
    return SerialServer(bench, mode, port, baud=args.baud, **common)


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``piezoctl-emulator``."""
    args = _parser().parse_args(argv)
    try:
        server = build_server(args)
    except (ValueError, FileNotFoundError, OSError) as exc:
        print(f"piezoctl-emulator: error: {exc}", file=sys.stderr)
        return 2
    except Exception as exc:  # noqa: BLE001 - config errors of other types (ConfigError)
        print(f"piezoctl-emulator: error: {exc}", file=sys.stderr)
        return 2

    stopped_by: list[int] = []

    def _stop(signum: int, _frame: Any) -> None:
        stopped_by.append(signum)
        server.stop()

    for sig in (signal.SIGTERM, signal.SIGINT, signal.SIGHUP):
        if sig != signal.SIGHUP or signal.getsignal(sig) != signal.SIG_IGN:  # nohup
            signal.signal(sig, _stop)
    print(server.listen_line(), flush=True)
    reason = server.serve_forever()
    s = server.summary()
    s["exit"] = reason
    try:
        print("piezoctl-emulator: " + " ".join(f"{k}={v}" for k, v in s.items()),
              file=sys.stderr, flush=True)
    except OSError:  # a hang-up took the terminal
        pass
    # 130 Ctrl-C, 143 SIGTERM, 129 SIGHUP (piezoctl.exitcodes); 0 after the idle exit
    return 128 + stopped_by[0] if stopped_by and reason == "stopped" else 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
