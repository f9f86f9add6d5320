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

if TYPE_CHECKING:  # numpy is imported where the matrices are built (the loader needs none)
    import numpy as np

__all__ = [
    "PARAM_RULES",
    "PATCH_FIELDS",
    "PLANT_FIELDS",
    "PlantParams",
    "check_param",
    "display_path",
    "linear_model",
    "load_plant_params",
    "read_preset",
]

#: ``[plant]`` coefficients of eq. (8) and ``[patch]`` geometry, in file order.
PLANT_FIELDS: tuple[str, ...] = ("m", "g", "k", "k1", "k2", "k3", "L", "R", "phi_l")
PATCH_FIELDS: tuple[str, ...] = ("h_p", "w_p", "l_p")

# Allowed ranges of each parameter: "pos" > 0, "nonneg" >= 0, "nonzero" != 0,
# "finite" any finite value.  Used by every loader so file errors match.
PARAM_RULES: dict[str, str] = {
    "m": "pos", "g": "nonneg", "k": "pos", "k1": "finite", "k2": "nonneg",
    "k3": "finite", "L": "pos", "R": "nonneg", "phi_l": "nonzero",
    "h_p": "pos", "w_p": "pos", "l_p": "pos",
}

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

    def __post_init__(self) -> None:
        for name in PARAM_RULES:
            object.__setattr__(self, name, check_param(name, getattr(self, name), PARAM_RULES[name]))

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
        """``A, B, D`` of eq. (10); see :func:`linear_model`.

        Parameters
        ----------
        k2_extra : float, optional
            Added to ``k2`` (a hysteresis slope ``dF/dQ``), default 0.

        Returns
        -------
        A, B, D : numpy.ndarray
        """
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


def linear_model(p: Any, k2_extra: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """State-space matrices of eq. (10) -- the linear part of eq. (8) -- in SI units.

    State ``x = [q, q', Q, Q']``; ``x' = A x + B V + D F_m``.

    Parameters
    ----------
    p : PlantParams
        Or anything with ``m, g, k, k1, k2, k3, L, R``.
    k2_extra : float, optional
        Added to ``k2`` in the Q column (the emulator folds in the hysteresis slope at
        the origin); default 0: the hysteresis is left out (an input f(Q)).

    Returns
    -------
    A : numpy.ndarray, shape (4, 4)
    B : numpy.ndarray, shape (4, 1)
        Input matrix of V, ``[0, 0, 0, 1/L]^T``.
    D : numpy.ndarray, shape (4, 1)
        Input matrix of F_m, ``[0, 1/m, 0, 0]^T``.
    """
    import numpy as np

    k2 = p.k2 + k2_extra
    A = np.array([
        [0.0, 1.0, 0.0, 0.0],
        [-p.k / p.m, -p.g / p.m, -p.k1 / p.m, 0.0],
        [0.0, 0.0, 0.0, 1.0],
        [-p.k3 / p.L, 0.0, -k2 / p.L, -p.R / p.L],
    ])
    B = np.array([[0.0], [0.0], [0.0], [1.0 / p.L]])
    D = np.array([[0.0], [1.0 / p.m], [0.0], [0.0]])
    return A, B, D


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
    check_keys(dict.fromkeys(data), shown, dict.fromkeys(("plant", "patch", "hysteresis")))
    plant_t = _sub(data, "plant", shown, ("name", "description", *PLANT_FIELDS))
    patch_t = _sub(data, "patch", shown, PATCH_FIELDS)
    vals = _numbers(plant_t, "plant", PLANT_FIELDS, shown)
    vals.update(_numbers(patch_t, "patch", PATCH_FIELDS, shown))
    hyst_t = _sub(data, "hysteresis", shown, ("preset",), required=False)
    preset = None
    if hyst_t is not None:
        preset = hyst_t.get("preset")
        if not isinstance(preset, str) or not preset:
            raise ConfigError(shown, "hysteresis.preset",
                              f"must be a preset name or 'none', got {preset!r}")
    # a preset given by name is written back by name; a path stays a (resolved) path
    name = str(path.resolve()) if is_path(name_or_path) else os.fspath(name_or_path)
    return PlantParams(**vals, name=name, hysteresis_preset=preset, source=str(path))
