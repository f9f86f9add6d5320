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


#: The experiment's ``controller_overrides`` every engine accepts, with their types.
OVERRIDES = {"use_fhat": bool, "antiwindup": bool, "u_limit": float, "drive": dict}

#: Largest |lambda| * h of the plant's fastest mode for the emulator's fixed-step RK4
#: (its stability limit is ~2.8 on the real and imaginary axes): beyond it a simulated
#: divergence would be the integrator's, not the loop's.
RK4_LIMIT = 2.5


def check_plant(name_or_path: str | Path, Ts: float | None = None, substeps: int = 4,
                margin: float = 1.0) -> tuple[Any, Any]:
    """Load a plant preset (and the hysteresis preset it names) as the emulator does.

    Parameters
    ----------
    name_or_path : str or Path
        Preset name or path.
    Ts : float, optional
        Control period the plant will be simulated at: its fastest linearized mode must
        be resolved by the RK4 sub-step ``Ts / substeps`` (``|lambda| h <= 2.5 / margin``).
    substeps : int
        RK4 sub-steps per period.
    margin : float
        Safety factor on the bound (robust perturbs the parameters by ±rel).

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
        params, hyst = load_plant(path)
    except (ValueError, FileNotFoundError) as exc:
        raise _wrap(exc, path) from None
    _check_modes(path, params, hyst, Ts, substeps, margin)
    return params, hyst


def _check_modes(path: Path, params: Any, hyst: Any, Ts: float | None, substeps: int,
                 margin: float) -> None:
    import numpy as np
    from piezoctl_emulator.plant import Plant

    with np.errstate(all="ignore"):
        A, _, _ = Plant(params, hyst.copy() if hyst is not None else None,
                        Ts=Ts or 1e-4, substeps=substeps).linearized()
        eig = np.linalg.eigvals(A) if np.all(np.isfinite(A)) else np.array([np.inf])
    fastest = float(np.max(np.abs(eig)))
    if not np.isfinite(fastest):
        raise ConfigError(path, None, "the plant's linear model (eq. 10) is not finite: "
                          "the parameters are out of any physical range")
    if Ts is not None and fastest * Ts / substeps * margin > RK4_LIMIT:
        raise ConfigError(path, None, f"its fastest mode, {fastest:.3g} rad/s, is too fast for "
                          f"the emulator's RK4 at rate_hz = {1 / Ts:g} with {substeps} substeps "
                          f"(|lambda| Ts/substeps = {fastest * Ts / substeps:.3g}, at most "
                          f"{RK4_LIMIT / margin:g}): raise rate_hz or [emulator] substeps")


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
    from piezoctl.laws.controller import load_controller

    try:
        path = resolve_preset("controllers", name_or_path)
    except FileNotFoundError as exc:
        raise ConfigError(str(name_or_path), None, str(exc)) from None
    try:
        return load_controller(path, Ts, precision, overrides)
    except (ValueError, FileNotFoundError) as exc:
        raise _wrap(exc, path) from None


def check_observer(name_or_path: str | Path, Ts: float, precision: str = "f64",
                   plant_checked: Path | None = None) -> Any:
    """Design the observer a preset describes and initialise it in C.

    Parameters
    ----------
    name_or_path : str or Path
        Observer preset name or path.
    Ts : float
        Sample time [s].
    precision : {"f64", "f32"}
    plant_checked : Path, optional
        A plant file already checked (:func:`check_plant`): the observer's own plant is
        not loaded again when it is that file.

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
    import warnings

    import numpy as np

    cfg = ObserverConfig.from_toml(path)
    if plant_checked is None or resolved_file("plants", cfg.plant) != plant_checked:
        check_plant(cfg.plant)
    try:
        with warnings.catch_warnings(), np.errstate(all="ignore"):
            warnings.simplefilter("ignore")  # a failing design's numeric warnings: not news
            return Observer(cfg.design(Ts), precision=precision)
    except (ValueError, FileNotFoundError, ArithmeticError, np.linalg.LinAlgError) as exc:
        raise _wrap(exc, path) from None


def resolved_file(kind: str, name: str | Path) -> Path | None:
    """The absolute file of a preset, None when there is none (its loader reports it).

    Parameters
    ----------
    kind : str
        The preset folder (``"plants"``, ``"observers"``, ...).
    name : str or Path
        Preset name or path.
    """
    try:
        return resolve_preset(kind, name).resolve()
    except (FileNotFoundError, OSError):
        return None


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

    check_overrides(exp, OVERRIDES)
    check_plant(exp.plant, exp.Ts, exp.substeps)
    check_controller(exp.controller, exp.Ts, exp.precision, exp.controller_overrides)
    obs = observer or exp.observer
    if obs is not None:
        check_observer(obs, exp.Ts, exp.precision)
    try:
        make_disturbance(exp.disturbance, exp.Ts)
    except ValueError as exc:
        raise ConfigError(exp.source, "disturbance", str(exc)) from None


def design_rate_warning(exp: Experiment) -> str | None:
    """The warning for an experiment whose rate is not the one its controller was designed
    and checked for (the controller's ``[checked] rate_hz``, written by ``piezoctl design``),
    or whose ``[emulator] command_delay`` is not the checked one (``[checked]
    command_delay``, absent = 0); None when they agree or the controller records no rate.

    Parameters
    ----------
    exp : Experiment

    Returns
    -------
    str or None
    """
    from piezoctl.laws.controller import design_record

    try:
        rec = design_record(exp.controller)
    except (ConfigError, OSError):
        return None  # the controller's own check reports it
    rate = rec.get("rate_hz")
    if rate is None:
        return None
    if abs(float(rate) - exp.rate_hz) > 1e-9 * exp.rate_hz:
        return (f"warning: controller {exp.controller!r} was designed and checked for "
                f"{float(rate):g} Hz, this experiment runs at {exp.rate_hz:g} Hz (check it "
                f"with `piezoctl design ... --rate {exp.rate_hz:g}` or `piezoctl robust`)")
    delay = int(rec.get("command_delay", 0))
    if delay != exp.command_delay:
        return (f"warning: controller {exp.controller!r} was checked with a command delay of "
                f"{delay} period(s), this experiment models {exp.command_delay} (check it "
                f"with `piezoctl robust ... --delay {exp.command_delay}`)")
    return None


def warn_design_rate(exp: Experiment) -> None:
    """Print :func:`design_rate_warning` to stderr, if any."""
    import sys

    msg = design_rate_warning(exp)
    if msg:
        print(f"piezoctl: {msg}", file=sys.stderr)
