"""``piezoctl target``: the firmware as a servo (loop on the target, host configures/records).

    piezoctl target info --port SPEC
    piezoctl target upload EXPERIMENT --port SPEC       controller, observer, wave, recorder
    piezoctl target start --port SPEC                   arm: the loop starts with the next sample
    piezoctl target stop --port SPEC                    ramp to 0 V, then idle
    piezoctl target run EXPERIMENT --port SPEC --out DIR

SPEC is a pyserial URL with an optional ``@BAUD``: ``/dev/ttyACM0`` (2.625 Mbaud default),
``/dev/pts/N`` (QEMU's host UART), ``socket://127.0.0.1:PORT`` (``make qemu-servo``: the
servo in QEMU with the emulator bridge as its front end, on port 4321).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from piezoctl.commands._common import add_command, add_lab_options
from piezoctl.exitcodes import EXIT_CONFIG, EXIT_DEVICE, EXIT_LINK, EXIT_OK

#: The line of ``piezoctl --help`` and the text of ``piezoctl target --help``.
HELP = "the firmware as a servo: show, configure, start, stop, run an experiment"
DESCRIPTION = (
    "The loop runs on the target, paced by its analog front end (the "
    "STM32F407's ADC, or the emulator bridge under QEMU); the host only configures "
    "(every value read back) and records (the recorder's stream, gap-free by its "
    "sequence numbers). 'run' writes log.csv, metrics.json and plot.png like sim. "
    "A fault on the target ends the run at once: one line in words (e.g. 'current "
    "channel out of range (\u00b1102.4 \u00b5A) at sample 1002'), exit 4 (a sensor "
    "channel, the front end silent), 3 (host link lost) or 5, and the files up to the "
    "fault. Ctrl-C, SIGTERM or SIGHUP stops the target with the ramp to 0 V, writes the "
    "files of the records up to the stop (verdict interrupted) and exits 130, 143 or "
    "129. To try it without a board: "
    "'make qemu-servo' boots the servo in QEMU with the emulator as its front end and "
    "prints the port (--port socket://127.0.0.1:4321)."
)


def _open(args: argparse.Namespace):
    from piezoctl.engines.target_link import open_target

    return open_target(args.port, timeout=args.timeout, connect_timeout=args.connect_timeout)


def _upload(tg, setup, observer: str) -> None:
    from piezoctl.engines.target import upload_setup

    upload_setup(tg, setup, observer)  # law, observer, wave, recorder, ff, filter, learning


def _summary(exp, res, out: Path) -> None:
    """The run's lines on stdout and ``target_faults.json`` (also for a run that faulted)."""
    m = res.metrics
    print(f"{exp.name} on target: {m['records']} samples, recorder gap-free, "
          f"dropped {m['recorder_dropped']}")
    if m["records"]:
        print(f"  peak |u| = {m['peak_abs_u_V']:.3f} V, error rms "
              f"{m['rms_error_m'] * 1e6:.4f} um, final {m['final_error_m'] * 1e9:.3f} nm")
    lr = m.get("learning")
    if lr is not None:  # the learning feedforward (docs/learning.md): how it ended
        print(f"  learning: {lr['updates']} updates, {lr['frozen'] or 'still learning'}; "
              f"table: {lr['table_file']}")
    print(f"  log: {out / 'log.csv'}\n  metrics: {out / 'metrics.json'}"
          + (f"\n  plot: {out / 'plot.png'}" if m["records"] else ""))
    (out / "target_faults.json").write_text(json.dumps(res.faults) + "\n")


def cmd_target(args: argparse.Namespace) -> int:
    """Dispatch ``piezoctl target ACTION``."""

    from piezoctl.engines.remote import RemoteError
    from piezoctl.engines.target import CMD_ARM, TargetError, TargetFault, run_on_target
    from piezoctl.link.transport import LinkError

    exp = None
    if args.action in ("upload", "run"):
        if not args.experiment:
            print(f"piezoctl: error: target {args.action} needs an EXPERIMENT", file=sys.stderr)
            return EXIT_CONFIG
        from piezoctl.cli_lab import load_experiment, log_options

        exp, overrides = load_experiment(args.experiment, args)
        from piezoctl.engines.target_config import refuse_feedforward
        from piezoctl.preflight import warn_design_rate

        refuse_feedforward(exp, f"target {args.action}", servo=True)  # exit 2 before the port is opened
        from piezoctl.engines.target_config import wave_config

        try:
            wave_config(exp)  # a reference the wave generator cannot play: exit 2, no port
        except ValueError as exc:
            print(f"piezoctl: error: {exc}", file=sys.stderr)
            return EXIT_CONFIG

        warn_design_rate(exp)
        lopts = log_options(args, {"overrides": overrides, "transport": args.port,
                                   "bench": "target", "mode": "target"})
    observer = args.observer or (exp.observer if exp is not None and exp.observer else None) \
        or "paper_kalman"
    setup = None
    if exp is not None:  # the one resolved setup of the upload / run (the loaders' checks)
        from piezoctl.setup import resolve

        setup = resolve(exp, overrides, observer=observer, strict=False)
    live = None
    if args.action == "run" and args.live is not None:
        from dataclasses import replace

        from piezoctl.cli_lab import live_feed

        live = live_feed(args, exp, Path(args.out) if args.out  # before the port is opened
                         else Path("runs") / f"{exp.name}_target")
        lopts = replace(lopts, live=live)
    try:
        tg = _open(args)
    except (LinkError, OSError, ValueError) as exc:
        if live is not None:
            live.close()
        print(f"piezoctl: error: {exc}", file=sys.stderr)
        return EXIT_LINK
    try:
        if args.action == "info":
            info = tg.info()
            for k, v in info.items():
                print(f"{k:22s} {v:g}" if isinstance(v, float) else f"{k:22s} {v}")
        elif args.action == "upload":
            _upload(tg, setup, observer)
            print(f"uploaded {exp.name}: controller {exp.controller}, observer {observer}, "
                  f"wave {exp.reference.kind}, recorder (read back and verified)")
        elif args.action == "start":
            tg.command(CMD_ARM)
            print(f"armed: state {tg.state()}")
        elif args.action == "stop":
            print(f"stopped: state {tg.stop()}")
        else:
            out = Path(args.out) if args.out else Path("runs") / f"{exp.name}_target"
            try:
                from piezoctl.cli_lab import setup_logging

                setup_logging(out, args.verbose)
                res = run_on_target(setup, tg, out, observer=observer, progress=not args.quiet,
                                    log_options=lopts)
            except KeyboardInterrupt as exc:  # Ctrl-C, SIGTERM, SIGHUP (piezoctl.signals)
                from piezoctl import signals

                run = getattr(exc, "run", None)  # the records up to the stop, written
                if run is not None:
                    _summary(exp, run, out)
                    print(f"  verdict: interrupted ({run.metrics['verdict_reason']})")
                print(f"piezoctl: {signals.reason(exc)}: target stopped (ramp to 0 V)",
                      file=sys.stderr)
                return signals.exit_code(exc)
            except TargetFault as exc:  # the records up to the fault are written
                if exc.run is not None:
                    _summary(exp, exc.run, out)
                print(f"piezoctl: error: {exc}", file=sys.stderr)
                return exc.exit_code
            _summary(exp, res, out)
    except (TargetError, RemoteError) as exc:
        print(f"piezoctl: error: {exc}", file=sys.stderr)
        return EXIT_DEVICE
    except LinkError as exc:
        print(f"piezoctl: error: {exc}", file=sys.stderr)
        return EXIT_LINK
    except ValueError as exc:
        print(f"piezoctl: error: {exc}", file=sys.stderr)
        return EXIT_CONFIG
    finally:
        tg.close()
        if live is not None:
            live.close()
    return EXIT_OK


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Register ``target``."""
    t = add_command(subparsers, "target", cmd_target, help=HELP, description=DESCRIPTION)
    t.add_argument("action", choices=["info", "upload", "start", "stop", "run"])
    t.add_argument("experiment", nargs="?", help="experiment TOML (upload, run)")
    t.add_argument("--port", required=True, metavar="SPEC",
                   help="the target's serial port: /dev/ttyACM0[@BAUD], /dev/pts/N, "
                   "socket://127.0.0.1:PORT (make qemu-servo prints it)")
    t.add_argument("--out", metavar="DIR", help="run: output directory (default "
                   "runs/<name>_target)")
    t.add_argument("--observer", help="observer preset (default: the experiment's, else "
                   "paper_kalman)")
    t.add_argument("--timeout", type=float, default=2.0, help="seconds per answer")
    t.add_argument("--connect-timeout", type=float, default=0.0,
                   help="keep retrying to open the port this long")
    add_lab_options(t, "run: live view of the records as they arrive (a window with a "
                    "display, else a status line)")
    return t
