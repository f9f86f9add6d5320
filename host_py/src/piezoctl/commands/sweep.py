"""``piezoctl sweep SWEEP.toml --out DIR [--n N] [--scheduler ADDRESS] [--workers K]``."""

from __future__ import annotations

import argparse
import sys

from piezoctl.commands._common import add_command

#: The line of ``piezoctl --help`` and the text of ``piezoctl sweep --help``.
HELP = "Monte Carlo / grid sweep over plant parameters on Dask"
DESCRIPTION = (
    "Run every point of SWEEP (a TOML file or a name in config/sweeps): the "
    "nonlinear closed loop of its experiment in C and the linearised stability check. "
    "Writes DIR/results.parquet (one row per point, units in the schema metadata), "
    "DIR/summary.json (n, fraction_unstable with a 95 %% interval, "
    "fraction_not_settled, the worst points) and histograms.png / unstable.png. "
    "Resumable: a rerun into the same DIR skips the points already done. Runs on a "
    "Dask LocalCluster (one worker process per core) unless --scheduler names a "
    "cluster."
)


def cmd_sweep(args: argparse.Namespace) -> int:
    """Run ``piezoctl sweep``; returns the exit status."""
    from pathlib import Path

    from piezoctl_core.config import ConfigError

    from piezoctl.analysis.sweep import MAX_POINTS, load_sweep, run_sweep
    from piezoctl.preflight import check_experiment

    try:
        if args.n is not None and not 1 <= args.n <= MAX_POINTS:
            raise ConfigError("--n", None, f"must be in 1..{MAX_POINTS:g}, got {args.n}")
        from piezoctl_core.overrides import parse_overrides

        spec = load_sweep(args.sweep, parse_overrides(args.overrides)).with_n(args.n)
        check_experiment(spec.experiment)  # every file it names, before DIR is created
    except (ConfigError, FileNotFoundError) as exc:
        print(f"piezoctl: error: {exc}", file=sys.stderr)
        return 2
    if args.workers is not None and args.workers < 0:
        print("piezoctl: error: --workers: must be >= 0", file=sys.stderr)
        return 2
    out = Path(args.out) if args.out else Path("runs") / f"sweep_{spec.name}"

    def say(msg: str) -> None:
        print(msg, file=sys.stderr, flush=True)

    try:
        res = run_sweep(spec, out, scheduler=args.scheduler, workers=args.workers,
                        progress=not args.quiet, log=say)
    except OSError as exc:  # e.g. no scheduler at the address
        print(f"piezoctl: error: sweep: {exc}", file=sys.stderr)
        return 3
    if args.overrides:
        from piezoctl.cli_lab import record_overrides

        record_overrides(out / "summary.json", parse_overrides(args.overrides))
    s = res.summary
    lo, hi = s["fraction_unstable_ci95"]
    print(f"{spec.name}: {s['n']} points ({res.computed} computed, {res.skipped} already done) "
          f"in {s['wall_time_s']:.1f} s")
    print(f"  unstable {s['counts']['unstable']} ({s['fraction_unstable']:.2%}, 95 % CI "
          f"{lo:.2%}..{hi:.2%}), not settled {s['counts']['not_settled']}, "
          f"invalid {s['counts']['invalid']}")
    print(f"  results: {out / 'results.parquet'}\n  summary: {out / 'summary.json'}\n"
          f"  plots:   {out / 'histograms.png'}, {out / 'unstable.png'}")
    return 0


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Register the ``sweep`` subcommand."""
    p = add_command(subparsers, "sweep", cmd_sweep, help=HELP, description=DESCRIPTION)
    p.add_argument("sweep", help="sweep TOML file or preset name, e.g. paper_box_montecarlo")
    p.add_argument("--out", metavar="DIR", help="output directory (default runs/sweep_<name>)")
    p.add_argument("--n", type=int, metavar="N", help="random draws (default: the file's n)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="an existing Dask scheduler, e.g. tcp://10.0.0.5:8786")
    p.add_argument("--workers", type=int, metavar="K",
                   help="LocalCluster worker processes (default one per core; 0: in this "
                   "process, without Dask)")
    p.add_argument("--set", dest="overrides", action="append", default=[],
                   metavar="SECTION.KEY=VALUE",
                   help="override a field of the sweep file, e.g. --set sweep.duration=1.0 "
                   "(repeatable; validated like the file)")
    from piezoctl.cli_lab import add_output_options

    add_output_options(p)
    return p
