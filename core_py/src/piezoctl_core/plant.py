"""Plant description shared by the host and the emulator: the coefficients of eq. (8)
of the paper plus the patch geometry, with one validation rule per parameter.

::

    m*q'' + g*q' + k*q + k1*Q           = F_m     (8a)
    L*Q'' + R*Q' + k2*Q + k3*q + f(Q)   = V       (8b)
"""

from __future__ import annotations

import math
import numbers
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from .config import ConfigError, check_keys, is_path, load_toml, preset_path, shown_path
from .schema import PLANT_FILE_SCHEMA

if TYPE_CHECKING:  # numpy is imported where the matrices are built (the loader needs none)
    import numpy as np

__all__ = [
    "MODE_FIELDS",
    "PARAM_RULES",
    "PATCH_FIELDS",
    "PLANT_FIELDS",
    "Mode",
    "PlantParams",
    "check_param",
    "display_path",
    "load_plant_params",
    "read_preset",
]

#: ``[plant]`` coefficients of eq. (8) and ``[patch]`` geometry, in file order.
PLANT_FIELDS: tuple[str, ...] = ("m", "g", "k", "k1", "k2", "k3", "L", "R", "phi_l")
PATCH_FIELDS: tuple[str, ...] = ("h_p", "w_p", "l_p")
#: ``[modes]`` lists of a multi-mode plant (one entry per higher bending mode, mode 2 first).
MODE_FIELDS: tuple[str, ...] = ("m", "g", "k", "k1", "k3", "phi_l")
#: Most bending modes a plant may have in all ([plant] is mode 1): PZ_EMU_MODES_MAX of the C plant.
MODES_MAX = 8

# Allowed ranges of each parameter: "pos" > 0, "nonneg" >= 0, "nonzero" != 0,
# "finite" any finite value.  Used by every loader so file errors match.
PARAM_RULES: dict[str, str] = {
    "m": "pos", "g": "nonneg", "k": "pos", "k1": "finite", "k2": "nonneg",
    "k3": "finite", "L": "pos", "R": "nonneg", "phi_l": "nonzero",
    "h_p": "pos", "w_p": "pos", "l_p": "pos",
}

#: The rules of a higher mode's coefficients (a mode may have a node at the tip: phi_l = 0).
MODE_RULES: dict[str, str] = {"m": "pos", "g": "nonneg", "k": "pos", "k1": "finite",
                              "k3": "finite", "phi_l": "finite"}

_RULE_TEXT = {
    "pos": "must be a positive finite number",
    "nonneg": "must be a finite number >= 0",
    "nonzero": "must be a finite nonzero number",
    "finite": "must be a finite number",
}


def check_param(name: str, value: Any, rule: str) -> float:
    """Validate one parameter and return it as float.

    Parameters
    ----------
    name : str
        Name used in the error message.
    value : Any
        Value to check (bool is rejected even though it is an int).
    rule : {"pos", "nonneg", "nonzero", "finite"}
        Allowed range.

    Raises
    ------
    ValueError
        ``"<name>: <rule text>, got <value>"``.
    """
    v = _checked(value, rule)
    if v is None:
        raise ValueError(f"{name}: {_RULE_TEXT[rule]}, got {value!r}")
    return v


def _checked(value: Any, rule: str) -> float | None:
    """``value`` as float if it satisfies ``rule``, else None (numpy scalars included)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        return None
    v = float(value)
    if not math.isfinite(v):
        return None
    if (rule == "pos" and v <= 0.0) or (rule == "nonneg" and v < 0.0) or \
            (rule == "nonzero" and v == 0.0):
        return None
    return v


@dataclass(frozen=True)
class Mode:
    """A higher bending mode i >= 2 of a multi-mode beam (SI units): its own eq. (8a)
    ``m_i q_i'' + g_i q_i' + k_i q_i + k1_i Q = F_i`` and its term ``k3_i q_i`` in eq. (8b);
    the tip is ``sum_i phi_l_i q_i``.

    Parameters
    ----------
    m, g, k : float
        Modal mass (kg), damping (N*s/m) and stiffness (N/m) of the mode.
    k1, k3 : float
        Its couplings with the charge (N/C, V/m): the patch's curvature integral of the mode.
    phi_l : float
        The mode shape at the tip.
    """

    m: float
    g: float
    k: float
    k1: float
    k3: float
    phi_l: float

    def __post_init__(self) -> None:
        for name, rule in MODE_RULES.items():
            object.__setattr__(self, name, check_param(name, getattr(self, name), rule))

    @property
    def natural_frequency_hz(self) -> float:
        """Uncoupled natural frequency ``sqrt(k/m)/(2*pi)`` in Hz."""
        return math.sqrt(self.k / self.m) / (2.0 * math.pi)


@dataclass(frozen=True)
class PlantParams:
    """Coefficients of eq. (8) plus the patch geometry (SI units): the one plant class of
    the design tools, the controllers, the observer, the robustness analysis and the
    emulator. Every number is checked against :data:`PARAM_RULES` on construction.

    Parameters
    ----------
    m, g, k : float
        Modal mass (kg), damping (N*s/m) and stiffness (N/m).
    k1 : float
        Coupling of the charge into the mechanical equation (N/C).
    k2 : float
        Inverse patch capacitance (V/C), including any linear MRC element folded in.
    k3 : float
        Coupling of q into the electrical equation (V/m).
    L, R : float
        Shunt inductance (H) and resistance (ohm).
    phi_l : float
        Mode shape at the tip: ``y = phi_l * q``.
    h_p, w_p, l_p : float
        Patch thickness, width and length (m); ``D = Q/(w_p*l_p)``.
    name : str, optional
        How a controller preset names it (``nominal_plant``).
    hysteresis_preset : str or None, optional
        The file's ``[hysteresis] preset``.
    source : str, optional
        The file it was read from.
    modes : tuple of Mode, optional
        The higher bending modes (``[modes]`` of the file; empty: the single-mode plant).
        The emulator integrates them; :meth:`linear_model`, the design model, is mode 1
        only (:func:`piezoctl_core.plant_model.modal_linear_model` is the whole beam).
    """

    m: float
    g: float
    k: float
    k1: float
    k2: float
    k3: float
    L: float
    R: float
    phi_l: float
    h_p: float
    w_p: float
    l_p: float
    #: How a controller preset names this plant (``nominal_plant``): the preset name, or
    #: the resolved path of a file given by path.
    name: str = field(default="plant", compare=False)
    #: The ``[hysteresis] preset`` as written in the file; None without that table.
    hysteresis_preset: str | None = field(default=None, compare=False)
    #: The file it was read from ("" if built in code).
    source: str = field(default="", compare=False)
    #: The higher bending modes (mode 2, 3, ...); () for the single-mode plant.
    modes: tuple[Mode, ...] = ()

    def __post_init__(self) -> None:
        for name in PARAM_RULES:
            object.__setattr__(self, name, check_param(name, getattr(self, name), PARAM_RULES[name]))
        modes = tuple(self.modes)
        if not all(isinstance(md, Mode) for md in modes):
            raise TypeError("modes: must be Mode instances")
        if len(modes) + 1 > MODES_MAX:
            raise ValueError(f"modes: at most {MODES_MAX - 1} higher modes, got {len(modes)}")
        object.__setattr__(self, "modes", modes)

    @property
    def n_modes(self) -> int:
        """Bending modes in all (1 + the higher modes)."""
        return 1 + len(self.modes)

    @classmethod
    def from_preset(cls, name_or_path: str | os.PathLike[str]) -> PlantParams:
        """Read a plant preset; see :func:`load_plant_params`.

        Parameters
        ----------
        name_or_path : str or path-like
            Preset name (``"paper"``) or path to a plant TOML.

        Returns
        -------
        PlantParams
        """
        return load_plant_params(name_or_path)

    @property
    def area(self) -> float:
        """Electrode area ``w_p * l_p`` (m^2)."""
        return self.w_p * self.l_p

    @property
    def natural_frequency_hz(self) -> float:
        """Uncoupled mechanical natural frequency ``sqrt(k/m)/(2*pi)`` in Hz."""
        return math.sqrt(self.k / self.m) / (2.0 * math.pi)

    def linear_model(self, k2_extra: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``A, B, D`` of eq. (10); see :func:`piezoctl_core.plant_model.linear_model`.

        Parameters
        ----------
        k2_extra : float, optional
            Added to ``k2`` (a hysteresis slope ``dF/dQ``), default 0.

        Returns
        -------
        A, B, D : numpy.ndarray
        """
        from .plant_model import linear_model

        return linear_model(self, k2_extra)

    def hysteresis_ref(self) -> str | Path | None:
        """The hysteresis preset this plant names, as :func:`piezoctl_core.config.preset_path` takes it.

        Returns
        -------
        str or pathlib.Path or None
            None for ``preset = "none"`` or no ``[hysteresis]`` table. A relative path is
            relative to the plant file; a name prefers the ``hysteresis/`` folder beside
            the plant file's folder, so a config tree elsewhere is self-contained.
        """
        preset = self.hysteresis_preset
        if preset is None or preset == "none":
            return None
        plant_dir = Path(self.source).parent if self.source else None
        if is_path(preset):
            ref = Path(preset)
            return ref if ref.is_absolute() or plant_dir is None else plant_dir / ref
        if plant_dir is not None:
            sibling = plant_dir.parent / "hysteresis" / f"{preset}.toml"
            if sibling.is_file():
                return sibling
        return preset


# ------------------------------------------------------------------------ loading


def display_path(path: str | os.PathLike[str]) -> str:
    """A path as error messages show it (:func:`piezoctl_core.config.shown_path`): as the
    user gave it, a preset inside the working directory relative to it.

    Parameters
    ----------
    path : str or path-like

    Returns
    -------
    str
    """
    return shown_path(path)


def read_preset(path: Path) -> dict[str, Any]:
    """Parse a preset file (:func:`piezoctl_core.config.load_toml`), errors naming it as
    :func:`display_path` shows it.

    Parameters
    ----------
    path : pathlib.Path

    Returns
    -------
    dict

    Raises
    ------
    FileNotFoundError
        ``"<file>: no such preset file"``.
    ConfigError
        Unreadable or invalid TOML.
    """
    shown = display_path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{shown}: no such preset file")
    try:
        return load_toml(path)
    except ConfigError as exc:
        err = ConfigError(shown, None, str(exc)[len(exc.path) + 2:])
        err.field = exc.field
        raise err from None


def _sub(data: dict[str, Any], name: str, shown: str, allowed: tuple[str, ...],
         required: bool = True) -> dict[str, Any] | None:
    t = data.get(name)
    if t is None:
        if required:
            raise ConfigError(shown, None, f"missing table [{name}]")
        return None
    if not isinstance(t, dict):
        raise ConfigError(shown, name, f"must be a table, got {t!r}")
    check_keys(t, shown, dict.fromkeys(allowed), f"{name}.")
    return t


def _numbers(table: dict[str, Any], tname: str, names: tuple[str, ...],
             shown: str) -> dict[str, float]:
    out: dict[str, float] = {}
    for n in names:
        if n not in table:
            raise ConfigError(shown, f"{tname}.{n}", "missing")
        v = _checked(table[n], PARAM_RULES[n])
        if v is None:
            raise ConfigError(shown, f"{tname}.{n}",
                              f"{_RULE_TEXT[PARAM_RULES[n]]}, got {table[n]!r}")
        out[n] = v
    return out


def load_plant_params(name_or_path: str | os.PathLike[str]) -> PlantParams:
    """Read and validate a plant preset: the one loader of ``config/plants/*.toml``.

    The file has ``[plant]`` (the coefficients of eq. 8, optional ``name`` and
    ``description``), ``[patch]`` (``h_p, w_p, l_p``) and optionally ``[hysteresis]``
    with ``preset`` (a hysteresis preset name, a path relative to the plant file, or
    ``"none"``). Each number follows :data:`PARAM_RULES`.

    Parameters
    ----------
    name_or_path : str or path-like
        Preset name (``"paper"``: ``config/plants/paper.toml``) or a path.

    Returns
    -------
    PlantParams
        With ``name`` (the preset name, or the resolved path for a path),
        ``hysteresis_preset`` and ``source`` filled in.

    Raises
    ------
    FileNotFoundError
        No such preset file.
    ConfigError
        Invalid TOML or an invalid, missing or unknown field, e.g.
        ``config/plants/x.toml: field plant.m: must be a positive finite number, got -1``.
    """
    path = preset_path("plants", name_or_path)
    shown = display_path(path)
    data = read_preset(path)
    check_keys(data, shown, PLANT_FILE_SCHEMA)
    plant_t = _sub(data, "plant", shown, ("name", "description", *PLANT_FIELDS))
    patch_t = _sub(data, "patch", shown, PATCH_FIELDS)
    vals = _numbers(plant_t, "plant", PLANT_FIELDS, shown)
    vals.update(_numbers(patch_t, "patch", PATCH_FIELDS, shown))
    modes = _modes(data.get("modes"), shown)
    hyst_t = _sub(data, "hysteresis", shown, ("preset",), required=False)
    preset = None
    if hyst_t is not None:
        preset = hyst_t.get("preset")
        if not isinstance(preset, str) or not preset:
            raise ConfigError(shown, "hysteresis.preset",
                              f"must be a preset name or 'none', got {preset!r}")
    # a preset given by name is written back by name; a path stays a (resolved) path
    name = str(path.resolve()) if is_path(name_or_path) else os.fspath(name_or_path)
    return PlantParams(**vals, name=name, hysteresis_preset=preset, source=str(path),
                       modes=modes)


def _modes(t: Any, shown: str) -> tuple[Mode, ...]:
    """The ``[modes]`` table (lists of :data:`MODE_FIELDS`, one entry per higher mode)."""
    if t is None:
        return ()
    if not isinstance(t, dict):
        raise ConfigError(shown, "modes", f"must be a table, got {t!r}")
    n = None
    for f in MODE_FIELDS:
        v = t.get(f)
        if v is None:
            raise ConfigError(shown, f"modes.{f}", "missing")
        if not isinstance(v, list) or not v:
            raise ConfigError(shown, f"modes.{f}", f"must be a non-empty list of numbers "
                              f"(one per higher mode), got {v!r}")
        if n is not None and len(v) != n:
            raise ConfigError(shown, f"modes.{f}", f"must have {n} entries like modes.m, "
                              f"got {len(v)}")
        n = len(v)
        for i, x in enumerate(v):
            if _checked(x, MODE_RULES[f]) is None:
                raise ConfigError(shown, f"modes.{f}[{i}]",
                                  f"{_RULE_TEXT[MODE_RULES[f]]}, got {x!r}")
    assert n is not None
    if n + 1 > MODES_MAX:
        raise ConfigError(shown, "modes.m", f"at most {MODES_MAX - 1} higher modes, got {n}")
    return tuple(Mode(**{f: float(t[f][i]) for f in MODE_FIELDS}) for i in range(n))
