"""``piezoctl``: the command line.

    piezoctl sim EXPERIMENT.toml [--out DIR]    closed loop against the built-in emulator
    piezoctl design --plant paper --poles ...   sliding manifold, bounds, controller TOML
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path

from piezoctl import __version__
from piezoctl.config import ConfigError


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
    from piezoctl.experiment import Experiment
    from piezoctl.sim import simulate

    exp = Experiment.load(args.experiment)
    if args.precision:
        from dataclasses import replace

        exp = replace(exp, precision=args.precision)
    out = Path(args.out) if args.out else Path("runs") / exp.name
    _setup_logging(out, args.verbose)
    res = simulate(exp, out, progress=not args.quiet)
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
    s.add_argument("--json", action="store_true", help="also print metrics as JSON")
    s.add_argument("-v", "--verbose", action="store_true", help="debug log on stderr")
    s.set_defaults(func=cmd_sim)

    from piezoctl import design_cli

    design_cli.add_parser(sub)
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
