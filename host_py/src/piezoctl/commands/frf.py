"""``piezoctl frf EXPERIMENT --out DIR``: the beam's frequency response, measured."""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any

from piezoctl_core.config import ConfigError

from piezoctl import cli_lab
from piezoctl.commands._common import add_command

#: The line of ``piezoctl --help`` and the text of ``piezoctl frf --help``.
HELP = "measure the frequency response tip/command and charge/command of the beam"
DESCRIPTION = (
    "Run EXPERIMENT, whose controller is an open-loop periodic voltage drive (a Schroeder "
    "multisine, or a repeated chirp: controller.drive.kind), through a path, and estimate "
    "from its log the frequency responses tip/command [m/V] and charge/command [C/V] at "
    "the excited lines: the first --settle seconds (whole periods) are dropped, each "
    "following period is one segment of a Welch average (scipy.signal csd, welch, "
    "coherence; rectangular window, no leakage on a periodic excitation), H1 = S_uy/S_uu. "
    "Paths: sim (default: the C batch loop, full state), run --transport inproc|serial:...|"
    "can:... with --clock lockstep|realtime (the tip is the bench's reading, the charge "
    "the observer's estimate), --bench ideal|realistic|FILE.toml alone = run "
    "--transport inproc --bench (lockstep), and --target SPEC: the firmware servo plays "
    "the drive open loop (SERVO_DRIVE 1) from its wave generator and records every "
    "sample (the charge is the measured one). --set experiment.plant=P measures another "
    "plant. Writes DIR/frf.csv (f_hz, mag_m_per_v, phase_deg, coherence, q_mag_c_per_v, "
    "q_phase_deg, q_coherence: the excited band only), DIR/frf.png (Bode magnitude and "
    "phase with coherence, the linear model overlaid), DIR/frf.json (errors against the "
    "model where coherence >= --min-coherence, the modes located, bench time) beside the "
    "run's own log.csv, metrics.json and plot.png. The model is the named plant's linear "
    "part with every bending mode, sampled as the path samples it (zero-order hold, "
    "command delay, the bench's amplifier). The exit code is the run's (0 when it ran "
    "through)."
)


def _run_argv(args: argparse.Namespace, out: Path) -> tuple[str, list[str]]:
    """The path (``sim`` / ``run``) and its command line."""
    common = [args.experiment, "--out", str(out)]
    for ov in args.overrides:
        common += ["--set", ov]
    if args.rate is not None:
        common += ["--rate", repr(args.rate)]
    if args.duration is not None:
        common += ["--duration", repr(args.duration)]
    if args.quiet:
        common.append("-q")
    if args.verbose:
        common.append("-v")
    if args.transport is None and args.bench is None:
        if args.clock != "lockstep":
            raise ConfigError("--clock", None, "realtime needs a run path (--transport or "
                              "--bench); sim has no wall clock")
        return "sim", ["sim", *common]
    argv = ["run", *common, "--transport", args.transport or "inproc", "--clock", args.clock]
    if args.bench is not None:
        argv += ["--bench", args.bench]
    if args.seed is not None:
        argv += ["--seed", str(args.seed)]
    if args.observer is not None:
        argv += ["--observer", args.observer]
    return "run", argv


def _run_target(args: argparse.Namespace, exp: Any, drive: Any, out: Path) -> int:
    """``--target SPEC``: the drive played open loop by the firmware servo
    (:mod:`piezoctl.engines.target_frf`); the run's exit code (a fault: its code, the
    records up to it written)."""
    import sys

    from piezoctl.engines.remote import RemoteError
    from piezoctl.engines.target_faults import TargetError
    from piezoctl.engines.target_frf import drive_wave, run_frf_on_target
    from piezoctl.engines.target_link import open_target
    from piezoctl.exitcodes import EXIT_DEVICE, EXIT_LINK
    from piezoctl.link.transport import LinkError

    try:
        drive_wave(drive, exp.rate_hz)  # what the target cannot play: exit 2, no port
    except ValueError as e:
        raise ConfigError(exp.source or args.experiment, "controller.drive", str(e)) from None
    try:
        tg = open_target(args.target, timeout=args.timeout,
                         connect_timeout=args.connect_timeout)
    except (LinkError, OSError, ValueError) as e:
        print(f"piezoctl: error: --target {args.target}: {e}", file=sys.stderr)
        return EXIT_LINK
    try:
        res = run_frf_on_target(exp, drive, tg, out, observer=args.observer or exp.observer
                                or "paper_kalman", progress=not args.quiet)
    except (TargetError, RemoteError) as e:
        print(f"piezoctl: error: {e}", file=sys.stderr)
        return EXIT_DEVICE
    except LinkError as e:
        print(f"piezoctl: error: {e}", file=sys.stderr)
        return EXIT_LINK
    finally:
        tg.close()
    m = res["metrics"]
    print(f"frf {exp.name} on the target {args.target}: {m['records']} samples played open "
          f"loop (SERVO_DRIVE 1), recorder gap-free, dropped {m['recorder_dropped']}, wall "
          f"{m['wall_s']:.1f} s")
    if res["exit_code"]:
        print(f"piezoctl: error: {res['reason']}", file=sys.stderr)
    return int(res["exit_code"])


def cmd_frf(args: argparse.Namespace) -> int:
    """Run ``piezoctl frf``; returns the exit code (:mod:`piezoctl.exitcodes`).

    The experiment and its drive are validated before the run.
    """
    from piezoctl_emulator.options import device_config
    from piezoctl_emulator.presets import load_plant

    from piezoctl.analysis import frf
    from piezoctl.cli import build_parser
    from piezoctl.engines.sim import build_controller
    from piezoctl.exitcodes import EXIT_CONFIG
    from piezoctl.logs.frf_csv import write_frf_csv
    from piezoctl.logs.recorder import read_log

    exp, _ = cli_lab.load_experiment(args.experiment, args)
    drive = getattr(build_controller(exp).params, "drive", None)
    if drive is None:
        raise ConfigError(exp.source or args.experiment, "experiment.controller",
                          f"{exp.controller!r} is not an open-loop drive: frf needs a "
                          "controller with kind = \"open_loop\" and a [controller.drive]")
    try:
        exc = frf.excitation_of(drive)
    except ValueError as e:
        raise ConfigError(exp.source or args.experiment, "controller.drive.kind", str(e)) from None
    if not (math.isfinite(args.settle) and args.settle >= 0.0):
        raise ConfigError("--settle", None, f"must be a number of seconds >= 0, got {args.settle}")
    settle_periods = math.ceil(args.settle / exc.period_s - 1e-9)
    if not 0.0 < args.min_coherence <= 1.0:
        raise ConfigError("--min-coherence", None, f"must be in (0, 1], got {args.min_coherence}")
    periods = int(round(exp.duration / exc.period_s, 9))
    if periods - settle_periods < 2:
        raise ConfigError(exp.source or args.experiment, "experiment.duration",
                          f"{exp.duration:g} s holds {periods} periods of {exc.period_s:g} s: "
                          f"frf needs {settle_periods} to settle (--settle {args.settle:g}) "
                          "and at least 2 to average")
    try:
        devices = device_config(args.bench, args.seed) if args.bench is not None else None
    except ValueError as e:
        raise ConfigError("--bench", None, str(e).removeprefix("--bench: ")) from None
    params, hyst = load_plant(exp.plant)
    out = Path(args.out) if args.out else Path("runs") / f"{exp.name}_frf"
    if args.target is not None:
        for opt, given in (("--transport", args.transport), ("--log", args.log),
                           ("--clock", args.clock != "lockstep")):
            if given:
                raise ConfigError(opt, None, "not with --target (the target's front end "
                                  "paces its own loop)")
        path = "target"
        code = _run_target(args, exp, drive, out)
        log_csv = out / "log.csv"
    elif args.log is not None:  # a log recorded before: no run
        log_csv = Path(args.log)
        if not log_csv.is_file():
            raise ConfigError("--log", None, f"{args.log}: no such file")
        path, code = "log", 0
        out.mkdir(parents=True, exist_ok=True)
    else:
        path, argv = _run_argv(args, out)
        sub = build_parser().parse_args(argv)
        code = sub.func(sub)
        log_csv = out / "log.csv"
    if not log_csv.is_file():
        return code if code else EXIT_CONFIG
    log = read_log(log_csv)
    if log["u"].size < exp.n_steps:
        print(f"frf {exp.name}: the run stopped at sample {log['u'].size} of {exp.n_steps}: "
              "no frequency response")
        return code
    res = frf.estimate(log["u"], log["y"], log["Q"], exp.Ts, exc, settle_periods)
    delay = int(exp.command_delay) + (1 if args.clock == "realtime" else 0)
    amp = {} if devices is None else {"amp_gain": devices.amp_gain,
                                      "amp_bandwidth_hz": devices.amp_bandwidth_hz}

    def model(f: Any) -> tuple[Any, Any]:
        return frf.model_response(params, hyst, f, exp.Ts, delay=delay, **amp)

    m_tip, m_q = model(res.f_hz)
    write_frf_csv(out / "frf.csv", res)
    modes = frf.locate_modes(res, lambda f: model(f)[0])
    cmp = frf.compare(res, m_tip, m_q, args.min_coherence)
    summary = {
        "experiment": exp.name, "plant": exp.plant, "path": path,
        "transport": args.target or args.transport or ("inproc" if path == "run" else None),
        "log": str(log_csv),
        "clock": args.clock, "bench": args.bench or "ideal",
        "excitation": exc.kind, "band_hz": [exc.f_lo_hz, exc.f_hi_hz],
        "lines": int(exc.lines.size), "period_s": exc.period_s,
        "settle_periods": res.settle_periods, "averages": res.n_averages,
        "bench_time_s": exp.duration, "rate_hz": exp.rate_hz, "command_delay": delay,
        "model": {
            "modes": params.n_modes, "hysteresis_slope_in_k2": hyst is not None,
            **amp},
        "vs_model": cmp, "modes": modes, "run_exit_code": code,
    }
    (out / "frf.json").write_text(json.dumps(summary, indent=2) + "\n")
    frf.plot_frf(out / "frf.png", res, m_tip, m_q,
                 f"{exp.name} on {exp.plant} ({path}"
                 + (f" {args.target}" if args.target else "")
                 + (f", bench {args.bench}" if args.bench else "") + ")", modes)
    _print(exp, exc, res, cmp, modes, out)
    return code


def _print(exp: Any, exc: Any, res: Any, cmp: dict[str, Any], modes: list[dict[str, float]],
           out: Path) -> None:
    print(f"frf {exp.name}: {exc.f_lo_hz:g}-{exc.f_hi_hz:g} Hz, {exc.lines.size} lines "
          f"({exc.kind}), {res.n_averages} periods of {exc.period_s:g} s averaged after "
          f"{res.settle_periods} to settle: bench time {exp.duration:g} s")
    for name in ("tip", "charge"):
        c = cmp[name]
        if c["lines"]:
            print(f"  {name} vs linear model (coherence >= {cmp['min_coherence']:g} on "
                  f"{c['lines']} of {c['lines_total']} lines, {c['band_hz'][0]:g}-"
                  f"{c['band_hz'][1]:g} Hz): max {c['max_mag_err_db']:.3g} dB, "
                  f"{c['max_phase_err_deg']:.3g} deg")
        else:
            print(f"  {name}: no line reaches coherence {cmp['min_coherence']:g}")
    for md in modes:
        if math.isfinite(md["f_measured_hz"]):
            print(f"  mode at {md['f_measured_hz']:.3f} Hz (model {md['f_model_hz']:.3f} Hz, "
                  f"{md['error_rel'] * 100:+.3f} %)")
        else:
            print(f"  mode at {md['f_model_hz']:.3f} Hz (model) not found in the measurement")
    print(f"  frf:     {out / 'frf.csv'}, {out / 'frf.png'}, {out / 'frf.json'}")


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Register ``frf``."""
    p = add_command(subparsers, "frf", cmd_frf, help=HELP, description=DESCRIPTION)
    p.add_argument("experiment", help="experiment TOML file or preset name with an open-loop "
                   "multisine or chirp drive, e.g. frf_paper")
    p.add_argument("--out", metavar="DIR", help="output directory (default runs/<name>_frf)")
    p.add_argument("--settle", type=float, default=6.0, metavar="S",
                   help="seconds dropped before averaging, rounded up to whole periods "
                   "(default 6: the Table 2 beam's modes decay at 1.09 1/s, so 0.15 %% of "
                   "the start transient is left)")
    p.add_argument("--log", metavar="FILE", help="analyse this log.csv of an excitation run "
                   "made before (e.g. by piezoctl target run) instead of running; the model "
                   "is then the ideal bench's unless --bench names the devices")
    p.add_argument("--min-coherence", type=float, default=0.99, metavar="C",
                   help="the coherence a line needs to be compared with the model (default "
                   "0.99)")
    p.add_argument("--transport", metavar="SPEC", help="measure through piezoctl run over "
                   "this transport (inproc, serial:PATH|URL[@BAUD], can:IFACE:CHANNEL); "
                   "default: sim")
    p.add_argument("--target", metavar="SPEC", help="measure on the firmware servo at this "
                   "port (as target run --port: /dev/ttyACM0[@BAUD], /dev/pts/N, "
                   "socket://127.0.0.1:PORT of make qemu-servo): the drive is played open "
                   "loop (SERVO_DRIVE 1) by its wave generator (a multisine from the wave "
                   "table, a linear chirp generated) and every sample recorded; the charge "
                   "is the measured one; the model is the ideal bench's unless --bench names "
                   "the devices")
    p.add_argument("--timeout", type=float, default=2.0, help="--target: seconds per answer")
    p.add_argument("--connect-timeout", type=float, default=10.0, metavar="S",
                   help="--target: keep retrying to open the port this long (default 10)")
    p.add_argument("--clock", choices=["lockstep", "realtime"], default="lockstep",
                   help="run's clock (default lockstep; realtime: the model has one more "
                   "period of command delay)")
    p.add_argument("--bench", metavar="ideal|realistic|FILE.toml",
                   help="the inproc bench's devices (as run --bench); alone it means "
                   "--transport inproc; the model includes its amplifier (gain, bandwidth)")
    p.add_argument("--seed", type=int, default=None, help="the inproc bench's noise seed")
    p.add_argument("--observer", help="run: observer preset (default the experiment's, else "
                   "paper_kalman)")
    cli_lab.add_experiment_options(p)
    cli_lab.add_output_options(p)
    return p
