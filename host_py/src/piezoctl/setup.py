"""One resolved setup, built once: an experiment and its overrides -> :class:`Setup`.

The one path from a file to a run (docs/architecture.md)::

    experiment + overrides ─▶ resolve() ─▶ Setup ─▶ engine ─▶ RunResult

:func:`resolve` loads and validates everything a run needs, once: the plant (and its
hysteresis), the control law with its parameters (built through ``controller_c``'s own
init), the observer (designed and initialised in C), the disturbance, the bench's devices,
the drive, feedforward and learning tables, and the checks the verdict applies. An invalid
file or field is one :class:`~piezoctl_core.config.ConfigError` naming it (the config
contract, :mod:`piezoctl.preflight`), raised before anything is written. Every engine
takes the result: :func:`piezoctl.engines.sim.simulate` (the C batch loop and the Python
reference loop), :func:`piezoctl.engines.runner.run_experiment` (the C and Python host
loops, ``--remote``), :func:`piezoctl.engines.target.run_on_target` and the target's
float32 twin :func:`piezoctl.engines.servo_reference.simulate_servo`.

A Setup holds the law's and the observer's state: it is for one run (resolve again for the
next).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, replace
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np
from piezoctl_core.config import ConfigError
from piezoctl_core.experiment import CONTROLLER_OVERRIDES, Experiment, check_overrides

from piezoctl import preflight
from piezoctl.preflight import OVERRIDES

__all__ = ["OVERRIDES", "Checks", "Setup", "feedforward_table", "resolve"]



@dataclass(frozen=True)
class Checks:
    """What the verdict of a run judges against (:mod:`piezoctl.logs.verdict`).

    Parameters
    ----------
    u_limit : float
        The law's voltage limit [V] (saturated: at it).
    driven : bool
        An open-loop drive (``[controller.drive]``): the u noise is not judged.
    front_end : {"host", "target"}, optional
        The ranges the out of range flag uses (``--front-end``).
    slew_v_per_s : float, optional
        The amplifier's slew rate [V/s] (inf: none).
    """

    u_limit: float
    driven: bool
    front_end: str = "host"
    slew_v_per_s: float = math.inf


@dataclass
class Setup:
    """Everything one run needs, loaded and validated once by :func:`resolve`.

    Parameters
    ----------
    experiment : Experiment
        The experiment (its overrides applied and validated).
    overrides : dict
        What the command line changed (``--set``; dotted key -> value), recorded in
        ``metrics.json``.
    plant : PlantParams
        The plant of eq. (8) (:func:`piezoctl_emulator.presets.load_plant`).
    hysteresis : object or None
        Its hysteresis model (MRC, Bouc-Wen, ...), None without.
    law : Controller
        The control law, built (kind and parameters: ``law.params``).
    observer_name : str or None
        The observer preset, None for full state feedback.
    observer : Observer or None
        The observer, designed and initialised in C, reset.
    disturbance : object
        The disturbance (:func:`piezoctl_emulator.disturbance.make_disturbance`).
    checks : Checks
        What the verdict judges against.
    bench : DeviceConfig, optional
        The bench's devices in the loop (sim: their sensors and amplifier), None: ideal.
    engine : str, optional
        The engine asked for (``"c"`` / ``"python"`` for sim, ``"auto"`` / ``"c"`` /
        ``"python"`` for a host loop); None: the engine's default.
    learning : object, optional
        Unused (None): the engines make the learning of ``[learning]`` per run
        (:func:`piezoctl.engines.learning_host.prepare`: its state is the run's).
    """

    experiment: Experiment
    overrides: dict[str, Any]
    plant: Any
    hysteresis: Any
    law: Any
    observer_name: str | None
    observer: Any
    disturbance: Any
    checks: Checks
    bench: Any = None
    engine: str | None = None
    learning: Any = None

    @cached_property
    def kind(self) -> str:
        """The law's kind: the controller preset's ``[controller] kind``."""
        from piezoctl.laws.controller import controller_kind

        return controller_kind(self.experiment.controller)[1]

    @cached_property
    def feedforward(self) -> np.ndarray | None:
        """The reference feedforward table (n x 5: r_f and its derivatives 1..4 at k Ts),
        None for a law without one (:func:`feedforward_table`)."""
        return feedforward_table(self.law, self.experiment)

    @cached_property
    def drive(self) -> np.ndarray | None:
        """The open-loop drive ``w(k Ts)`` of every sample, None without one."""
        from piezoctl.engines.batch import drive_series

        if not getattr(self.law, "driven", False):
            return None
        return drive_series(self.law, self.experiment.n_steps)


def feedforward_table(ctrl: Any, exp: Experiment) -> np.ndarray | None:
    """The feedforward reference of a feedforward ICSMC (kind ``icsmc_ff``) for the run.

    Binds ``exp.reference`` to ``ctrl`` and returns r_f and its derivatives 1..4 at
    ``k Ts`` for every sample (:func:`piezoctl.laws.ffref.feedforward_series`: the numbers
    ``piezoctl sim`` gives the controller), so both loops read row k for sample k, also
    the newest sample after a real-time gap.

    Parameters
    ----------
    ctrl : Controller
        The loaded controller.
    exp : Experiment
        The experiment (reference, ``n_steps``).

    Returns
    -------
    ndarray, shape (n_steps, 5) or None
        None for a controller without a reference feedforward.
    """
    series = getattr(ctrl, "feedforward_series", None)
    if series is None:
        return None
    ctrl.set_reference(exp.reference)
    return series(exp.n_steps)


_MISSING = object()


def _experiment(experiment: Experiment | str | Path,
                overrides: Mapping[str, Any]) -> Experiment:
    if not isinstance(experiment, Experiment):
        return Experiment.load(experiment, dict(overrides))
    norm = {(CONTROLLER_OVERRIDES + k[len("controller."):] if k.startswith("controller.")
             else k): v for k, v in overrides.items()}
    if any(experiment.overrides.get(k, _MISSING) != v for k, v in norm.items()):
        return experiment.with_overrides(dict(overrides))
    return experiment  # loaded with these overrides already


def resolve(experiment: Experiment | str | Path, overrides: Mapping[str, Any] | None = None,
            *, bench: Any = None, observer: str | None = None, loop: str | None = None,
            precision: str | None = None, front_end: str = "host",
            slew_v_per_s: float = math.inf,
            law: Callable[[Experiment], Any] | None = None,
            plant: tuple[Any, Any] | None = None, strict: bool = True) -> Setup:
    """An experiment and its overrides, resolved into the :class:`Setup` of one run.

    Parameters
    ----------
    experiment : Experiment, str or Path
        An experiment, or its preset name / TOML file (loaded with ``overrides``).
    overrides : mapping of str to value, optional
        ``--set`` keys (``{"experiment.duration": 0.5}``): applied before validation
        (:meth:`Experiment.load <piezoctl_core.experiment.Experiment.load>`; an
        Experiment loaded with them already is taken as it is) and recorded.
    bench : DeviceConfig, optional
        The bench's devices in the loop.
    observer : str, optional
        The observer preset, when the run uses another than the experiment's.
    loop : str, optional
        The engine asked for (``sim --engine``, ``run --loop``).
    precision : {"f64", "f32"}, optional
        The controller build (``--precision``), instead of the experiment's.
    front_end : {"host", "target"}, optional
        The ranges the out of range flag judges against.
    slew_v_per_s : float, optional
        The amplifier's slew rate [V/s] the verdict judges against.
    law : callable, optional
        ``law(exp) -> Controller`` instead of the experiment's controller preset (design
        candidates, robustness corners); its own checks are the caller's.
    plant : tuple, optional
        ``(PlantParams, hysteresis | None)`` instead of the experiment's plant preset
        (perturbed plants).
    strict : bool, optional
        True (default, the commands): the whole config contract of :mod:`piezoctl.preflight`
        (every number of the plant file, its fastest mode against the emulator's RK4, the
        observer's own plant). False: the loaders' own validation only (library loops that
        run many variants).

    Returns
    -------
    Setup

    Raises
    ------
    ConfigError
        The first invalid file and field.
    """
    from piezoctl_emulator.disturbance import make_disturbance

    from piezoctl.laws.controller import load_controller

    exp = _experiment(experiment, overrides or {})
    if precision is not None and precision != exp.precision:
        exp = replace(exp, precision=precision)
    check_overrides(exp, OVERRIDES)
    Ts = exp.Ts
    if plant is not None:
        params, hyst = plant
    elif strict:
        params, hyst = preflight.check_plant(exp.plant, Ts, exp.substeps)
    else:
        from piezoctl_emulator.presets import load_plant

        params, hyst = load_plant(exp.plant)
    if law is not None:
        ctrl = law(exp)
    elif strict:
        ctrl = preflight.check_controller(exp.controller, Ts, exp.precision,
                                          exp.controller_overrides)
    else:
        ctrl = load_controller(exp.controller, Ts, exp.precision, exp.controller_overrides)
    obs_name = observer or exp.observer
    obs = None
    if obs_name is not None:
        if strict:
            obs = preflight.check_observer(obs_name, Ts, exp.precision,
                                           plant_checked=preflight.resolved_file("plants", exp.plant))
        else:
            from piezoctl.observer import load_observer

            obs = load_observer(obs_name, Ts, exp.precision)
        obs.reset()
    try:
        dist = make_disturbance(exp.disturbance, Ts)
    except ValueError as exc:
        raise ConfigError(exp.source, "disturbance", str(exc)) from None
    checks = Checks(u_limit=float(ctrl.params.u_limit), driven=bool(getattr(ctrl, "driven", False)),
                    front_end=front_end, slew_v_per_s=slew_v_per_s)
    return Setup(experiment=exp, overrides=dict(overrides or {}), plant=params, hysteresis=hyst,
                 law=ctrl, observer_name=obs_name, observer=obs, disturbance=dist,
                 checks=checks, bench=bench, engine=loop)

