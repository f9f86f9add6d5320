"""Loading and validating piezoctl's TOML files.

Every error names the file, the dotted field and what was allowed, e.g.::

    config/experiments/x.toml: field reference.kind: 'sqare' is not one of step, square, sine, zero
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

from .preset_paths import ENV_VAR, config_dir, is_path, preset_path, resolve_preset
from .schema import ByKind, ConfigError, check_keys, shown_path, unknown_key

__all__ = ["ENV_VAR", "F32_MAX", "F32_MIN_NORMAL", "MAX_FILE_BYTES", "ByKind", "ConfigError",
           "Table", "check_keys", "check_numbers", "config_dir", "is_path", "load_toml",
           "preset_path", "resolve_preset", "shown_path", "unknown_key"]

#: Every number in a config file must be representable as a normal float32 (the MCU build):
#: 0, or 1.1754944e-38 <= |v| <= 3.4028235e38. Anything else is a typo or an overflow.
F32_MAX = 3.4028234663852886e38
F32_MIN_NORMAL = 1.1754943508222875e-38


#: No config file of piezoctl is anywhere near this size.
MAX_FILE_BYTES = 1 << 20


def load_toml(path: str | Path) -> dict[str, Any]:
    """Read a TOML file; every way it can be unreadable is a :class:`ConfigError`.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    dict
        The parsed document.

    Raises
    ------
    ConfigError
        Unreadable, over 1 MiB, not UTF-8, invalid TOML or nested too deeply; the message
        names the file.
    """
    try:
        with open(path, "rb") as f:
            raw = f.read(MAX_FILE_BYTES + 1)
    except IsADirectoryError:
        raise ConfigError(path, None, "is a directory, not a TOML file") from None
    except OSError as exc:
        raise ConfigError(path, None, f"cannot read: {exc.strerror or exc}") from None
    if len(raw) > MAX_FILE_BYTES:
        raise ConfigError(path, None, f"larger than {MAX_FILE_BYTES // 1024} KiB: not a "
                          "piezoctl config file")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw[: exc.start].count(b"\n") + 1
        raise ConfigError(path, None, f"not UTF-8 text: byte 0x{raw[exc.start]:02x} at line "
                          f"{line} (TOML files must be UTF-8)") from None
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(path, None, f"invalid TOML: {exc}") from None
    except RecursionError:
        raise ConfigError(path, None, "invalid TOML: arrays or tables nested too deeply") from None
    check_numbers(doc, path)
    return doc


def check_numbers(doc: dict[str, Any], path: str | Path) -> None:
    """Every number of a document is NaN-free and, when finite, a normal float32.

    Parameters
    ----------
    doc : dict
        A parsed TOML document.
    path : str or Path
        Its file, for the message.

    Raises
    ------
    ConfigError
        Naming the first offending field (``bounds.alpha_bar[0]``); an infinity is left
        to the field's own rule (some fields, e.g. ``e_rc``, allow it).
    """
    stack: list[tuple[str, Any]] = [(k, v) for k, v in reversed(doc.items())]
    while stack:
        name, v = stack.pop()
        if isinstance(v, dict):
            stack.extend((f"{name}.{k}", x) for k, x in reversed(v.items()))
        elif isinstance(v, list):
            stack.extend((f"{name}[{i}]", x) for i, x in reversed(list(enumerate(v))))
        elif isinstance(v, (int, float)) and not isinstance(v, bool):
            f = float(v) if abs(v) < 1e308 else math.inf
            if math.isnan(f):
                raise ConfigError(path, name, "must be a number, got nan")
            if math.isfinite(f) and (abs(f) > F32_MAX or 0 < abs(f) < F32_MIN_NORMAL):
                raise ConfigError(path, name, f"{v!r} is outside the float32 range the "
                                  "controller runs in (0 or 1.2e-38 <= |v| <= 3.4e38)")
            if isinstance(v, int) and abs(v) >= 2**63:  # pragma: no cover - TOML limit
                raise ConfigError(path, name, "integer out of range")


class Table:
    """A TOML table with typed, validated accessors that know their file and prefix.

    Parameters
    ----------
    data : dict
        The table's content as tomllib gives it.
    path : str or Path
        The file it was read from (named in every error).
    prefix : str, optional
        The dotted path of this table in the file (``"experiment."``), put before a key in
        errors.
    """

    def __init__(self, data: dict[str, Any], path: str | Path, prefix: str = "") -> None:
        self.data = data
        self.path = path
        self.prefix = prefix

    def _field(self, key: str) -> str:
        return f"{self.prefix}{key}"

    def error(self, key: str, message: str) -> ConfigError:
        """A :class:`ConfigError` for field ``key`` of this table.

        Parameters
        ----------
        key : str
            Field name in this table.
        message : str
            What is wrong with it (after ``field PREFIX.KEY: ``).
        """
        return ConfigError(self.path, self._field(key), message)

    def sub(self, key: str, required: bool = True) -> Table:
        """The sub-table ``key`` (an empty one if absent and not ``required``).

        Parameters
        ----------
        key : str
            Field name in this table.
        required : bool, optional
            False: an absent sub-table is an empty one instead of an error.
        """
        v = self.data.get(key)
        if v is None:
            if required:
                raise ConfigError(self.path, self._field(key), "missing table")
            v = {}
        if not isinstance(v, dict):
            raise self.error(key, f"must be a table, got {v!r}")
        return Table(v, self.path, f"{self._field(key)}.")

    def has(self, key: str) -> bool:
        """True if the table has the key ``key``."""
        return key in self.data

    def number(
        self,
        key: str,
        default: float | None = None,
        *,
        positive: bool = False,
        nonnegative: bool = False,
        allow_inf: bool = False,
        maximum: float | None = None,
    ) -> float:
        """The number ``key`` (``default`` if absent), checked against the keyword rules.

        Parameters
        ----------
        key : str
            Field name in this table.
        default : float, optional
            Value when absent; None: the field is required.
        positive : bool, optional
            Refuse values <= 0.
        nonnegative : bool, optional
            Refuse values < 0.
        allow_inf : bool, optional
            Accept +-inf (NaN never).
        maximum : float, optional
            Largest accepted value.
        """
        if key not in self.data:
            if default is None:
                raise self.error(key, "missing (a number is required)")
            return float(default)
        return self._check_number(key, self.data[key], positive, nonnegative, allow_inf, maximum)

    def _check_number(self, key, v, positive, nonnegative, allow_inf, maximum) -> float:
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise self.error(key, f"must be a number, got {v!r}")
        v = float(v)
        if math.isnan(v) or (math.isinf(v) and not allow_inf):
            raise self.error(key, f"must be a finite number, got {v!r}")
        if math.isfinite(v) and (abs(v) > F32_MAX or 0 < abs(v) < F32_MIN_NORMAL):
            raise self.error(key, f"{v!r} is outside the float32 range the controller runs in "
                             "(0 or 1.2e-38 <= |v| <= 3.4e38)")
        if positive and not v > 0:
            raise self.error(key, f"must be > 0, got {v!r}")
        if nonnegative and not v >= 0:
            raise self.error(key, f"must be >= 0, got {v!r}")
        if maximum is not None and v > maximum:
            raise self.error(key, f"must be <= {maximum:g}, got {v!r}")
        return v

    def numbers(
        self, key: str, length: int | Iterable[int] | None = None, default=None, **checks
    ) -> list[float]:
        """The list of numbers ``key``, of ``length`` entries, each checked like :meth:`number`.

        Parameters
        ----------
        key : str
            Field name in this table.
        length : int or iterable of int, optional
            The accepted number of entries (one or several); None: any.
        default : list of float, optional
            Value when absent; None: the field is required.
        """
        if key not in self.data:
            if default is None:
                raise self.error(key, "missing (a list of numbers is required)")
            return [float(x) for x in default]
        v = self.data[key]
        if not isinstance(v, list):
            raise self.error(key, f"must be a list of numbers, got {v!r}")
        lengths = {length} if isinstance(length, int) else (set(length) if length else None)
        if lengths is not None and len(v) not in lengths:
            want = " or ".join(str(n) for n in sorted(lengths))
            raise self.error(key, f"must have {want} entries, got {len(v)}")
        return [self._check_number(f"{key}[{i}]", x, **_defaults(checks)) for i, x in enumerate(v)]

    def choice(self, key: str, allowed: Sequence[str], default: str | None = None) -> str:
        """The string ``key``, one of ``allowed``.

        Parameters
        ----------
        key : str
            Field name in this table.
        allowed : sequence of str
            The accepted values.
        default : str, optional
            Value when absent; None: the field is required.
        """
        v = self.data.get(key, default)
        if v is None:
            raise self.error(key, f"missing (one of {', '.join(allowed)})")
        if v not in allowed:
            raise self.error(key, f"{v!r} is not one of {', '.join(allowed)}")
        return str(v)

    def string(self, key: str, default: str | None = None) -> str:
        """The string ``key`` (``default`` if absent).

        Parameters
        ----------
        key : str
            Field name in this table.
        default : str, optional
            Value when absent; None: the field is required.
        """
        v = self.data.get(key, default)
        if not isinstance(v, str):
            raise self.error(key, f"must be a string, got {v!r}")
        return v

    def preset(self, key: str, kind: str, default: str | None = None) -> str:
        """A reference to another file: a preset name, or a path relative to this file's
        folder (not the working directory).

        Parameters
        ----------
        key : str
            The field, e.g. ``nominal_plant``.
        kind : str
            The preset folder, e.g. ``plants``.
        default : str, optional

        Returns
        -------
        str
            The preset name unchanged, or the resolved path of a file.

        Raises
        ------
        ConfigError
            Not a string, or no such file or preset.
        """
        value = self.string(key, default)
        try:
            found = resolve_preset(kind, value, base=Path(self.path).parent)
        except FileNotFoundError as exc:
            raise self.error(key, str(exc)) from None
        return str(found) if is_path(value) else value

    def boolean(self, key: str, default: bool | None = None) -> bool:
        """The boolean ``key`` (``default`` if absent).

        Parameters
        ----------
        key : str
            Field name in this table.
        default : bool, optional
            Value when absent; None: the field is required.
        """
        v = self.data.get(key, default)
        if not isinstance(v, bool):
            raise self.error(key, f"must be true or false, got {v!r}")
        return v

    def integer(self, key: str, default: int | None = None, *, minimum: int | None = None) -> int:
        """The integer ``key`` (``default`` if absent), at least ``minimum``.

        Parameters
        ----------
        key : str
            Field name in this table.
        default : int, optional
            Value when absent; None: the field is required.
        minimum : int, optional
            Smallest accepted value.
        """
        v = self.data.get(key, default)
        if isinstance(v, bool) or not isinstance(v, int):
            raise self.error(key, f"must be an integer, got {v!r}")
        if minimum is not None and v < minimum:
            raise self.error(key, f"must be >= {minimum}, got {v!r}")
        return v

    def check(self, schema: Any) -> Table:
        """Refuse a key ``schema`` does not allow in this table or below (:func:`check_keys`).

        Returns
        -------
        Table
            ``self``, to chain.
        """
        check_keys(self.data, self.path, schema, self.prefix)
        return self

    def reject_unknown(self, allowed: Iterable[str]) -> None:
        """Typos are errors, not silently ignored settings: the keys of this table (its
        sub-tables unchecked) are among ``allowed`` (:meth:`check` with flat keys)."""
        check_keys(dict.fromkeys(self.data), self.path, dict.fromkeys(allowed), self.prefix)


def _defaults(checks: dict) -> dict:
    return {
        "positive": checks.get("positive", False),
        "nonnegative": checks.get("nonnegative", False),
        "allow_inf": checks.get("allow_inf", False),
        "maximum": checks.get("maximum"),
    }
