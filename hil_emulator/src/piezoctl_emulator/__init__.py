"""piezoctl plant emulator: beam + piezo patch + RL shunt with MRC hysteresis.

Public API
----------
MRCModel
    Maxwell resistive capacitor hysteresis f(Q) (eq. 3).
Plant
    RK4/zero-order-hold emulation of eq. (8) (coefficients: :class:`piezoctl_core.plant.PlantParams`).
NoDisturbance, StepDisturbance, GaussianDisturbance, make_disturbance
    Generalized disturbance force generators.
load_plant, load_hysteresis
    Presets from the repository's ``config/`` directory (found by
    :func:`piezoctl_core.config.config_dir`).
"""

from .disturbance import (
    GaussianDisturbance,
    NoDisturbance,
    StepDisturbance,
    make_disturbance,
)
from .hysteresis import MRCModel
from .plant import Plant
from .presets import load_hysteresis, load_plant

__all__ = [
    "GaussianDisturbance",
    "MRCModel",
    "NoDisturbance",
    "Plant",
    "StepDisturbance",
    "load_hysteresis",
    "load_plant",
    "make_disturbance",
]

__version__ = "0.1.0"
