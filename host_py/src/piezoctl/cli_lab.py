"""Command-line pieces every experiment command shares: ``--set`` / ``--rate`` /
``--duration`` (overrides validated like the file), the log options (``--format``,
``--channels``, ``--decimate``), ``--quiet`` / ``-v`` and clean log files.

Each subcommand calls :func:`add_experiment_options` / :func:`add_log_options` /
:func:`add_output_options` on its parser and :func:`load_experiment` /
:func:`log_options` / :func:`setup_logging` when it runs.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path
from typing import Any

from piezoctl_core.config import ConfigError


def add_experiment_options(p: argparse.ArgumentParser, duration: bool = True) -> None:
    """``--set SECTION.KEY=VALUE`` (repeatable), ``--rate HZ``, ``--duration S`` (unless the
    command has its own ``--duration``).

    Parameters
    ----------
    p : argparse.ArgumentParser
        The subcommand's parser.
    duration : bool, optional
        False: the command has its own ``--duration``.
    """
    g = p.add_argument_group("overrides (validated like the file; recorded in metrics.json)")
    g.add_argument("--set", dest="overrides", action="append", default=[],
                   metavar="SECTION.KEY=VALUE",
                   help="override a field of the experiment file, e.g. --set "
                   "experiment.rate_hz=5000 --set reference.amplitude=5e-6 (repeatable; "
                   "values are TOML, bare words are strings); controller.KEY=VALUE is "
                   "experiment.controller_overrides.KEY (use_fhat, antiwindup, u_limit, "
                   "drive.FIELD of an open_loop drive, e.g. --set "
                   "controller.drive.amplitude=1)")
    g.add_argument("--rate", type=float, metavar="HZ", help="= --set experiment.rate_hz=HZ")
    if duration:
        g.add_argument("--duration", type=float, metavar="S",
                       help="= --set experiment.duration=S")


def overrides_from(args: argparse.Namespace) -> dict[str, Any]:
    """The overrides of ``--set`` then ``--rate`` / ``--duration`` (a ConfigError for a
    malformed ``--set``)."""
    from piezoctl_core.overrides import parse_overrides

    ov = parse_overrides(getattr(args, "overrides", None))
    if getattr(args, "rate", None) is not None:
        ov["experiment.rate_hz"] = args.rate
    if getattr(args, "duration", None) is not None and "experiment.duration" not in ov:
        ov["experiment.duration"] = args.duration
    return ov


def load_experiment(name: str | Path, args: argparse.Namespace,
                    base: dict[str, Any] | None = None) -> tuple[Any, dict[str, Any]]:
    """The experiment ``name`` with ``base`` then the command line's overrides applied;
    returns ``(experiment, the command line's overrides)``.

    Parameters
    ----------
    name : str or Path
        Experiment preset name or TOML file.
    args : argparse.Namespace
        The parsed command line (``--set``, ``--rate``, ``--duration``).
    base : dict, optional
        Overrides applied before the command line's.
    """
    from piezoctl_core.experiment import Experiment

    ov = overrides_from(args)
    return Experiment.load(name, {**(base or {}), **ov}), ov


def record_overrides(metrics_json: Path, overrides: dict[str, Any]) -> None:
    """Add ``"overrides"`` (what ``--set`` changed) to a written ``metrics.json``.

    Parameters
    ----------
    metrics_json : Path
        The written ``metrics.json``.
    overrides : dict
        Dotted key -> value, as ``--set`` gave them.
    """
    if not metrics_json.exists():
        return
    m = json.loads(metrics_json.read_text())
    m["overrides"] = overrides
    metrics_json.write_text(json.dumps(m, indent=2, default=str) + "\n")


def add_log_options(p: argparse.ArgumentParser, host_log: bool = True) -> None:
    """``--format``, and for the host log ``--channels`` and ``--decimate``.

    Parameters
    ----------
    p : argparse.ArgumentParser
        The subcommand's parser.
    host_log : bool, optional
        Also ``--channels`` and ``--decimate`` (a host log).
    """
    g = p.add_argument_group("log files (columns and units: docs/log-format.md)")
    g.add_argument("--format", default="csv", metavar="FMT[,FMT...]",
                   help="log file format(s): csv (default, written as the run goes), "
                   "parquet, hdf5, mat (written at the end); e.g. --format parquet,csv")
    if host_log:
        g.add_argument("--channels", metavar="COL,COL...",
                       help="log only these columns (t is always logged), e.g. r,y,u,latency")
        g.add_argument("--decimate", type=int, default=1, metavar="N",
                       help="log every N-th sample (metrics still use every sample)")


def log_options(args: argparse.Namespace, info: dict[str, Any] | None = None,
                live: Any = None) -> Any:
    """The :class:`~piezoctl.logs.logfiles.LogOptions` of the command line (ConfigError with
    the option named when one is invalid).

    Parameters
    ----------
    args : argparse.Namespace
        The parsed command line (``--format``, ``--channels``, ``--decimate``).
    info : dict, optional
        What the run records in ``log.meta.json`` besides.
    live : LiveFeed, optional
        The ``--live`` viewer to feed.
    """
    from piezoctl.logs.logfiles import LogOptions, parse_channels, parse_formats

    try:
        formats = parse_formats(getattr(args, "format", "csv") or "csv")
        chans = getattr(args, "channels", None)
        channels = parse_channels(chans) if chans else None
    except ValueError as exc:
        raise ConfigError("command line", None, str(exc)) from None
    dec = getattr(args, "decimate", None)
    dec = 1 if dec is None else dec
    if dec < 1:
        raise ConfigError("command line", None, f"--decimate: must be >= 1, got {dec}")
    for fmt, mod in (("parquet", "pyarrow"), ("hdf5", "h5py")):
        if fmt in formats:
            try:
                __import__(mod)
            except ImportError:
                raise ConfigError("command line", None, f"--format {fmt} needs {mod} "
                                  "(pip install 'piezoctl[lab]')") from None
    return LogOptions(formats, channels, dec, live, dict(info or {}))


def add_output_options(p: argparse.ArgumentParser) -> None:
    """``-q/--quiet`` (no progress, only errors) and ``-v/--verbose`` (debug on stderr)."""
    g = p.add_mutually_exclusive_group()
    g.add_argument("-q", "--quiet", action="store_true",
                   help="no progress line; only warnings and errors on stderr")
    g.add_argument("-v", "--verbose", action="store_true",
                   help="piezoctl's debug messages on stderr")


class _OwnDebug(logging.Filter):
    """Debug and info records only from piezoctl's own loggers; warnings from everyone."""

    def filter(self, record: logging.LogRecord) -> bool:
        return record.levelno >= logging.WARNING or record.name.startswith("piezoctl")


def setup_logging(out_dir: Path | None, verbose: bool = False) -> None:
    """stderr: warnings (``-v``: piezoctl's debug too); ``out_dir/run.log``: piezoctl's
    debug and everyone's warnings (no third-party debug noise, e.g. matplotlib's font
    search).

    Parameters
    ----------
    out_dir : Path or None
        The run's folder (``run.log``); None: stderr only.
    verbose : bool, optional
        ``-v``: piezoctl's debug messages on stderr too.
    """
    own = _OwnDebug()
    err = logging.StreamHandler(sys.stderr)
    err.setLevel(logging.DEBUG if verbose else logging.WARNING)
    err.addFilter(own)
    handlers: list[logging.Handler] = [err]
    if out_dir is not None:
        out_dir.mkdir(parents=True, exist_ok=True)
        fh = logging.FileHandler(out_dir / "run.log")  # line-buffered: survives a crash
        fh.setLevel(logging.DEBUG)
        fh.addFilter(own)
        handlers.append(fh)
    logging.basicConfig(level=logging.DEBUG, handlers=handlers,
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s", force=True)
    for noisy in ("matplotlib", "PIL", "h5py", "can", "asyncio"):
        logging.getLogger(noisy).setLevel(logging.WARNING)


def log_files(lopts: Any) -> list[str]:
    """The log file names a :class:`~piezoctl.logs.logfiles.LogOptions` writes (+ the sidecar)."""
    from piezoctl.logs.logfiles import META_NAME, SUFFIX

    return ["log" + SUFFIX[f] for f in lopts.formats] + [META_NAME]


def live_feed(args: argparse.Namespace, exp: Any, out: Path | None = None) -> Any:
    """The ``--live`` viewer (:class:`piezoctl.logs.live.LiveFeed`), None without ``--live``;
    ConfigError for a bad value. Start it after every input is validated. The window
    mode writes its statistics to ``out/live.json`` (when ``out`` is given).

    Parameters
    ----------
    args : argparse.Namespace
        The parsed command line (``--live``).
    exp : Experiment
        The run's experiment.
    out : Path, optional
        The run's folder (``live.json``).
    """
    spec = getattr(args, "live", None)
    if spec is None:
        return None
    from piezoctl.logs.live import LiveFeed, resolve_mode
    from piezoctl.logs.plots import run_title

    try:
        mode = resolve_mode(spec)
    except ValueError as exc:
        raise ConfigError("--live", None, str(exc)) from None
    stats = Path(out) / "live.json" if out is not None and mode == "window" else None
    return LiveFeed(mode, exp.Ts, run_title(exp), stats=stats,
                    quiet=bool(getattr(args, "quiet", False)),
                    duration=getattr(exp, "duration", None),
                    clock=str(getattr(args, "clock", None) or "lockstep"))


def with_live(lopts: Any, live: Any) -> Any:
    """``lopts`` feeding ``live`` (unchanged when ``live`` is None).

    Parameters
    ----------
    lopts : LogOptions
        The log options.
    live : LiveFeed or None
        The viewer.
    """
    from dataclasses import replace

    return lopts if live is None else replace(lopts, live=live)
