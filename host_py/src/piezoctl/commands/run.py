"""``piezoctl run EXPERIMENT --transport SPEC``: the host loop over a wire."""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import replace
from pathlib import Path

from piezoctl_core.config import ConfigError

from piezoctl import cli_lab
from piezoctl.commands._common import add_command, add_lab_options, setup_logging

#: The line of ``piezoctl --help`` and the text of ``piezoctl run --help``.
HELP = "run an experiment through a transport (bench, emulator process or inproc)"
DESCRIPTION = (
    "The host loop: read a measurement (tip, charge, current), estimate the "
    "state with the C observer, step the C controller, send the command, at the "
    "experiment's rate. Transports: serial:PATH|URL[@BAUD] (a /dev/tty*, a pty path or "
    "socket://127.0.0.1:PORT), can:INTERFACE:CHANNEL[@BITRATE] (python-can, e.g. "
    "can:slcan:/dev/pts/7; plain 'can' uses python-can's own configuration), "
    "inproc (the emulated bench in this process). On Ctrl-C, SIGTERM or SIGHUP, a "
    "link error, a sensor fault or a fault frame the output is ramped to 0 V, the log, "
    "metrics and plot are written and the exit code says why (130, 143, 129 for the "
    "signals). Before sample 0 the host reads the bench's SAMPLE_RATE, CLOCK_MODE and "
    "PROTOCOL_VERSION and refuses a mismatch (rate or clock: exit 2; protocol, no "
    "answer: exit 3); over a wire the plant, disturbance and x0 are the bench's. A "
    "completed run gets the verdict of `piezoctl sim` (ok, unstable, saturated) from the "
    "columns its engine logs, and 'degraded' (exit 9) when it missed more than 1 % of "
    "its samples or one gap was longer than 10 periods. A rate the link cannot carry in "
    "real time is refused (exit 2). With a [learning] table (docs/learning.md) both loops "
    "run the learning feedforward (the C the target runs), write DIR/learning_table.csv "
    "and print how far it learned and when and why it froze (not with --remote)."
)

TRANSPORT_FORMS = ("serial:PATH|URL[@BAUD], can (python-can's own configuration), "
                   "can:INTERFACE:CHANNEL[@BITRATE], inproc")


def _rate(spec: str, text: str, what: str) -> float:
    try:
        v = float(text)
    except ValueError:
        v = float("nan")
    if not (v > 0 and v == int(v) and v <= 1e8):
        raise ConfigError("--transport", None, f"{spec!r}: {what} {text!r} is not a positive "
                          f"integer (allowed forms: {TRANSPORT_FORMS})")
    return v


def check_transport_spec(spec: str) -> float | None:
    """Validate a ``--transport`` spelling without opening anything.

    Parameters
    ----------
    spec : str
        ``serial:PATH|URL[@BAUD]``, ``can``, ``can:INTERFACE:CHANNEL[@BITRATE]`` or
        ``inproc``.

    Returns
    -------
    float or None
        The link's bit rate (None: no fixed rate, e.g. a TCP socket or inproc).

    Raises
    ------
    ConfigError
        An unknown form, a bad baud or bit rate, an unknown python-can interface, or a bare
        ``can`` without python-can configuration; the message lists the allowed forms.
    """
    kind, sep, rest = spec.partition(":")
    if kind == "serial" and rest:
        url, _, baud = rest.partition("@")
        if not url:
            raise ConfigError("--transport", None, f"{spec!r}: no port (allowed forms: "
                              f"{TRANSPORT_FORMS})")
        if baud:
            return _rate(spec, baud, "baud")
        return None if url.startswith("socket://") else 921_600.0
    if spec == "can":
        import can

        try:
            cfg = can.util.load_config()
        except (can.CanError, ValueError, NotImplementedError, OSError) as exc:
            raise ConfigError("--transport", None, f"'can' uses python-can's own configuration "
                              f"(~/.canrc, can.ini or $CAN_INTERFACE/$CAN_CHANNEL), which gives "
                              f"none ({exc}); or spell it can:INTERFACE:CHANNEL[@BITRATE]"
                              ) from None
        return float(cfg.get("bitrate") or 1e6)
    if kind == "can" and rest:
        import can

        iface, _, chan = rest.partition(":")
        chan, _, rate = chan.partition("@")
        if not iface or not chan:
            raise ConfigError("--transport", None, f"{spec!r}: CAN needs can:INTERFACE:CHANNEL"
                              f" (allowed forms: {TRANSPORT_FORMS})")
        if iface not in can.VALID_INTERFACES:
            raise ConfigError("--transport", None, f"{spec!r}: unknown python-can interface "
                              f"{iface!r}: e.g. slcan, socketcan, virtual, pcan, kvaser "
                              f"(allowed forms: {TRANSPORT_FORMS})")
        return _rate(spec, rate, "bit rate") if rate else 1e6
    if spec == "inproc":
        return None
    hint = f"; a TCP link is serial:{spec}" if spec.startswith("socket://") else ""
    raise ConfigError("--transport", None, f"unknown transport {spec!r}{hint} (allowed "
                      f"forms: {TRANSPORT_FORMS})")


def _not_logged_remote() -> list[str]:
    from piezoctl.engines.runner import NOT_LOGGED_REMOTE

    return list(NOT_LOGGED_REMOTE)


def cmd_run(args: argparse.Namespace) -> int:
    """Run ``piezoctl run``; returns the exit code (:mod:`piezoctl.exitcodes`).

    The experiment, every file it names, the observer and the transport spelling are
    validated before anything is opened or written.
    """
    from piezoctl_core.protocol import link_capacity

    from piezoctl.exitcodes import EXIT_CONFIG, EXIT_LINK
    from piezoctl.link.bench_check import bench_summary
    from piezoctl.preflight import warn_design_rate
    from piezoctl.setup import resolve

    exp, overrides = cli_lab.load_experiment(args.experiment, args)
    observer = args.observer or exp.observer or "paper_kalman"
    bench_name = args.bench or ("ideal (inproc emulator)" if args.transport == "inproc"
                                else "not named (--bench LABEL)")
    lopts = cli_lab.log_options(args, {"overrides": overrides, "transport": args.transport,
                               "clock": args.clock, "bench": bench_name,
                               "observer_used": observer, "remote": args.remote,
                               "plant_disturbance_x0": bench_summary(
                                   None, args.transport == "inproc")["plant_disturbance_x0"],
                               **({"columns_not_logged": _not_logged_remote()}
                                  if args.remote else {})})
    if args.can_log and not args.transport.startswith("can"):
        raise ConfigError("--can-log", None, f"needs a CAN transport, got {args.transport!r}")
    setup = resolve(exp, overrides, observer=observer, loop=args.loop, front_end=args.front_end)
    warn_design_rate(exp)
    bitrate = check_transport_spec(args.transport)
    bench_opt = getattr(args, "bench", None)
    if args.transport == "inproc" and bench_opt not in (None, "ideal", "realistic") and \
            not (str(bench_opt).endswith(".toml") and Path(bench_opt).is_file()):
        raise ConfigError("--bench", None, f"{bench_opt!r} is not one of ideal, realistic "
                          "or an existing FILE.toml with a [bench] table (the emulated "
                          "devices of an inproc bench)")
    setup.checks = replace(setup.checks, slew_v_per_s=_bench_slew(args))  # --bench is valid
    if args.remote and not args.remote.startswith("firmware:"):
        raise ConfigError("--remote", None, f"{args.remote!r}: expected firmware:SPEC, e.g. "
                          "firmware:socket://127.0.0.1:4321 or firmware:/dev/ttyACM0")
    if args.remote:
        from piezoctl.engines.target_config import refuse_feedforward

        refuse_feedforward(exp, "run --remote")
        if exp.learning is not None:
            raise ConfigError(exp.source, "learning", "run --remote: the remote stepper "
                              "runs the feedback law only; the learning runs in the host "
                              "loop (no --remote) or on the target (piezoctl target run)")
    from piezoctl.engines.learning_host import prepare

    prepare(setup)  # a [learning] table file that does not fit: refused before DIR exists
    kind = args.transport.split(":", 1)[0]
    if args.loop == "c" and (kind != "serial" or args.remote):
        raise ConfigError("--loop", None, "c: the C loop needs a serial:PATH|URL transport "
                          "(serial device, pty or socket://) and no --remote; use --loop "
                          "auto or python")
    lt = args.link_timeout
    if lt is not None and not (lt > 0 and lt <= 60):
        raise ConfigError("--link-timeout", None, f"{lt!r}: must be in (0, 60] seconds")
    if args.clock == "realtime" and kind in ("serial", "can") and bitrate is not None:
        fits, why = link_capacity("serial" if kind == "serial" else "can", bitrate, exp.rate_hz)
        if not fits:
            print(f"piezoctl: error: {exp.rate_hz:g} Hz does not fit on {args.transport}: {why}",
                  file=sys.stderr)
            return EXIT_CONFIG
    # inproc builds its bench from the emulator's own options (piezoctl-emulator's)
    from piezoctl_emulator.options import bench_options_given, make_bench

    given = bench_options_given(args, ("seed", "watchdog_ms"))
    if given and kind != "inproc":
        raise ConfigError(given[0], None, f"{', '.join(given)} apply to --transport inproc "
                          "only (the emulator process takes the same options)")
    inproc_bench = None
    if kind == "inproc":
        try:
            inproc_bench = make_bench(exp, args, args.clock, link_timeout=False)
        except ConfigError:
            raise
        except ValueError as exc:
            text = str(exc)
            opt = next((o for k, o in (("watchdog_ms", "--watchdog-ms"), ("--seed", "--seed"))
                        if text.startswith(k)), "--bench")
            raise ConfigError(opt, None, text.split(": ", 1)[-1] if text.startswith(
                (opt, "watchdog_ms")) else text) from None
    out = Path(args.out) if args.out else Path("runs") / f"{exp.name}_run"

    from piezoctl.engines.runner import run_experiment
    from piezoctl.link.transport import LinkError, open_transport

    def bench():
        return inproc_bench

    # the viewer starts (imports, opens its figure) before the link is opened: a bench
    # that gives up after an idle time never waits for it
    live = cli_lab.live_feed(args, exp, out)
    try:
        transport = open_transport(args.transport, bench_factory=bench)
    except (LinkError, ValueError, OSError) as exc:
        if live is not None:
            live.close()
        print(f"piezoctl: error: {exc}", file=sys.stderr)
        return EXIT_LINK
    from piezoctl.link.bench_check import BenchMismatch, check_bench, query_bench

    try:  # what is at the other end, before anything is written
        lt0 = args.link_timeout or (5.0 if args.clock == "lockstep" else 1.0)
        bench_info = query_bench(transport, max(lt0, 1.0))
        check_bench(bench_info, exp.rate_hz, args.clock, transport.name, exp.name)
    except (BenchMismatch, LinkError) as exc:
        transport.close()
        if live is not None:
            live.close()
        print(f"piezoctl: error: {exc}", file=sys.stderr)
        return getattr(exc, "exit_code", EXIT_LINK)
    remote = None
    if args.remote:
        from piezoctl.engines.remote import open_remote

        try:
            remote = open_remote(args.remote, setup, observer=observer)  # the one asked for
        except (LinkError, ValueError, OSError) as exc:
            transport.close()
            if live is not None:
                live.close()
            print(f"piezoctl: error: {exc}", file=sys.stderr)
            return EXIT_LINK
    setup_logging(out, args.verbose)
    if args.can_log:
        from piezoctl.logs.logfiles import attach_can_log

        attach_can_log(transport, out / args.can_log)
    try:
        res = run_experiment(setup, transport, out, clock=args.clock,
                             progress=not args.quiet and live is None, remote=remote,
                             loop=args.loop, log_options=cli_lab.with_live(lopts, live),
                             read_timeout=args.link_timeout, bench_info=bench_info)
    except ValueError as exc:  # --loop c with a controller that has no C step
        transport.close()
        print(f"piezoctl: error: {exc}", file=sys.stderr)
        return EXIT_CONFIG
    finally:
        if live is not None:
            live.close()
    m = res.metrics
    print(f"{exp.name} via {transport.name} ({args.clock}, {m.get('loop', 'python')} loop): "
          f"{res.steps} samples, exit {res.exit_code}: {res.reason}")
    if args.clock == "realtime" and "scheduling" in m:
        print(f"  scheduling: {m['scheduling']}")
    if "peak_abs_u_V" in m:
        print(f"  peak |u| = {m['peak_abs_u_V']:.3f} V, error rms "
              f"{m['rms_error_m'] * 1e6:.4f} um, final {m['final_error_m'] * 1e9:.3f} nm")
        print(f"  loop {m['loop_rate_hz']:.0f} Hz, latency p50 {m['latency_p50_s'] * 1e6:.0f} us"
              f" p99 {m['latency_p99_s'] * 1e6:.0f} us, deadline misses {m['deadline_misses']},"
              f" frames dropped {m['frames_dropped']}")
    print(f"  missed samples {m['missed_samples']} ({m['missed_fraction']:.2%}, longest gap "
          f"{m['longest_gap_periods']} periods), queue overflows "
          f"{m['measurement_queue_overflow']}, ring overruns {m['ring_overruns']}")
    b = m.get("bench", {})
    if "sample_rate_hz" in b:
        print(f"  bench (read at connect): {b['sample_rate_hz']:g} Hz, {b['clock']}, protocol "
              f"{b['protocol_version']}; plant, disturbance, x0: {b['plant_disturbance_x0']}")
    code = res.exit_code
    figs = res.meta["verdict_figures"]  # judged by the engine, in metrics.json already
    if res.verdict is not None:  # completed: what did the loop do?
        from piezoctl.logs.judge import flags_line

        print(f"  {flags_line(figs)}")
        print(f"  {res.verdict.line()}")
        code = res.verdict.exit_code
    elif figs is not None:  # stopped: the flags say what led there
        from piezoctl.logs.judge import flags_line

        print(f"  {flags_line(figs)} (exit {code} stands: the run stopped)")
    if "learning" in m:  # [learning]: how far it learned, when and why it froze
        from piezoctl.engines.learning_host import summary

        print(f"  {summary(m['learning'])}")
    print(f"  log: {', '.join(str(out / f) for f in cli_lab.log_files(lopts))}\n"
          f"  metrics: {out / 'metrics.json'}\n  plot: {out / 'plot.png'}")
    return code


def _bench_slew(args: argparse.Namespace) -> float:
    """The amplifier's slew rate [V/s] the out of range flag judges the command against:
    the inproc bench's devices (--bench); inf for another transport (its amplifier is not
    known to the host)."""
    if args.transport != "inproc":
        return math.inf
    from piezoctl_emulator.options import device_config

    try:
        return float(device_config(args.bench).amp_slew_v_per_s)
    except ValueError:
        return math.inf


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Register ``run``."""
    u = add_command(subparsers, "run", cmd_run, help=HELP, description=DESCRIPTION)
    u.add_argument("experiment", help="experiment TOML file or preset name")
    u.add_argument("--transport", required=True, metavar="SPEC",
                   help="serial:PATH|URL[@BAUD] | can[:IFACE:CHANNEL[@BITRATE]] | inproc")
    u.add_argument("--clock", choices=["lockstep", "realtime"], default="lockstep",
                   help="lockstep: the bench advances one period per command (deterministic);"
                   " realtime: the bench runs on the wall clock")
    u.add_argument("--loop", choices=["auto", "c", "python"], default="auto",
                   help="auto (default): the C real-time loop on serial/pty/TCP, the Python "
                   "loop on CAN, inproc and with --remote; c: the C loop or an error; python: "
                   "the reference Python loop")
    u.add_argument("--link-timeout", type=float, default=None, metavar="S",
                   help="stop (exit 3) when no measurement arrives for S seconds (default 5 s "
                   "in lockstep, max(10 periods, 20 ms) in real time; sample 0 gets at least "
                   "1 s)")
    u.add_argument("--front-end", choices=["host", "target"], default="host",
                   help="the ranges the out of range flag judges the tip reading and the "
                   "estimated charge and current against: host (default) or target (as "
                   "piezoctl sim --front-end)")
    u.add_argument("--observer", help="observer preset (default: the experiment's, else "
                   "paper_kalman)")
    u.add_argument("--remote", metavar="SPEC",
                   help="run observer + controller on a target instead of the host, e.g. "
                   "firmware:socket://127.0.0.1:4321 (the firmware in QEMU) or "
                   "firmware:/dev/ttyACM0")
    u.add_argument("--out", metavar="DIR", help="output directory (default runs/<name>_run)")
    u.add_argument("--bench", metavar="ideal|realistic|FILE.toml|LABEL",
                   help="inproc: the emulated devices (ideal, default, realistic or a [bench] "
                   "FILE.toml, as piezoctl-emulator --bench); other transports: a label for "
                   "the bench, recorded in the title and log.meta.json")
    from piezoctl_emulator.options import add_bench_arguments

    add_bench_arguments(u, note="; --transport inproc only (as piezoctl-emulator)",
                        bench=False, link_timeout=False)
    u.add_argument("--can-log", metavar="FILE.asc|FILE.blf",
                   help="CAN transports: also write every frame on the bus to DIR/FILE in a "
                   "python-can log format (read back with can.LogReader)")
    add_lab_options(u, "live view of tip, reference and voltage (a window with a display, "
                    "else a status line with loop rate, misses, latest error); the loop never "
                    "waits for it")
    return u
