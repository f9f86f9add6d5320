"""Test helper shared by the identification tests: an open-loop drive experiment."""

from __future__ import annotations

from pathlib import Path

from piezoctl_emulator.presets import load_plant


def drive_experiment(tmp: Path, name: str, plant: str, drive: str, duration: float) -> Path:
    """Write ``<name>_drive.toml`` (kind ``open_loop`` with the ``[controller.drive]`` table
    ``drive``) and the experiment ``<name>.toml`` that runs it on ``plant`` for
    ``duration`` s at 10 kHz (zero reference, no disturbance) into ``tmp``.

    Returns the experiment file."""
    (tmp / f"{name}_drive.toml").write_text(
        '[controller]\nkind = "open_loop"\n[controller.drive]\n' + drive)
    exp = tmp / f"{name}.toml"
    exp.write_text(f'[experiment]\nname = "{name}"\nplant = "{plant}"\n'
                   f'controller = "{name}_drive.toml"\nduration = {duration}\n'
                   'rate_hz = 10000.0\n[reference]\nkind = "zero"\n[disturbance]\nkind = "none"\n')
    return exp


def true_combinations(plant: str) -> dict[str, float]:
    """The identifiable combinations of eq. (8) of an emulator plant preset (``k2`` with
    the hysteresis slope at the origin), keyed as ``identify.json`` keys them."""
    p, h = load_plant(plant)
    slope = h.slope_at_origin() if h is not None else 0.0
    return {"g/m": p.g / p.m, "k/m": p.k / p.m, "phi*k1/m": p.phi_l * p.k1 / p.m,
            "L": p.L, "R": p.R, "k2": p.k2 + slope, "k3/phi": p.k3 / p.phi_l}
