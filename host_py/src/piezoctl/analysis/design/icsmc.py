"""A whole ICSMC design as the tables of a controller preset, and the TOML file (tomli-w).
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from piezoctl_core.plant import PlantParams

from .bounds import icsmc_bounds
from .manifold import PAPER_ICSMC_POLES, fmt_pole, manifold_coefficients
from .uncertainty import Uncertainty


def _plant_of(plant_preset: str | Path | PlantParams) -> PlantParams:
    if isinstance(plant_preset, PlantParams):
        return plant_preset
    return PlantParams.from_preset(plant_preset)


def design_icsmc(
    plant_preset: str | Path | PlantParams,
    poles: Sequence[complex] = PAPER_ICSMC_POLES,
    lam: float = 1e-5,
    delta: float | Sequence[float] = 0.1,
    delta_d: float = 0.1,
    uncertainty: Uncertainty | None = None,
    *,
    c4: float = 1.0,
    F_m_max: float = 1e-5,
    delta_f_max: float = 0.0,
    name: str = "icsmc_design",
    description: str | None = None,
    hysteresis_preset: str | None = None,
    hysteresis_enabled: bool = True,
    u_limit: float = 80.0,
    antiwindup: bool = True,
) -> dict[str, dict[str, Any]]:
    """A complete ICSMC design as the tables of a controller preset.

    Parameters
    ----------
    plant_preset : str, Path or PlantParams
        Plant preset name (``"paper"``), path to a plant TOML, or a :class:`PlantParams`.
    poles : sequence of 4 complex
        Sliding-mode poles [rad/s].
    lam : float
        Boundary layer thickness lambda of eqs. (22)-(23); > 0.
    delta : float or sequence of 4 float
        delta_1..4 of eq. (22); > 0.
    delta_d : float
        delta_d of eq. (23); > 0.
    uncertainty : Uncertainty, optional
        Parameter box for the bounds (default Section 4.2).
    c4, F_m_max, delta_f_max
        See :func:`manifold_coefficients` and :func:`icsmc_bounds`.
    name, description : str
        ``[controller]`` name and description.
    hysteresis_preset : str, optional
        ``[hysteresis_estimate] preset``; default the plant's ``[hysteresis] preset``.
    hysteresis_enabled : bool
        ``[hysteresis_estimate] enabled``.
    u_limit : float
        ``[output] u_limit`` in V, in (0, 80].
    antiwindup : bool
        ``[output] antiwindup``.

    Returns
    -------
    dict
        ``{"controller": ..., "manifold": ..., "bounds": ..., "gains": ...,
        "hysteresis_estimate": ..., "output": ...}`` -- exactly the schema of
        ``config/controllers/icsmc_paper.toml``; pass it to
        :func:`write_controller_toml`.
    """
    plant = _plant_of(plant_preset)
    d = [float(delta)] * 4 if np.isscalar(delta) else [float(x) for x in delta]  # type: ignore[arg-type]
    if len(d) != 4:
        raise ValueError(f"delta needs 4 entries, got {len(d)}")
    checks = [("lam", lam), ("delta_d", delta_d), *((f"delta[{i}]", x) for i, x in enumerate(d))]
    for label, v in checks:
        if not (math.isfinite(v) and v > 0):
            raise ValueError(f"{label} must be finite and > 0, got {v!r}")
    if not (0 < u_limit <= 80.0):
        raise ValueError(f"u_limit must be in (0, 80] V, got {u_limit!r}")
    c = manifold_coefficients(plant, poles, c4=c4)
    b = icsmc_bounds(plant, c, uncertainty, F_m_max, delta_f_max=delta_f_max)
    pole_txt = ", ".join(fmt_pole(w) for w in poles)
    return {
        "controller": {
            "kind": "icsmc",
            "name": name,
            "description": description
            or f"ICSMC designed by piezoctl design on plant {plant.name!r}, "
            f"poles {{{pole_txt}}} rad/s",
            "nominal_plant": plant.name,
        },
        "manifold": {"c": [float(x) for x in c]},
        "bounds": {
            "alpha_bar": list(b.alpha_bar),
            "alpha_sup": list(b.alpha_sup),
            "beta_bar": b.beta_bar,
            "beta_sup": b.beta_sup,
            "gamma_bar": b.gamma_bar,
            "gamma_sup": b.gamma_sup,
            "gamma_inf": b.gamma_inf,
        },
        "gains": {"lambda": float(lam), "delta": d, "delta_d": float(delta_d)},
        "hysteresis_estimate": {
            "enabled": bool(hysteresis_enabled),
            "preset": hysteresis_preset or plant.hysteresis_preset or "table1",
        },
        "output": {"u_limit": float(u_limit), "antiwindup": bool(antiwindup)},
    }


def _toml_ready(v: Any) -> Any:
    """Numbers as 10-significant-figure floats (a TOML float, never NaN/inf), a Python
    ``int`` (a count such as ``[checked] command_delay``) as a TOML integer, lists, tuples
    and tables element-wise; what :mod:`tomli_w` then writes."""
    if isinstance(v, (bool, str, int)):
        return v
    if isinstance(v, (int, float, np.floating, np.integer)):
        x = float(v)
        if not math.isfinite(x):
            raise ValueError(f"cannot write non-finite number {x!r}")
        return float(f"{x:.10g}")
    if isinstance(v, (list, tuple)):
        return [_toml_ready(x) for x in v]
    if isinstance(v, dict):  # e.g. [checked] box = {m = 0.3, k = 0.3} (--box m=0.3,k=0.3)
        return {str(k): _toml_ready(x) for k, x in v.items()}
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


_HEADER = """\
# ICSMC controller preset written by `piezoctl design` (piezoctl.analysis.design).
# Manifold by pole placement on eq. (31) = eq. (32); bounds by term-by-term interval
# arithmetic over the uncertainty box (docs/decisions/004-design-bounds.md):
# alpha_bar nominal, beta_bar = (sup + inf)/2 with F_m in [0, F_m_max], gamma = L/c4.
"""


def write_controller_toml(path: str | Path, design: dict[str, dict[str, Any]],
                          *, overwrite: bool = False, comment: str | None = None) -> Path:
    """Write a design from :func:`design_icsmc` as a controller TOML.

    Parameters
    ----------
    path : str or Path
        Output file (parent directories are created).
    design : dict
        The tables returned by :func:`design_icsmc`.
    overwrite : bool
        Replace an existing file (default: refuse).
    comment : str, optional
        Extra comment lines for the header.

    Returns
    -------
    Path
        The file written. It is read back with :mod:`tomllib` before returning.

    Raises
    ------
    FileExistsError
        ``path`` exists and ``overwrite`` is false.
    """
    path = Path(path)
    if path.exists() and not overwrite:
        raise FileExistsError(f"{path} exists (pass overwrite=True / --force to replace it)")
    order = ["controller", "manifold", "bounds", "gains", "hysteresis_estimate", "output",
             "feedforward", "checked"]
    unknown = set(design) - set(order)
    if unknown:
        raise ValueError(f"unknown controller tables: {sorted(unknown)}")
    import tomli_w

    head = [_HEADER.rstrip("\n")] + ["# " + ln for ln in (comment or "").splitlines()]
    doc = {table: {k: _toml_ready(v) for k, v in design[table].items()}
           for table in order if table in design}
    text = "\n".join(head) + "\n\n" + tomli_w.dumps(doc)
    tomllib.loads(text)  # never write a file that does not parse
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text, encoding="utf-8")
    return path
