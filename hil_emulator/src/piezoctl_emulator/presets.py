"""Load plant and hysteresis presets from the repository's ``config/`` directory.

The plant file itself is read by the one loader, :func:`piezoctl_core.plant.load_plant_params`
(``[plant]``, ``[patch]``, ``[hysteresis] preset``). This module adds the emulator's own
hysteresis model: a hysteresis preset has ``[hysteresis]`` with ``beta`` and ``e_rc``
lists and an optional ``gamma``, read into an :class:`~piezoctl_emulator.hysteresis.MRCModel`
(independent of the C estimator, which the emulator is there to test). Every error names
the file and the offending field; every invalid value, wrong type included, is a
ValueError (hence the TRY004 noqa marks).
"""

from __future__ import annotations

import os

from piezoctl_core.config import ConfigError, check_keys, preset_path
from piezoctl_core.plant import PlantParams, display_path, read_preset

from .bouc_wen import BoucWenModel
from .hysteresis import MRCModel
from .prandtl_ishlinskii import PIModel

__all__ = ["HYSTERESIS_KINDS", "load_hysteresis", "load_plant"]

#: ``kind`` of a hysteresis preset -> (model class, its fields: numbers or lists of numbers,
#: None for a required field). MRC's own validation stays in :func:`load_hysteresis`.
HYSTERESIS_KINDS: dict[str, tuple[type, dict[str, object]]] = {
    "bouc_wen": (BoucWenModel, {"k_bw": None, "A": None, "beta": None, "gamma": None,
                                "n": 1.0}),
    "prandtl_ishlinskii": (PIModel, {"w0": 0.0, "r": [], "w": []}),
}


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
    path = preset_path("hysteresis", name_or_path)
    shown = display_path(path)
    data = read_preset(path)
    t = data.get("hysteresis")
    if t is None:
        raise ConfigError(shown, "hysteresis", "missing table")
    if not isinstance(t, dict):
        raise ConfigError(shown, "hysteresis", f"must be a table, got {t!r}")
    check_keys(dict.fromkeys(data), shown, {"hysteresis": None})
    if isinstance(patch, PlantParams):
        patch = {"h_p": patch.h_p, "w_p": patch.w_p, "l_p": patch.l_p}
    kind = t.get("kind", "mrc")
    if kind in HYSTERESIS_KINDS:
        return _other_kind(kind, t, patch, shown)
    if kind != "mrc":
        raise ValueError(f"{shown}: field hysteresis.kind: must be one of "
                         f"{', '.join(['mrc', *HYSTERESIS_KINDS])}, got {kind!r}")
    check_keys(t, shown, dict.fromkeys(("name", "description", "kind", "beta", "e_rc", "gamma")),
               "hysteresis.")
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
    try:
        return MRCModel.from_preset(t, patch)
    except ValueError as exc:
        raise ValueError(f"{shown}: field hysteresis.{exc}") from None


def _other_kind(kind: str, t: dict, patch: dict, shown: str) -> BoucWenModel | PIModel:
    """A non-MRC hysteresis table (``kind`` in :data:`HYSTERESIS_KINDS`)."""
    cls, fields = HYSTERESIS_KINDS[kind]
    check_keys(t, shown, dict.fromkeys(("name", "description", "kind", *fields)), "hysteresis.")
    for key, default in fields.items():
        v = t.get(key, default)
        if v is None or (isinstance(default, list) and key not in t):
            raise ValueError(f"{shown}: field hysteresis.{key}: missing")
        if isinstance(default, list) and not isinstance(v, list):
            raise ValueError(f"{shown}: field hysteresis.{key}: must be a list of numbers, "  # noqa: TRY004
                             f"got {v!r}")
        for i, x in enumerate(v if isinstance(default, list) else [v]):
            if isinstance(x, bool) or not isinstance(x, (int, float)):
                idx = f"[{i}]" if isinstance(default, list) else ""
                raise ValueError(f"{shown}: field hysteresis.{key}{idx}: must be a number, "  # noqa: TRY004
                                 f"got {x!r}")
    try:
        return cls.from_preset(t, patch)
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
    params = PlantParams.from_preset(name_or_path)
    ref = params.hysteresis_ref()
    if ref is None:
        return params, None
    try:
        hyst = load_hysteresis(ref, params)
    except FileNotFoundError as exc:
        raise FileNotFoundError(f"{display_path(params.source)}: field hysteresis.preset = "
                                f"{params.hysteresis_preset!r}: {exc}") from None
    return params, hyst
