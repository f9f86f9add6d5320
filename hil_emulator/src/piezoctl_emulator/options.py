"""The bench options, shared by ``piezoctl-emulator`` and ``piezoctl run --transport
inproc`` so that both build the same bench from the same command line.

``--bench ideal|realistic|FILE.toml``, ``--seed N``, ``--watchdog-ms MS`` and
``--link-timeout S`` (see :class:`~piezoctl_emulator.bench.EmulatedBench`).
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path
from typing import Any

from .bench import LINK_TIMEOUT_S, EmulatedBench
from .devices import DeviceConfig

__all__ = ["BENCH_OPTIONS", "add_bench_arguments", "bench_options_given", "device_config",
           "make_bench"]

#: argparse destinations of the bench options.
BENCH_OPTIONS = ("bench", "seed", "watchdog_ms", "link_timeout")

WATCHDOG_MS = 20.0


def add_bench_arguments(parser: argparse.ArgumentParser | Any, note: str = "", *,
                        bench: bool = True, link_timeout: bool = True) -> None:
    """Add the bench options to ``parser`` (an ArgumentParser or an argument group).

    Parameters
    ----------
    parser : argparse.ArgumentParser or argument group
        Where the options go; their defaults are None (see :func:`make_bench`).
    note : str
        Appended to every help text (e.g. which transport they apply to).
    bench, link_timeout : bool, keyword-only
        Also add ``--bench`` / ``--link-timeout`` (False when the caller defines its own
        option of that name; the bench then keeps its default).
    """
    if bench:
        parser.add_argument("--bench", default=None, metavar="ideal|realistic|FILE.toml",
                            help="device models (default ideal)" + note)
    parser.add_argument("--seed", type=int, default=None,
                        help="override the device noise seed" + note)
    parser.add_argument("--watchdog-ms", type=float, default=None, metavar="MS",
                        help=f"amplifier watchdog in ms, 1..1000 (default {WATCHDOG_MS:g}): "
                             "wall clock in realtime, bench time in lockstep" + note)
    if link_timeout:
        parser.add_argument("--link-timeout", type=float, default=None, metavar="S",
                            help="lockstep: the peer is dead (LINK_LOST, 0 V) after S seconds "
                                 "of wall clock without a command, 0.05..3600 (default "
                                 f"{LINK_TIMEOUT_S:g})" + note)


def bench_options_given(args: argparse.Namespace,
                        options: tuple[str, ...] = BENCH_OPTIONS) -> list[str]:
    """The bench options (of ``options``) set on the command line, spelled as options.

    Parameters
    ----------
    args : argparse.Namespace
        The parsed command line.
    options : tuple of str, optional
        The bench option names (attribute spelling) to look at.
    """
    return ["--" + k.replace("_", "-") for k in options
            if getattr(args, k, None) is not None]


def device_config(spec: str | None, seed: int | None = None) -> DeviceConfig:
    """The devices for ``--bench`` (``None``: ideal) and ``--seed``.

    Parameters
    ----------
    spec : str or None
        ``--bench``: ``ideal``, ``realistic`` or a ``[bench]`` FILE.toml.
    seed : int, optional
        ``--seed`` of the devices' noise.

    Raises
    ------
    ValueError
        Unknown preset, unreadable or invalid file; the message names the file and the
        field.
    """
    spec = "ideal" if spec is None else spec
    if spec == "ideal":
        cfg = DeviceConfig.ideal()
    elif spec == "realistic":
        cfg = DeviceConfig.realistic()
    else:
        path = Path(spec)
        if not path.is_file():
            raise ValueError(f"--bench: {spec!r} is not 'ideal', 'realistic' or an existing "
                             "FILE.toml with a [bench] table")
        from piezoctl_core.config import ConfigError, check_keys, load_toml

        data = load_toml(path)  # UTF-8, syntax, nesting, NaN/float32: errors name the file
        if "bench" not in data:
            raise ValueError(f"--bench {spec}: no [bench] table")
        check_keys(dict.fromkeys(data), spec, {"bench": None})
        try:
            cfg = DeviceConfig.from_dict(data["bench"], spec)
        except ConfigError:
            raise
        except (ValueError, TypeError) as exc:
            raise ValueError(f"{spec}: {exc}") from None
    if seed is not None:
        try:
            cfg = replace(cfg, seed=seed)
        except ValueError as exc:
            raise ValueError(f"--seed: {exc}") from None
    return cfg


def make_bench(experiment: Any, args: argparse.Namespace, clock: str,
               seq_bits: int = 16, *, link_timeout: bool = True) -> EmulatedBench:
    """The bench for ``experiment`` and the parsed bench options (``link_timeout``
    False: ``args.link_timeout`` is someone else's option, the bench keeps its default).

    Parameters
    ----------
    experiment : Experiment
        The experiment served.
    args : argparse.Namespace
        The parsed bench options (``--bench``, ``--seed``, ``--watchdog-ms``, ...).
    clock : {"lockstep", "realtime"}
        The bench's clock.
    seq_bits : int, optional
        Sequence-number width: 16 on a byte link, 8 on CAN.
    link_timeout : bool, optional
        Whether ``args.link_timeout`` is this bench's option.

    Raises
    ------
    ValueError
        An invalid option (the message names it).
    """
    devices = device_config(getattr(args, "bench", None), getattr(args, "seed", None))
    wd = getattr(args, "watchdog_ms", None)
    lt = getattr(args, "link_timeout", None) if link_timeout else None
    return EmulatedBench(experiment, devices, clock,
                         WATCHDOG_MS if wd is None else wd, seq_bits=seq_bits,
                         link_timeout_s=LINK_TIMEOUT_S if lt is None else lt)
