"""``piezoctl``: the command line.

    piezoctl sim EXPERIMENT.toml [--out DIR]    closed loop against the built-in emulator
    piezoctl design --plant paper --poles ...   sliding manifold, bounds, controller TOML
    piezoctl robust CONTROLLER [--plant P]      stability over the uncertainty box
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path

from piezoctl_core.config import ConfigError

from piezoctl import __version__


def _setup_logging(out_dir: Path | None, verbose: bool) -> None:
    handlers: list[logging.Handler] = [logging.StreamHandler(sys.stderr)]
    handlers[0].setLevel(logging.DEBUG if verbose else logging.WARNING)
    if out_dir is not None:
        out_dir.mkdir(parents=True, exist_ok=True)
        fh = logging.FileHandler(out_dir / "run.log")  # line-buffered: survives a crash
        fh.setLevel(logging.DEBUG)
        handlers.append(fh)
    logging.basicConfig(level=logging.DEBUG, handlers=handlers,
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s", force=True)


def cmd_sim(args: argparse.Namespace) -> int:
    from piezoctl_core.experiment import Experiment

    from piezoctl.sim import simulate

    exp = Experiment.load(args.experiment)
    if args.precision:
        from dataclasses import replace

        exp = replace(exp, precision=args.precision)
    out = Path(args.out) if args.out else Path("runs") / exp.name
    _setup_logging(out, args.verbose)
    if exp.analysis is not None:  # e.g. [analysis] kind = "bode": no simulation
        from piezoctl.casestudies import run_analysis

        return run_analysis(exp, out)
    res = simulate(exp, out, progress=not args.quiet, engine=args.engine)
    m = res.metrics
    print(f"{exp.name}: {m['n_samples']} steps in {res.wall_time_s:.1f} s wall")
    print(f"  peak |u| = {m['peak_abs_u_V']:.3f} V, max |du| = {m['max_abs_du_V']:.3f} V, "
          f"TV(u) = {m['total_variation_u_V']:.1f} V, at limit {m['time_at_limit_s']:.4f} s")
    print(f"  error: rms {m['rms_error_m'] * 1e6:.4f} um, peak {m['peak_abs_error_m'] * 1e6:.4f} um"
          f", final {m['final_error_m'] * 1e9:.3f} nm")
    print(f"  log:     {out / 'log.csv'}")
    print(f"  metrics: {out / 'metrics.json'}")
    print(f"  plot:    {out / 'plot.png'}")
    if args.json:
        print(json.dumps(m, indent=2))
    return 0


def cmd_robust(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from piezoctl_core.experiment import Experiment, Reference

    from piezoctl.robust import analyse, plot_robust
    from piezoctl.sim import Progress

    out = Path(args.out) if args.out else Path("runs") / f"robust_{Path(args.controller).stem}"
    out.mkdir(parents=True, exist_ok=True)
    _setup_logging(out, False)
    exp = None
    if not args.linear_only:
        exp = replace(Experiment.load("paper_step_disturbance"), name="robust_step",
                      duration=args.duration, disturbance={"kind": "none"},
                      reference=Reference(kind="step", amplitude=1e-5, t0=0.1))
    bar = Progress("robust", 2 ** 8, enabled=not args.quiet)
    res = analyse(args.controller, args.plant, rel=args.rel, experiment=exp,
                  nonlinear=exp is not None, settle_tol=args.settle_tol,
                  progress=lambda done, total: bar.update(done), engine=args.engine)
    table = res.table()
    (out / "corners.txt").write_text(table + "\n")
    plot_robust(res, out / "robust.png")
    print("\n".join(table.splitlines()[:2]))
    for c in res.corners:
        if not c.stable:
            print(f"  unstable: #{c.index} {c.label()} (rho {c.spectral_radius:.6f})")
    print(f"  table: {out / 'corners.txt'}\n  plot:  {out / 'robust.png'}")
    return 1 if res.n_unstable else 0


def cmd_run(args: argparse.Namespace) -> int:
    from piezoctl_core.experiment import Experiment
    from piezoctl_core.protocol import link_capacity

    from piezoctl.runner import EXIT_CONFIG, run_experiment
    from piezoctl.transport import LinkError, open_transport

    exp = Experiment.load(args.experiment)
    observer = args.observer or exp.observer or "paper_kalman"
    out = Path(args.out) if args.out else Path("runs") / f"{exp.name}_run"
    _setup_logging(out, args.verbose)
    kind = args.transport.split(":", 1)[0]
    bitrate = _spec_bitrate(args.transport)
    if args.clock == "realtime" and kind in ("serial", "can") and bitrate is not None:
        fits, why = link_capacity("serial" if kind == "serial" else "can", bitrate, exp.rate_hz)
        if not fits:
            print(f"piezoctl: error: {exp.rate_hz:g} Hz does not fit on {args.transport}: {why}",
                  file=sys.stderr)
            return EXIT_CONFIG

    def bench():
        from piezoctl_emulator.bench import EmulatedBench
        from piezoctl_emulator.devices import DeviceConfig

        return EmulatedBench(exp, DeviceConfig.ideal(), clock=args.clock)

    try:
        transport = open_transport(args.transport, bench_factory=bench)
    except (LinkError, ValueError) as exc:
        print(f"piezoctl: error: {exc}", file=sys.stderr)
        return 3
    remote = None
    if args.remote:
        from piezoctl.remote import open_remote

        try:
            remote = open_remote(args.remote, exp)
        except (LinkError, ValueError) as exc:
            transport.close()
            print(f"piezoctl: error: {exc}", file=sys.stderr)
            return 3
    res = run_experiment(exp, transport, out, observer=observer, clock=args.clock,
                         progress=not args.quiet, remote=remote)
    m = res.metrics
    print(f"{exp.name} via {transport.name} ({args.clock}): {res.steps} samples, "
          f"exit {res.exit_code}: {res.reason}")
    if "peak_abs_u_V" in m:
        print(f"  peak |u| = {m['peak_abs_u_V']:.3f} V, error rms "
              f"{m['rms_error_m'] * 1e6:.4f} um, final {m['final_error_m'] * 1e9:.3f} nm")
        print(f"  loop {m['loop_rate_hz']:.0f} Hz, latency p50 {m['latency_p50_s'] * 1e6:.0f} us"
              f" p99 {m['latency_p99_s'] * 1e6:.0f} us, deadline misses {m['deadline_misses']},"
              f" frames dropped {m['frames_dropped']}")
    print(f"  log: {out / 'log.csv'}\n  metrics: {out / 'metrics.json'}")
    return res.exit_code


def _spec_bitrate(spec: str) -> float | None:
    kind, _, rest = spec.partition(":")
    if kind == "serial":
        url, _, baud = rest.partition("@")
        return None if url.startswith("socket://") and not baud else float(baud or 921600)
    if kind == "can":
        _, _, rate = rest.rpartition("@")
        return float(rate) if "@" in rest else 1e6
    return None


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="piezoctl",
        description="Real-time control of a piezoelectric patch actuator with an RL shunt "
        "(ICSMC + MRC hysteresis estimator in C, called through cffi).",
    )
    p.add_argument("--version", action="version", version=f"piezoctl {__version__}")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    s = sub.add_parser(
        "sim",
        help="run an experiment in process against the built-in emulator",
        description="Run EXPERIMENT (a TOML file, or the name of one in config/experiments) "
        "with the C controller in the loop and the emulated plant (full state feedback). "
        "Writes log.csv (t,r,y,u,... in SI units), metrics.json and plot.png to DIR.",
    )
    s.add_argument("experiment", help="experiment TOML file or preset name, e.g. "
                   "config/experiments/paper_step_disturbance.toml")
    s.add_argument("--out", metavar="DIR", help="output directory (default runs/<name>)")
    s.add_argument("--precision", choices=["f64", "f32"],
                   help="controller build: double (host default) or float (as on the MCU)")
    s.add_argument("--quiet", action="store_true", help="no progress line")
    s.add_argument("--engine", choices=["c", "python"], default="c",
                   help="c: the whole loop in C (default); python: the Python reference loop")
    s.add_argument("--json", action="store_true", help="also print metrics as JSON")
    s.add_argument("-v", "--verbose", action="store_true", help="debug log on stderr")
    s.set_defaults(func=cmd_sim)

    u = sub.add_parser(
        "run",
        help="run an experiment through a transport (bench, emulator process or inproc)",
        description="The host loop: read a measurement (tip, charge, current), estimate the "
        "state with the C observer, step the C controller, send the command, at the "
        "experiment's rate. Transports: serial:PATH|URL[@BAUD] (a /dev/tty*, a pty path or "
        "socket://127.0.0.1:PORT), can:INTERFACE:CHANNEL[@BITRATE] (python-can, e.g. "
        "can:slcan:/dev/pts/7; plain 'can' uses python-can's own configuration), "
        "inproc (the emulated bench in this process). On Ctrl-C, a "
        "link error, a sensor fault or a fault frame the output is ramped to 0 V and the "
        "exit code says why: 3 link, 4 sensor, 5 device/controller fault, 130 Ctrl-C. "
        "A rate the link cannot carry in real time is refused (exit 2).",
    )
    u.add_argument("experiment", help="experiment TOML file or preset name")
    u.add_argument("--transport", required=True, metavar="SPEC",
                   help="serial:PATH|URL[@BAUD] | can[:IFACE:CHANNEL[@BITRATE]] | inproc")
    u.add_argument("--clock", choices=["lockstep", "realtime"], default="lockstep",
                   help="lockstep: the bench advances one period per command (deterministic);"
                   " realtime: the bench runs on the wall clock")
    u.add_argument("--observer", help="observer preset (default: the experiment's, else "
                   "paper_kalman)")
    u.add_argument("--remote", metavar="SPEC",
                   help="run observer + controller on a target instead of the host, e.g. "
                   "firmware:socket://127.0.0.1:4321 (the firmware in QEMU) or "
                   "firmware:/dev/ttyACM0")
    u.add_argument("--out", metavar="DIR", help="output directory (default runs/<name>_run)")
    u.add_argument("--quiet", action="store_true", help="no progress line")
    u.add_argument("-v", "--verbose", action="store_true")
    u.set_defaults(func=cmd_run)

    r = sub.add_parser(
        "robust",
        help="stability at every corner of the parameter uncertainty box",
        description="Closed-loop stability of CONTROLLER at all 2^8 corners of the box "
        "(m, g, k, k1, L, R, k2, k3 each at 1 +- REL): eigenvalues of the linearized "
        "discrete loop (the C controller's own Jacobian) and a nonlinear 10 um step run per "
        "corner. Writes corners.txt and robust.png; exits 1 if any corner is unstable.",
    )
    r.add_argument("controller", help="controller preset name or TOML file")
    r.add_argument("--plant", default="paper", help="plant preset (default paper)")
    r.add_argument("--rel", type=float, default=0.10, help="relative box size (default 0.10)")
    r.add_argument("--duration", type=float, default=2.0,
                   help="nonlinear run length in s (default 2.0)")
    r.add_argument("--settle-tol", type=float, default=0.02,
                   help="max |error| over the last 10%% of a run, as a fraction of the step")
    r.add_argument("--linear-only", action="store_true", help="skip the nonlinear runs")
    r.add_argument("--engine", choices=["c", "python"], default="c",
                   help="nonlinear runs: c (default) or the Python reference loop")
    r.add_argument("--out", metavar="DIR", help="output directory (default runs/robust_<name>)")
    r.add_argument("--quiet", action="store_true", help="no progress line")
    r.set_defaults(func=cmd_robust)

    from piezoctl import design_cli

    design_cli.add_parser(sub)
    from piezoctl import report_cli

    report_cli.add_parser(sub)
    from piezoctl import sweep_cli

    sweep_cli.add_parser(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (ConfigError, FileNotFoundError) as exc:
        print(f"piezoctl: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("piezoctl: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
