"""piezoctl plant emulator: beam + piezo patch + RL shunt with MRC hysteresis.

Public API
----------
MRCModel
    Maxwell resistive capacitor hysteresis f(Q) (eq. 3).
PlantParams, Plant
    Coefficients and RK4/zero-order-hold emulation of eq. (8).
NoDisturbance, StepDisturbance, GaussianDisturbance, make_disturbance
    Generalized disturbance force generators.
config_dir, load_plant, load_hysteresis
    Presets from the repository's ``config/`` directory.
"""

from .disturbance import (
    GaussianDisturbance,
    NoDisturbance,
    StepDisturbance,
    make_disturbance,
)
from .hysteresis import MRCModel
from .plant import Plant, PlantParams
from .presets import config_dir, load_hysteresis, load_plant

__all__ = [
    "GaussianDisturbance",
    "MRCModel",
    "NoDisturbance",
    "Plant",
    "PlantParams",
    "StepDisturbance",
    "config_dir",
    "load_hysteresis",
    "load_plant",
    "make_disturbance",
]

__version__ = "0.1.0"
