"""Loading and validating piezoctl's TOML files.

Every error names the file, the dotted field and what was allowed, e.g.::

    config/experiments/x.toml: field reference.kind: 'sqare' is not one of step, square, sine, zero
"""

from __future__ import annotations

import math
import os
import tomllib
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any


class ConfigError(ValueError):
    """An invalid configuration file or field."""

    def __init__(self, path: str | Path, field: str | None, message: str) -> None:
        self.path = str(path)
        self.field = field
        where = f"{self.path}: field {field}: " if field else f"{self.path}: "
        super().__init__(where + message)


#: Environment variable that overrides the config directory.
ENV_VAR = "PIEZOCTL_CONFIG"


def _find_upwards(start: Path) -> Path | None:
    for d in (start, *start.parents):
        if (d / "config" / "plants").is_dir():
            return d / "config"
    return None


def config_dir() -> Path:
    """The repository's ``config/`` directory: the one rule the host and the emulator share.

    ``$PIEZOCTL_CONFIG`` wins if set (it must name a directory).  Otherwise the first
    directory containing ``config/plants`` walking up from the current directory, then
    walking up from this package (an editable install inside the repository).

    Returns
    -------
    pathlib.Path
        The config directory (absolute).

    Raises
    ------
    FileNotFoundError
        If nothing is found, or the environment variable names no directory.
    """
    env = os.environ.get(ENV_VAR)
    if env:
        p = Path(env).expanduser()
        if not p.is_dir():
            raise FileNotFoundError(f"${ENV_VAR}={env!r} is not a directory")
        return p.resolve()
    for start in (Path.cwd().resolve(), Path(__file__).resolve().parent):
        found = _find_upwards(start)
        if found is not None:
            return found
    raise FileNotFoundError(
        f"cannot find a config/ directory containing plants/ above {Path.cwd()} "
        f"or {Path(__file__).parent}; set ${ENV_VAR}")


def resolve_preset(kind: str, name_or_path: str | Path) -> Path:
    """A preset name (``paper``) in ``config/<kind>/`` or an explicit path to a TOML file."""
    p = Path(name_or_path)
    if p.suffix == ".toml" or p.exists():
        if not p.exists():
            raise FileNotFoundError(f"{kind} file not found: {p}")
        return p
    candidate = config_dir() / kind / f"{name_or_path}.toml"
    if not candidate.exists():
        avail = sorted(q.stem for q in (config_dir() / kind).glob("*.toml"))
        raise FileNotFoundError(
            f"no {kind} preset named {name_or_path!r} (available: {', '.join(avail)})"
        )
    return candidate


def load_toml(path: str | Path) -> dict[str, Any]:
    """Read a TOML file; a syntax error becomes a :class:`ConfigError` naming the file."""
    try:
        with open(path, "rb") as f:
            return tomllib.load(f)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(path, None, f"invalid TOML: {exc}") from exc


class Table:
    """A TOML table with typed, validated accessors that know their file and prefix."""

    def __init__(self, data: dict[str, Any], path: str | Path, prefix: str = "") -> None:
        self.data = data
        self.path = path
        self.prefix = prefix

    def _field(self, key: str) -> str:
        return f"{self.prefix}{key}"

    def error(self, key: str, message: str) -> ConfigError:
        return ConfigError(self.path, self._field(key), message)

    def sub(self, key: str, required: bool = True) -> Table:
        v = self.data.get(key)
        if v is None:
            if required:
                raise ConfigError(self.path, self._field(key), "missing table")
            v = {}
        if not isinstance(v, dict):
            raise self.error(key, f"must be a table, got {v!r}")
        return Table(v, self.path, f"{self._field(key)}.")

    def has(self, key: str) -> bool:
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
        v = self.data.get(key, default)
        if v is None:
            raise self.error(key, f"missing (one of {', '.join(allowed)})")
        if v not in allowed:
            raise self.error(key, f"{v!r} is not one of {', '.join(allowed)}")
        return str(v)

    def string(self, key: str, default: str | None = None) -> str:
        v = self.data.get(key, default)
        if not isinstance(v, str):
            raise self.error(key, f"must be a string, got {v!r}")
        return v

    def boolean(self, key: str, default: bool | None = None) -> bool:
        v = self.data.get(key, default)
        if not isinstance(v, bool):
            raise self.error(key, f"must be true or false, got {v!r}")
        return v

    def integer(self, key: str, default: int | None = None, *, minimum: int | None = None) -> int:
        v = self.data.get(key, default)
        if isinstance(v, bool) or not isinstance(v, int):
            raise self.error(key, f"must be an integer, got {v!r}")
        if minimum is not None and v < minimum:
            raise self.error(key, f"must be >= {minimum}, got {v!r}")
        return v

    def reject_unknown(self, allowed: Iterable[str]) -> None:
        """Typos are errors, not silently ignored settings."""
        allowed = set(allowed)
        for key in self.data:
            if key not in allowed:
                raise self.error(key, f"unknown field (allowed: {', '.join(sorted(allowed))})")


def _defaults(checks: dict) -> dict:
    return {
        "positive": checks.get("positive", False),
        "nonnegative": checks.get("nonnegative", False),
        "allow_inf": checks.get("allow_inf", False),
        "maximum": checks.get("maximum"),
    }
