"""``--set section.key=value``: command-line overrides of a TOML file's fields.

An override changes the file's *data* before it is validated, so it is typed and checked
exactly like the file (the same :class:`~piezoctl_core.config.Table` path, the same
one-line :class:`~piezoctl_core.config.ConfigError` naming the file and the field).
Values are TOML values (``5000``, ``5e-6``, ``true``, ``"sine"``, ``[0, 0, 0, 0]``,
``{ kind = "none" }``); a value that is not valid TOML is taken as a bare string, so
``--set reference.kind=sine`` works without quotes.
"""

from __future__ import annotations

import copy
import tomllib
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from piezoctl_core.config import ConfigError

SOURCE = "--set"


def parse_override(text: str) -> tuple[str, Any]:
    """``"experiment.rate_hz=5000"`` -> ``("experiment.rate_hz", 5000)``.

    Raises
    ------
    ConfigError
        Without ``=``, or with an empty key or key part.
    """
    key, sep, raw = text.partition("=")
    key = key.strip()
    if not sep or not key or any(not p.strip() for p in key.split(".")):
        raise ConfigError(SOURCE, None, f"{text!r}: expected section.key=value")
    raw = raw.strip()
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw
    return key, value


def parse_overrides(items: Sequence[str] | None) -> dict[str, Any]:
    """Parse every ``--set`` (later ones win), keeping their order."""
    out: dict[str, Any] = {}
    for item in items or ():
        k, v = parse_override(item)
        out[k] = v
    return out


def blame_overrides(exc: ConfigError, overrides: Mapping[str, Any] | None) -> ConfigError:
    """The error of a field an override set (or went through), blamed on ``--set``.

    A typo on the command line is not the file's: ``--set experiment.rat_hz=5000`` is
    refused as ``--set: field experiment.rat_hz: unknown field (allowed: ...)``, not as an
    error of the experiment file.

    Parameters
    ----------
    exc : ConfigError
        The loader's error.
    overrides : mapping or None
        The overrides it applied (dotted key -> value).

    Returns
    -------
    ConfigError
        ``exc`` itself when its field is not one an override set.
    """
    f = exc.field
    if not overrides or not f or exc.path == SOURCE:
        return exc
    for key in overrides:
        if f == key or key.startswith(f + ".") or f.startswith((key + ".", key + "[")):
            text = str(exc)
            head = f"field {f}: "
            err = ConfigError(SOURCE, f, text.split(head, 1)[1] if head in text else text)
            return err
    return exc


def apply_overrides(data: Mapping[str, Any], overrides: Mapping[str, Any] | None,
                    path: str | Path = SOURCE) -> dict[str, Any]:
    """A copy of ``data`` with every ``dotted.key: value`` set (creating tables as needed;
    the validator then refuses keys the file format does not know).

    Parameters
    ----------
    data : mapping
        The file's content (not modified).
    overrides : mapping or None
        Dotted key -> value (``{"experiment.rate_hz": 5000.0}``).
    path : str or Path, optional
        The name errors give (default ``--set``).

    Raises
    ------
    ConfigError
        When a key goes through a field that is not a table (e.g. ``reference.kind.x``).
    """
    out = copy.deepcopy(dict(data))
    for key, value in (overrides or {}).items():
        parts = key.split(".")
        node = out
        for i, part in enumerate(parts[:-1]):
            nxt = node.setdefault(part, {})
            if not isinstance(nxt, dict):
                raise ConfigError(path, ".".join(parts[:i + 1]),
                                  f"is {nxt!r}, not a table (from --set {key}=...)")
            node = nxt
        node[parts[-1]] = value
    return out
