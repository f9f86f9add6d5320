"""The design model of a multi-mode beam: mode 1 with the residual modes' static compliance.

``python -m piezoctl.analysis.design.residual PLANT --out FILE`` writes the one-mode plant
preset of :func:`piezoctl_core.plant_model.residual_design_params` for ``PLANT``: the model a
controller preset names as ``nominal_plant`` and ``[feedforward] model``, and an observer
preset as ``plant``, so the feedforward's inverse and the observer have the beam's static
tip per charge (docs/design.md, "Designing for a beam with higher modes").
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from piezoctl_core.plant import PlantParams
from piezoctl_core.plant_model import residual_design_params

from piezoctl.exitcodes import EXIT_CONFIG

__all__ = ["design_plant_toml", "main"]

_PLANT_KEYS = ("m", "g", "k", "k1", "k2", "k3", "L", "R", "phi_l")


def design_plant_toml(plant: str | Path, name: str) -> str:
    """The text of the design-model plant preset of a multi-mode plant.

    Parameters
    ----------
    plant : str or Path
        Plant preset name or file (with a ``[modes]`` table).
    name : str
        The written preset's ``[plant] name``.

    Returns
    -------
    str
        A plant TOML: ``[plant]`` (mode 1 with the corrected ``k1``, ``k3``), ``[patch]``,
        ``[hysteresis]`` as the plant's.

    Raises
    ------
    ValueError
        The plant has no higher modes (its own preset is its design model).
    """
    p = PlantParams.from_preset(plant)
    if not p.modes:
        raise ValueError(f"plant {plant}: has no [modes]: it is its own design model")
    d = residual_design_params(p)
    tip1 = p.phi_l * p.k1 / p.k
    tipd = d.phi_l * d.k1 / d.k
    lines = [
        "# GENERATED FILE - do not edit by hand.  Regenerate with",
        f"#     .venv/bin/python -m piezoctl.analysis.design.residual {p.name} --name {name} "
        f"--out config/plants/{name}.toml",
        f"# The design model of {p.name} (piezoctl_core.plant_model.residual_design_params):",
        f"# mode 1 ({p.natural_frequency_hz:.3f} Hz uncoupled, damping unchanged) with the "
        f"quasi-static (residual)",
        f"# compliance of modes 2..{p.n_modes} folded into its couplings: the static tip per "
        f"charge {tip1:.4f} -> {tipd:.4f} m/C",
        f"# (k1 x {d.k1 / p.k1:.5f}), the static back-coupling k3 k1/k x "
        f"{(d.k3 * d.k1) / (p.k3 * p.k1):.5f} (k3 x {d.k3 / p.k3:.5f}): the whole beam's.",
        "# One mode: the laws, the feedforward's inverse and the observers are built on it;",
        "# above mode 2 it is not the beam (docs/design.md, 'Designing for a beam with higher "
        "modes').",
        "[plant]",
        f'name = "{name}"',
        f'description = "design model of {p.name}: mode 1 + the static compliance of modes '
        f'2..{p.n_modes}"',
    ]
    lines += [f"{k} = {getattr(d, k)!r}" for k in _PLANT_KEYS]
    lines += ["", "[patch]", f"h_p = {d.h_p!r}", f"w_p = {d.w_p!r}", f"l_p = {d.l_p!r}"]
    if d.hysteresis_preset is not None:
        lines += ["", "[hysteresis]", f'preset = "{d.hysteresis_preset}"']
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    """Write the design-model plant preset (the module's command line).

    Parameters
    ----------
    argv : list of str, optional
        ``PLANT [--name NAME] --out FILE``.

    Returns
    -------
    int
        0, or 2 (one line on stderr) for a plant without modes or an unreadable preset.
    """
    ap = argparse.ArgumentParser(prog="python -m piezoctl.analysis.design.residual",
                                 description=__doc__.splitlines()[0])
    ap.add_argument("plant")
    ap.add_argument("--name", default=None, help="[plant] name (default PLANT_design)")
    ap.add_argument("--out", required=True, type=Path)
    a = ap.parse_args(argv)
    name = a.name or f"{Path(a.plant).stem}_design"
    try:
        text = design_plant_toml(a.plant, name)
    except (ValueError, FileNotFoundError) as exc:  # ConfigError is a ValueError
        print(f"piezoctl.analysis.design.residual: error: {exc}", file=sys.stderr)
        return EXIT_CONFIG
    a.out.write_text(text, encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
