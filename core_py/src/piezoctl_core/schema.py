"""What a config file's tables may hold, and the one error for what they may not:
:class:`ConfigError` (naming the file as :func:`shown_path` shows it), the table schemas
(:class:`ByKind`) and :func:`check_keys`. :mod:`piezoctl_core.config` re-exports them.
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from .errors import PiezoctlError

__all__ = ["LEARNING_SCHEMA", "PLANT_FILE_SCHEMA", "ByKind", "ConfigError", "check_keys", "shown_path",
           "unknown_key"]


class ConfigError(PiezoctlError, ValueError):
    """An invalid configuration file or field.

    Parameters
    ----------
    path : str or Path
        The file the error is in.
    field : str or None
        The dotted field (``reference.kind``), None for a file-level error.
    message : str
        What is wrong and what is allowed (one line).
    """

    def __init__(self, path: str | Path, field: str | None, message: str) -> None:
        self.path = shown_path(path)
        self.field = field
        where = f"{self.path}: field {field}: " if field else f"{self.path}: "
        super().__init__(where + " ".join(str(message).split("\n")))

    @classmethod
    def from_text(cls, path: str | Path, text: str) -> ConfigError:
        """Wrap a loader's message that may already start with the file name.

        Parameters
        ----------
        path : str or Path
            The file the loader read.
        text : str
            Its message, e.g. ``"config/plants/x.toml: field plant.m: must be > 0"``.

        Returns
        -------
        ConfigError
        """
        text = " ".join(str(text).split("\n"))
        err = cls(path, None, text)
        head = text.split(": ", 1)[0]
        if head.endswith(".toml") or head == str(path):
            err.args = (text,)
        rest = text.split("field ", 1)
        if len(rest) == 2:
            err.field = rest[1].split(":", 1)[0].split(" ", 1)[0]
        return err


def shown_path(path: str | os.PathLike[str]) -> str:
    """A path as messages show it: as the user gave it; an absolute path inside the working
    directory (a preset found in ``config/``) relative to it.

    Parameters
    ----------
    path : str or path-like

    Returns
    -------
    str
        ``config/experiments/x.toml`` rather than ``/home/me/piezoctl/config/...``;
        ``--set`` and other non-paths unchanged.
    """
    s = os.fspath(path)
    p = Path(s)
    if not p.is_absolute():
        return s
    try:
        return str(p.relative_to(Path.cwd()))
    except (ValueError, OSError):
        return s


# ------------------------------------------------------------------ table schemas
#
# The one mechanism behind "an unknown key is an error, never an ignored setting": every
# reader of every file kind declares the keys each of its tables may have, as a schema,
# and checks the document (or a table of it) with :func:`check_keys` before reading it.
# A schema maps each allowed key to ``None`` (a value: its type and range are checked by
# the reader's typed accessor, :class:`Table`), to the schema of a sub-table (a dict), or
# to a :class:`ByKind` (a table whose keys depend on one of its values, e.g. ``kind``).


class ByKind:
    """A table whose allowed keys depend on the value of one of its keys.

    Parameters
    ----------
    key : str
        The discriminating key (``kind``, ``dist``, ...).
    variants : mapping
        Its value -> the table's schema for that value (which must list ``key`` itself).
    default : str, optional
        The value when the key is absent.

    Notes
    -----
    A value that is not one of ``variants`` is left to the reader (its ``choice`` names
    the allowed values); the keys are then not checked.
    """

    def __init__(self, key: str, variants: dict[str, Any], default: str | None = None) -> None:
        self.key = key
        self.variants = variants
        self.default = default

    def schema_for(self, table: dict[str, Any]) -> dict[str, Any] | None:
        """The schema of ``table`` (None when its ``key`` has no variant)."""
        v = table.get(self.key, self.default)
        return self.variants.get(v) if isinstance(v, str) else None


def unknown_key(path: str | Path, field: str, allowed: Iterable[str]) -> ConfigError:
    """The one error for a key a table does not know.

    Parameters
    ----------
    path : str or Path
        The file (or ``--set``).
    field : str
        The dotted key, ``output.u_limt``.
    allowed : iterable of str
        The keys its table allows (listed sorted).

    Returns
    -------
    ConfigError
        ``"<path>: field output.u_limt: unknown field (allowed: antiwindup, u_limit)"``.
    """
    return ConfigError(path, field, f"unknown field (allowed: {', '.join(sorted(allowed))})")


def check_keys(data: Any, path: str | Path, schema: Any, prefix: str = "") -> None:
    """Refuse the first key of ``data`` that its ``schema`` does not allow, at any depth.

    Parameters
    ----------
    data : dict
        A parsed document or one of its tables (a non-table is left to the reader).
    path : str or Path
        Its file, for the message.
    schema : dict or ByKind
        See the module's schema notes.
    prefix : str
        The dotted name of ``data`` followed by ``.`` ("" for a document).

    Raises
    ------
    ConfigError
        :func:`unknown_key`: the file, ``table.key`` and the allowed keys.
    """
    if not isinstance(data, dict):
        return
    if isinstance(schema, ByKind):
        schema = schema.schema_for(data)
        if schema is None:
            return
    for key, value in data.items():
        if key not in schema:
            raise unknown_key(path, f"{prefix}{key}", schema)
        sub = schema[key]
        if sub is not None:
            check_keys(value, path, sub, f"{prefix}{key}.")


#: A plant file's tables (``config/plants/*.toml``, :func:`piezoctl_core.plant.load_plant_params`):
#: ``[plant]`` and ``[patch]`` are checked by the loader against ``PLANT_FIELDS`` /
#: ``PATCH_FIELDS``; ``[modes]`` holds the higher bending modes of a multi-mode beam, one
#: list entry per mode (``MODE_FIELDS``).
PLANT_FILE_SCHEMA: dict[str, Any] = {
    "plant": None,
    "patch": None,
    "hysteresis": None,
    "modes": dict.fromkeys(("description", "m", "g", "k", "k1", "k3", "phi_l")),
}


#: An experiment's ``[learning]`` table (issue 21, docs/learning.md): ``kind = "none"`` (the
#: default) takes no other key; ``kind = "ilc"`` the learning gain, phase lead [samples],
#: Q-filter bandwidth [Hz], whether the learning filter inverts the model, the relative plant
#: box it must also converge on, learning periods, growth ratio that freezes, table limit [m]
#: and a saved table to start from.
LEARNING_SCHEMA = ByKind("kind", {
    "none": {"kind": None},
    "ilc": dict.fromkeys(("kind", "gain", "lead", "filter", "inverse", "robust", "periods",
                          "freeze", "limit", "table")),
}, default="none")
