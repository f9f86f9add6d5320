"""Load plant and hysteresis presets from the repository's ``config/`` directory.

A plant preset ``config/plants/<name>.toml`` has the tables ``[plant]`` (m, g, k, k1,
k2, k3, L, R, phi_l; optional name, description), ``[patch]`` (h_p, w_p, l_p) and
optionally ``[hysteresis]`` with ``preset = "<name>"`` naming
``config/hysteresis/<name>.toml`` (``"none"`` or no table: linear plant).  A
hysteresis preset has ``[hysteresis]`` with ``beta`` and ``e_rc`` lists and an
optional ``gamma``.  Every error names the file and the offending field; every
invalid value, wrong type included, is a ValueError (hence the TRY004 noqa marks).
"""

from __future__ import annotations

import os
import re
from pathlib import Path
from typing import Any

from piezoctl_core.config import config_dir, load_toml
from piezoctl_core.plant import PARAM_RULES, PlantParams, check_param

from .hysteresis import MRCModel

__all__ = [
    "list_plants",
    "load_hysteresis",
    "load_plant",
    "plant_path",
]

_PLANT_FIELDS = ("m", "g", "k", "k1", "k2", "k3", "L", "R", "phi_l")
_PATCH_FIELDS = ("h_p", "w_p", "l_p")
_NAME_RE = re.compile(r"^[A-Za-z0-9_.-]+$")


def _display(path: Path) -> str:
    """Path as shown in messages: relative to the repo root when inside it."""
    try:
        root = config_dir().parent
        return str(path.resolve().relative_to(root))
    except (FileNotFoundError, ValueError):
        return str(path)


def _is_path(name_or_path: str | os.PathLike[str]) -> bool:
    s = os.fspath(name_or_path)
    return isinstance(name_or_path, os.PathLike) or s.endswith(".toml") or "/" in s or os.sep in s


def _resolve(name_or_path: str | os.PathLike[str], kind: str) -> Path:
    if _is_path(name_or_path):
        return Path(name_or_path)
    name = str(name_or_path)
    if not _NAME_RE.match(name):
        raise ValueError(f"invalid {kind} preset name {name!r}")
    return config_dir() / kind / f"{name}.toml"


def plant_path(name_or_path: str | os.PathLike[str]) -> Path:
    """Path of a plant preset given its name (``"paper"``) or a path."""
    return _resolve(name_or_path, "plants")


def list_plants() -> list[str]:
    """Names of the plant presets in ``config/plants``."""
    return sorted(p.stem for p in (config_dir() / "plants").glob("*.toml"))


def _read_toml(path: Path) -> dict[str, Any]:
    shown = _display(path)
    if not path.is_file():
        raise FileNotFoundError(f"{shown}: no such preset file")
    # the one reader (piezoctl_core.config): size, UTF-8, syntax, nesting, float32 range
    return load_toml(shown if Path(shown).is_file() else path)


def _table(data: dict[str, Any], name: str, shown: str, required: bool = True) -> dict | None:
    t = data.get(name)
    if t is None:
        if required:
            raise ValueError(f"{shown}: missing table [{name}]")
        return None
    if not isinstance(t, dict):
        raise ValueError(f"{shown}: field {name}: must be a table, got {t!r}")  # noqa: TRY004
    return t


def _check_keys(table: dict, tname: str, allowed: tuple[str, ...], shown: str) -> None:
    for key in table:
        if key not in allowed:
            raise ValueError(f"{shown}: field {tname}.{key}: unknown field "
                             f"(allowed: {', '.join(allowed)})")


def _fields(table: dict, tname: str, names: tuple[str, ...], shown: str) -> dict[str, float]:
    out: dict[str, float] = {}
    for n in names:
        if n not in table:
            raise ValueError(f"{shown}: field {tname}.{n}: missing")
        try:
            out[n] = check_param(f"field {tname}.{n}", table[n], PARAM_RULES[n])
        except ValueError as exc:
            raise ValueError(f"{shown}: {exc}") from None
    return out


def load_hysteresis(name_or_path: str | os.PathLike[str],
                    patch: dict[str, float] | PlantParams) -> MRCModel:
    """Load ``config/hysteresis/<name>.toml`` (or a path) as an MRCModel.

    Parameters
    ----------
    name_or_path : str or path-like
        Preset name or path of a ``.toml`` file.
    patch : dict or PlantParams
        Patch geometry ``h_p, w_p, l_p`` (m).

    Returns
    -------
    MRCModel
    """
    path = _resolve(name_or_path, "hysteresis")
    shown = _display(path)
    data = _read_toml(path)
    t = _table(data, "hysteresis", shown)
    _check_keys(t, "hysteresis", ("name", "description", "beta", "e_rc", "gamma"), shown)
    for key in ("beta", "e_rc"):
        if key not in t:
            raise ValueError(f"{shown}: field hysteresis.{key}: missing")
        if not isinstance(t[key], list):
            raise ValueError(f"{shown}: field hysteresis.{key}: must be a list of numbers, "  # noqa: TRY004
                             f"got {t[key]!r}")
    for key in ("beta", "e_rc", "gamma"):
        vals = t.get(key, [])
        for i, v in enumerate(vals if isinstance(vals, list) else [vals]):
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                idx = f"[{i}]" if isinstance(vals, list) else ""
                raise ValueError(f"{shown}: field hysteresis.{key}{idx}: must be a number, got {v!r}")  # noqa: TRY004
    if isinstance(patch, PlantParams):
        patch = {"h_p": patch.h_p, "w_p": patch.w_p, "l_p": patch.l_p}
    try:
        return MRCModel.from_preset(t, patch)
    except ValueError as exc:
        raise ValueError(f"{shown}: field hysteresis.{exc}") from None


def load_plant(name_or_path: str | os.PathLike[str]) -> tuple[PlantParams, MRCModel | None]:
    """Load a plant preset and the hysteresis preset it names.

    Parameters
    ----------
    name_or_path : str or path-like
        ``"paper"``, ``"euler_bernoulli"``, ... (``config/plants/<name>.toml``) or a
        path to a ``.toml`` file.

    Returns
    -------
    params : PlantParams
    hysteresis : MRCModel or None
        None if the preset has no ``[hysteresis]`` table or ``preset = "none"``.

    Raises
    ------
    FileNotFoundError
        The preset file (or the hysteresis preset it names) does not exist.
    ValueError
        Invalid TOML or an invalid/missing field, e.g.
        ``config/plants/x.toml: field plant.m: must be a positive finite number, got -1``.
    """
    path = plant_path(name_or_path)
    shown = _display(path)
    data = _read_toml(path)
    for key in data:
        if key not in ("plant", "patch", "hysteresis"):
            raise ValueError(f"{shown}: field {key}: unknown table (allowed: plant, patch, hysteresis)")
    plant_t = _table(data, "plant", shown)
    patch_t = _table(data, "patch", shown)
    _check_keys(plant_t, "plant", ("name", "description", *_PLANT_FIELDS), shown)
    _check_keys(patch_t, "patch", _PATCH_FIELDS, shown)
    vals = _fields(plant_t, "plant", _PLANT_FIELDS, shown)
    vals.update(_fields(patch_t, "patch", _PATCH_FIELDS, shown))
    params = PlantParams(**vals)
    hyst_t = _table(data, "hysteresis", shown, required=False)
    if hyst_t is None:
        return params, None
    _check_keys(hyst_t, "hysteresis", ("preset",), shown)
    preset = hyst_t.get("preset")
    if not isinstance(preset, str) or not preset:
        raise ValueError(f"{shown}: field hysteresis.preset: must be a preset name or "
                         f"'none', got {preset!r}")
    if preset == "none":
        return params, None
    if _is_path(preset):  # relative paths are relative to the plant file
        ref = Path(preset)
        preset_path: str | Path = ref if ref.is_absolute() else path.parent / ref
    else:
        # prefer the hysteresis/ directory beside the plant file's plants/ directory,
        # so a config tree elsewhere (tests, experiments) is self-contained
        sibling = path.parent.parent / "hysteresis" / f"{preset}.toml"
        preset_path = sibling if sibling.is_file() else preset
    try:
        hyst = load_hysteresis(preset_path, params)
    except FileNotFoundError as exc:
        raise FileNotFoundError(f"{shown}: field hysteresis.preset = {preset!r}: {exc}") from None
    return params, hyst
