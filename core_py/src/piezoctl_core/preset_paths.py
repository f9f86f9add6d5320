"""Where piezoctl finds its config files: the config directory (:func:`config_dir`,
:data:`ENV_VAR`) and a preset's file (:func:`preset_path`, :func:`resolve_preset`).
:mod:`piezoctl_core.config` re-exports them.
"""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["ENV_VAR", "config_dir", "is_path", "preset_path", "resolve_preset"]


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


def is_path(name_or_path: str | os.PathLike[str]) -> bool:
    """True for a file path (path-like, ends in ``.toml`` or has a directory part), False
    for a preset name such as ``paper``.

    Parameters
    ----------
    name_or_path : str or path-like

    Returns
    -------
    bool
    """
    s = os.fspath(name_or_path)
    return isinstance(name_or_path, os.PathLike) or s.endswith(".toml") or "/" in s or os.sep in s


def preset_path(kind: str, name_or_path: str | os.PathLike[str]) -> Path:
    """Where a preset is looked for: ``config/<kind>/<name>.toml`` for a name, the path
    itself for a path (the one lookup rule; :func:`resolve_preset` adds the checks).

    Parameters
    ----------
    kind : str
        ``plants``, ``controllers``, ``hysteresis``, ``observers`` or ``experiments``.
    name_or_path : str or path-like

    Returns
    -------
    Path
        Not checked for existence.
    """
    if is_path(name_or_path):
        return Path(name_or_path)
    return config_dir() / kind / f"{os.fspath(name_or_path)}.toml"


def resolve_preset(kind: str, name_or_path: str | Path, base: str | Path | None = None) -> Path:
    """A preset name (``paper``) in ``config/<kind>/`` or an explicit path to a TOML file.

    Parameters
    ----------
    kind : str
        ``plants``, ``controllers``, ``hysteresis``, ``observers`` or ``experiments``.
    name_or_path : str or Path
        Preset name, or a path.
    base : str or Path, optional
        The folder of the file that names this one: a relative path is relative to it
        (not to the working directory).

    Returns
    -------
    Path

    Raises
    ------
    FileNotFoundError
        No such file or preset (the message lists the presets).
    """
    p = Path(name_or_path)
    if base is not None and is_path(name_or_path) and not p.is_absolute():
        p = Path(base) / p
    if is_path(name_or_path) or p.exists():
        if not p.is_file():
            raise FileNotFoundError(f"{kind} file not found: {p}")
        return p
    candidate = preset_path(kind, name_or_path)
    if not candidate.exists():
        avail = sorted(q.stem for q in (config_dir() / kind).glob("*.toml"))
        raise FileNotFoundError(
            f"no {kind} preset named {name_or_path!r} (available: {', '.join(avail)})"
        )
    return candidate
