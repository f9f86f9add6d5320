"""``piezoctl report [--out DIR] [--only NAME...]``: the paper's case studies, claims table.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from piezoctl.commands._common import add_command

#: The line of ``piezoctl --help`` and the text of ``piezoctl report --help``.
HELP = "run the paper's case studies and write report.md with a claims table"
DESCRIPTION = (
    "Run every case study of piezoctl.analysis.casestudies (Figs. 5, 7-15, the "
    "hysteresis-compensation and robustness claims) in process, draw one PNG per case "
    "and write DIR/report.md: each claim quoted from the paper, the measured values, a "
    "verdict (reproduced / not reproduced / reproduced only under stated conditions) "
    "and why. Also DIR/claims.json. Names for --only: see piezoctl.analysis.casestudies.CASES "
    "(an unknown name lists them). With --bench B --observer O (e.g. --bench realistic "
    "--observer paper_kalman), every case study also runs through the chain (O estimating "
    "the state from B's sensors, the plant behind B's amplifier, the C loop) and its "
    "claims are evaluated on those runs too: report.md and claims.json give both verdicts "
    "side by side (full state on the ideal bench, then through the chain), each run's own "
    "verdict with the noisy / out of range flags, and a generated explanation of every "
    "verdict that changes."
)


def cmd_report(args: argparse.Namespace) -> int:
    """Run ``piezoctl report``; returns the exit status."""
    from piezoctl.analysis.casestudies import CASES
    from piezoctl.analysis.report import run_report
    from piezoctl.engines.sim import set_default_engine

    set_default_engine(args.engine)
    names = [c.name for c in CASES]
    unknown = [n for n in (args.only or []) if n not in names]
    if unknown:
        print(f"piezoctl report: error: unknown case study {', '.join(unknown)} "
              f"(have: {', '.join(names)})", file=sys.stderr)
        return 2
    from piezoctl.cli_lab import setup_logging

    chain = None
    if args.bench is not None or args.observer is not None:
        from piezoctl_core.config import ConfigError

        from piezoctl.analysis.report import ChainSpec
        from piezoctl.observer import ObserverConfig

        try:
            chain = ChainSpec.make(args.bench or "realistic", args.observer or "paper_kalman",
                                   args.seed)
        except ValueError as exc:
            raise ConfigError("--bench", None, str(exc).removeprefix("--bench: ")) from None
        ObserverConfig.from_toml(chain.observer)  # an unknown observer: one line, exit 2
    setup_logging(Path(args.out), args.verbose)
    path, outcomes = run_report(args.out, args.only, progress=not args.quiet, chain=chain)
    for o in outcomes:
        for k, cl in enumerate(o.claims):
            through = ""
            if o.chain is not None:
                ch = o.chain.claims[k] if o.chain.claims else None
                through = f" -> {ch.verdict if ch else 'not run'} (chain)"
            print(f"{cl.figure:<18s} {cl.verdict:<40s} {o.case.name}{through}")
    print(f"report: {path}")
    return 0


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Register the ``report`` subcommand (imports nothing heavy: the case list is loaded
    when the command runs)."""
    p = add_command(subparsers, "report", cmd_report, help=HELP, description=DESCRIPTION)
    p.add_argument("--out", metavar="DIR", default="runs/report",
                   help="output directory (default runs/report)")
    p.add_argument("--only", nargs="+", metavar="NAME", help="run only these case studies")
    p.add_argument("--bench", metavar="ideal|realistic|FILE.toml", default=None,
                   help="also run every case study through the chain: the observer reading "
                   "these emulated devices' sensors, the plant behind their amplifier "
                   "(default with --observer: realistic); report.md and claims.json give "
                   "both verdicts side by side and explain each that changes")
    p.add_argument("--observer", default=None,
                   help="the chain's observer (default with --bench: paper_kalman)")
    p.add_argument("--seed", type=int, default=None,
                   help="with --bench: the devices' noise seed (default: the bench's, 0)")
    from piezoctl.cli_lab import add_output_options

    add_output_options(p)
    p.add_argument("--engine", choices=["c", "python"], default="c",
                   help="simulations: c (default, the whole loop in C) or the Python reference")
    return p
