"""``piezoctl``: the command line, a thin dispatcher over :mod:`piezoctl.commands`.

    piezoctl sim EXPERIMENT.toml [--out DIR]    closed loop against the built-in emulator
    piezoctl run EXPERIMENT --transport SPEC    the host loop over a wire
    piezoctl robust CONTROLLER [--plant P]      stability over the uncertainty box
    piezoctl design --plant paper --poles ...   sliding manifold, bounds, controller TOML
    piezoctl report [--out DIR]                 the paper's case studies, claims table
    piezoctl sweep SWEEP.toml                   Monte Carlo / grid over the plant box (Dask)
    piezoctl identify RUN_DIR --out PLANT.toml  fit eq. (8) to recorded runs
    piezoctl serve EXPERIMENT --transport SPEC  a bench server: browser scope, Python client
    piezoctl serve EXPERIMENT --target PORT     the same, owning the target servo

Each subcommand lives in its own module with an ``add_parser(subparsers)`` hook. Exit
codes: :mod:`piezoctl.exitcodes` (also at the end of every ``--help``).
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from typing import NoReturn

from piezoctl_core.config import ConfigError

from piezoctl import __version__
from piezoctl.commands import MODULES
from piezoctl.commands._common import HelpFormatter
from piezoctl.exitcodes import EXIT_BROKEN_PIPE, EXIT_CONFIG, epilog


class _Parser(argparse.ArgumentParser):
    """Usage errors are one line on stderr and exit 2, like a config error."""

    def error(self, message: str) -> NoReturn:
        self.exit(EXIT_CONFIG, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    """The ``piezoctl`` parser with every subcommand of :data:`piezoctl.commands.MODULES`.

    Returns
    -------
    argparse.ArgumentParser
    """
    p = _Parser(
        prog="piezoctl",
        description="Real-time control of a piezoelectric patch actuator with an RL shunt "
        "(ICSMC + MRC hysteresis estimator in C, called through cffi).",
        epilog=epilog(), formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--version", action="version", version=f"piezoctl {__version__}")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for module in MODULES.values():
        sp = importlib.import_module(module).add_parser(sub)
        if sp.epilog is None:  # every --help ends with the exit-code table
            sp.epilog, sp.formatter_class = epilog(), HelpFormatter
    return p


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``piezoctl``; returns the exit code.

    Parameters
    ----------
    argv : list of str, optional
        Arguments (default ``sys.argv[1:]``).

    Returns
    -------
    int
        See :mod:`piezoctl.exitcodes`.
    """
    from piezoctl import signals

    try:
        with signals.handled():  # SIGTERM / SIGHUP stop as Ctrl-C does (own exit codes)
            return _dispatch(argv)
    except BrokenPipeError:
        # the reader left (``piezoctl --help | head``): no traceback, and no second error
        # when the interpreter flushes stdout at exit
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return EXIT_BROKEN_PIPE
    except KeyboardInterrupt as exc:  # Ctrl-C, SIGTERM, SIGHUP (piezoctl.signals)
        try:
            print(f"piezoctl: {signals.reason(exc)}", file=sys.stderr)
        except OSError:  # the terminal went away with the hang-up
            pass
        return signals.exit_code(exc)


def _dispatch(argv: list[str] | None) -> int:
    try:
        args = build_parser().parse_args(argv)
    except SystemExit as exc:  # --help, --version, usage errors
        sys.stdout.flush()  # a broken pipe surfaces here, not at interpreter exit
        return int(exc.code or 0) if not isinstance(exc.code, str) else EXIT_CONFIG
    try:
        code = args.func(args)
        sys.stdout.flush()
        return code
    except (ConfigError, FileNotFoundError) as exc:
        print(f"piezoctl: error: {' '.join(str(exc).splitlines())}", file=sys.stderr)
        return EXIT_CONFIG


if __name__ == "__main__":
    sys.exit(main())
