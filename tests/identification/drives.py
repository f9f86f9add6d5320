"""Test helpers shared by the identification tests: an open-loop drive experiment, the
true combinations, the closed-loop step on the true plant."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
from piezoctl.engines.sim import simulate
from piezoctl_core.experiment import Experiment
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


def step_errors_on_the_true_plant(ctrl: Path, skip: int = 0) -> dict[str, tuple[float, float]]:
    """The paper's 10 um step (2 s, no disturbance) on the true plant euler_bernoulli with
    ``ctrl`` (designed on an identified plant) and with the true plant's own design
    ``icsmc_euler_bernoulli``; asserts |u| <= 80 V.

    Returns ``{"identified": (peak, rms), "true": (peak, rms)}`` of the tracking error
    (the peak from sample ``skip`` on)."""
    base = Experiment.load("paper_step_disturbance")
    errs = {}
    for name, c in (("identified", str(ctrl)), ("true", "icsmc_euler_bernoulli")):
        exp = replace(base, plant="euler_bernoulli", controller=c, duration=2.0,
                      disturbance={"kind": "none"})
        res = simulate(exp)
        e = res.log["r"] - res.log["y"]
        assert np.max(np.abs(res.log["u"])) <= 80.0
        errs[name] = (float(np.max(np.abs(e[skip:]))), float(np.sqrt(np.mean(e**2))))
    return errs
