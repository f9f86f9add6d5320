"""What the subcommands share: logging into the output folder, the help layout."""

from __future__ import annotations

import argparse
from collections.abc import Callable
from pathlib import Path
from typing import Any

from piezoctl.exitcodes import epilog


def setup_logging(out_dir: Path | None, verbose: bool) -> None:
    """Log to stderr (warnings, or debug with ``verbose``) and to ``out_dir/run.log``.

    Call it only once every input is validated: it creates ``out_dir``.

    Parameters
    ----------
    out_dir : Path or None
        Output folder; None logs to stderr only.
    verbose : bool
    """
    from piezoctl.cli_lab import setup_logging as _setup  # no third-party debug noise

    _setup(out_dir, verbose)


class HelpFormatter(argparse.HelpFormatter):
    """Wraps the description as usual, keeps the exit-code table's lines."""

    def _fill_text(self, text: str, width: int, indent: str) -> str:
        if text.startswith("exit codes:"):
            return "\n".join(indent + line for line in text.splitlines())
        return super()._fill_text(text, width, indent)


def add_command(subparsers: argparse._SubParsersAction, name: str,
                func: Callable[[argparse.Namespace], int], **kwargs: Any) -> argparse.ArgumentParser:
    """A subparser for ``name`` that runs ``func`` and whose ``--help`` ends with the
    exit-code table.

    Parameters
    ----------
    subparsers : argparse._SubParsersAction
    name : str
        The subcommand.
    func : callable
        ``func(args) -> exit code``, stored as the ``func`` default.
    **kwargs
        ``help`` (its line in ``piezoctl --help``), ``description`` (of
        ``piezoctl NAME --help``), ... as for ``add_parser``.

    Returns
    -------
    argparse.ArgumentParser
    """
    p = subparsers.add_parser(name, epilog=epilog(), formatter_class=HelpFormatter, **kwargs)
    p.set_defaults(func=func)
    return p


def add_lab_options(p: argparse.ArgumentParser, live_help: str) -> None:
    """The options of the commands that run an experiment and record it (sim, run, target).

    ``--live`` (help ``live_help``), then the experiment, log and output groups of
    :mod:`piezoctl.cli_lab`.

    Parameters
    ----------
    p : argparse.ArgumentParser
    live_help : str
        What ``--live`` shows for this command.
    """
    from piezoctl import cli_lab

    p.add_argument("--live", nargs="?", const="auto", metavar="window|status|FILE.png",
                   help=live_help)
    cli_lab.add_experiment_options(p)
    cli_lab.add_log_options(p)
    cli_lab.add_output_options(p)
