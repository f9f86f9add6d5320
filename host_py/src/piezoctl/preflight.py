"""Validate every file a command will read before it creates anything.

The config contract: an invalid file ends a command with one line naming the file and the
field, exit 2, no traceback and nothing written. The loaders each validate their own file;
this module runs all of them for a command (experiment, plant, hysteresis, controller with
the C side's own init, observer, disturbance) and turns every loader's error into a
:class:`~piezoctl_core.config.ConfigError`, so the commands can check first and write second.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from piezoctl_core.config import ConfigError, load_toml, resolve_preset
from piezoctl_core.experiment import Experiment


def _wrap(exc: Exception, path: str | Path) -> ConfigError:
    if isinstance(exc, ConfigError):
        return exc
    return ConfigError.from_text(path, str(exc))


def check_plant(name_or_path: str | Path) -> tuple[Any, Any]:
    """Load a plant preset (and the hysteresis preset it names) as the emulator does.

    Parameters
    ----------
    name_or_path : str or Path
        Preset name or path.

    Returns
    -------
    tuple
        ``(PlantParams, MRCModel | None)`` from :func:`piezoctl_emulator.presets.load_plant`.

    Raises
    ------
    ConfigError
        Any invalid or unreadable field, naming the plant or hysteresis file.
    """
    from piezoctl_emulator.presets import load_plant

    try:
        path = resolve_preset("plants", name_or_path)
    except FileNotFoundError as exc:
        raise ConfigError(str(name_or_path), None, str(exc)) from None
    load_toml(path)  # encoding, size, nesting, NaN and float32 range of every number
    try:
        return load_plant(path)
    except (ValueError, FileNotFoundError) as exc:
        raise _wrap(exc, path) from None


def check_controller(name_or_path: str | Path, Ts: float, precision: str = "f64",
                     overrides: Mapping[str, Any] | None = None) -> Any:
    """Build the controller a preset describes, through ``controller_c``'s own init.

    Parameters
    ----------
    name_or_path : str or Path
        Controller preset name or path.
    Ts : float
        Sample time [s].
    precision : {"f64", "f32"}
    overrides : mapping, optional
        Already validated ``controller_overrides``.

    Returns
    -------
    Controller

    Raises
    ------
    ConfigError
        Naming the controller file (or the plant / hysteresis file it names) and the field;
        a C-side rejection names the controller file.
    """
    from piezoctl.controller import load_controller

    try:
        path = resolve_preset("controllers", name_or_path)
    except FileNotFoundError as exc:
        raise ConfigError(str(name_or_path), None, str(exc)) from None
    try:
        return load_controller(path, Ts, precision, overrides)
    except (ValueError, FileNotFoundError) as exc:
        raise _wrap(exc, path) from None


def check_observer(name_or_path: str | Path, Ts: float, precision: str = "f64") -> Any:
    """Design the observer a preset describes and initialise it in C.

    Parameters
    ----------
    name_or_path : str or Path
        Observer preset name or path.
    Ts : float
        Sample time [s].
    precision : {"f64", "f32"}

    Returns
    -------
    Observer

    Raises
    ------
    ConfigError
        Naming the observer file (or its plant file) and the field.
    """
    from piezoctl.observer import Observer, ObserverConfig

    try:
        path = resolve_preset("observers", name_or_path)
    except FileNotFoundError as exc:
        raise ConfigError(str(name_or_path), None, str(exc)) from None
    cfg = ObserverConfig.from_toml(path)
    check_plant(cfg.plant)
    try:
        return Observer(cfg.design(Ts), precision=precision)
    except (ValueError, FileNotFoundError, ArithmeticError) as exc:
        raise _wrap(exc, path) from None


def check_experiment(exp: Experiment, observer: str | None = None) -> None:
    """Everything ``sim`` / ``run`` will load for an experiment, loaded once.

    Parameters
    ----------
    exp : Experiment
        A loaded experiment (its own file is already valid).
    observer : str, optional
        The observer preset when the command uses one other than the experiment's.

    Raises
    ------
    ConfigError
        The first invalid file and field.
    """
    from piezoctl_core.experiment import check_overrides
    from piezoctl_emulator.disturbance import make_disturbance

    from piezoctl.sim import OVERRIDES

    check_overrides(exp, OVERRIDES)
    check_plant(exp.plant)
    check_controller(exp.controller, exp.Ts, exp.precision, exp.controller_overrides)
    obs = observer or exp.observer
    if obs is not None:
        check_observer(obs, exp.Ts, exp.precision)
    try:
        make_disturbance(exp.disturbance, exp.Ts)
    except ValueError as exc:
        raise ConfigError(exp.source, "disturbance", str(exc)) from None
