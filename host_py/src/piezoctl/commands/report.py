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
    "Run every case study of piezoctl.casestudies (Figs. 5, 7-15, the "
    "hysteresis-compensation and robustness claims) in process, draw one PNG per case "
    "and write DIR/report.md: each claim quoted from the paper, the measured values, a "
    "verdict (reproduced / not reproduced / reproduced only under stated conditions) "
    "and why. Also DIR/claims.json. Names for --only: see piezoctl.casestudies.CASES "
    "(an unknown name lists them)."
)


def cmd_report(args: argparse.Namespace) -> int:
    """Run ``piezoctl report``; returns the exit status."""
    from piezoctl.casestudies import CASES
    from piezoctl.report import run_report
    from piezoctl.sim import set_default_engine

    set_default_engine(args.engine)
    names = [c.name for c in CASES]
    unknown = [n for n in (args.only or []) if n not in names]
    if unknown:
        print(f"piezoctl report: error: unknown case study {', '.join(unknown)} "
              f"(have: {', '.join(names)})", file=sys.stderr)
        return 2
    from piezoctl.cli_lab import setup_logging

    setup_logging(Path(args.out), args.verbose)
    path, outcomes = run_report(args.out, args.only, progress=not args.quiet)
    for o in outcomes:
        for cl in o.claims:
            print(f"{cl.figure:<18s} {cl.verdict:<40s} {o.case.name}")
    print(f"report: {path}")
    return 0


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Register the ``report`` subcommand (imports nothing heavy: the case list is loaded
    when the command runs)."""
    p = add_command(subparsers, "report", cmd_report, help=HELP, description=DESCRIPTION)
    p.add_argument("--out", metavar="DIR", default="runs/report",
                   help="output directory (default runs/report)")
    p.add_argument("--only", nargs="+", metavar="NAME", help="run only these case studies")
    from piezoctl.cli_lab import add_output_options

    add_output_options(p)
    p.add_argument("--engine", choices=["c", "python"], default="c",
                   help="simulations: c (default, the whole loop in C) or the Python reference")
    return p
