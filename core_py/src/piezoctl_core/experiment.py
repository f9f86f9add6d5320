"""Experiment files (``config/experiments/*.toml``): plant, controller, reference,
disturbance, duration and rate."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from piezoctl_core.config import ConfigError, Table, is_path, load_toml, resolve_preset
from piezoctl_core.waveform import WAVE_KINDS, Waveform

REFERENCE_KINDS = ("step", "square", "sine", "zero", *WAVE_KINDS)
DISTURBANCE_KINDS = ("none", "step", "gaussian")
ANALYSIS_KINDS = ("bode",)

# Physical bounds on an experiment (README "Limits"); outside them a file is refused.
#: Control rate [Hz]: below 100 Hz the RL shunt's electrical dynamics are not sampled at
#: all; above 100 kHz no transport or the MCU keeps up (the paper runs 10 kHz).
RATE_MIN_HZ, RATE_MAX_HZ = 100.0, 100_000.0
#: Samples per run: at least 10; at most 1e7 (1000 s at 10 kHz, ~2 GB of log.csv).
STEPS_MIN, STEPS_MAX = 10, 10_000_000
#: Tip displacement sensor range [m]: |offset| + |amplitude| of a reference must fit
#: (the host's plausibility limit on the measured tip, runner.TIP_RANGE_M).
TIP_RANGE_M = 1e-3
#: Largest disturbance force F_m (amplitude or std), 1e5 times the paper's 1e-5.
DISTURBANCE_MAX = 1.0
#: RK4 substeps per control period.
SUBSTEPS_MAX = 64
#: Most whole periods of command delay ``[emulator] command_delay`` models (the C batch
#: engine's fixed queue, PZ_BATCH_DELAY_MAX in host_py/csrc/pz_batch.h).
COMMAND_DELAY_MAX = 16
#: Points of a Bode analysis.
BODE_POINTS_MAX = 100_000


@dataclass(frozen=True)
class Reference:
    """Tip reference r_d(t) [m].

    ``step``: ``offset`` until ``t0``, then ``offset + amplitude``.
    ``square``: ``offset ± amplitude`` with ``frequency`` from ``t0`` (first half-period +).
    ``sine``: ``offset + amplitude sin(2 pi f (t - t0) + phase)`` from ``t0``.
    ``zero``: 0.
    ``chirp``, ``multisine``, ``prbs``, ``triangle``, ``csv``: the excitation
    :class:`piezoctl_core.waveform.Waveform` in ``wave`` (identification experiments).
    """

    kind: str = "zero"
    amplitude: float = 0.0
    t0: float = 0.0
    frequency: float = 1.0
    phase: float = 0.0
    offset: float = 0.0
    wave: Waveform | None = None

    def __call__(self, t: float) -> float:
        if self.wave is not None:
            return self.wave(t)
        if self.kind == "zero":
            return 0.0
        if t < self.t0:
            return self.offset
        if self.kind == "step":
            return self.offset + self.amplitude
        if self.kind == "sine":
            return self.offset + self.amplitude * math.sin(
                2 * math.pi * self.frequency * (t - self.t0) + self.phase
            )
        # square: + for the first half period
        frac = ((t - self.t0) * self.frequency) % 1.0
        return self.offset + (self.amplitude if frac < 0.5 else -self.amplitude)

    @classmethod
    def from_table(cls, t: Table) -> Reference:
        """Read a ``[reference]`` table (only the fields its ``kind`` uses)."""
        kind = t.choice("kind", REFERENCE_KINDS)
        if kind in WAVE_KINDS:
            w = Waveform.from_table(t, TIP_RANGE_M, "m")
            return cls(kind=kind, t0=w.t0, offset=w.offset, amplitude=w.amplitude, wave=w)
        allowed = {
            "zero": ["kind"],
            "step": ["kind", "amplitude", "t0", "offset"],
            "square": ["kind", "amplitude", "t0", "offset", "frequency"],
            "sine": ["kind", "amplitude", "t0", "offset", "frequency", "phase"],
        }[kind]
        t.reject_unknown(allowed)
        if kind == "zero":
            return cls()
        freq = t.number("frequency", positive=True) if kind in ("square", "sine") else 1.0
        amplitude, offset = t.number("amplitude"), t.number("offset", 0.0)
        for key, v in (("amplitude", amplitude), ("offset", offset)):
            if abs(v) > TIP_RANGE_M:
                raise t.error(key, f"{v!r} m is outside the tip sensor range "
                              f"±{TIP_RANGE_M:g} m")
        if abs(amplitude) + abs(offset) > TIP_RANGE_M:
            raise t.error("amplitude", f"|offset| + |amplitude| = "
                          f"{abs(amplitude) + abs(offset):g} m exceeds the tip sensor range "
                          f"±{TIP_RANGE_M:g} m")
        return cls(
            kind=kind,
            amplitude=amplitude,
            t0=t.number("t0", 0.0, nonnegative=True),
            frequency=freq,
            phase=t.number("phase", 0.0),
            offset=offset,
        )


#: Where ``--set controller.X=V`` goes in an experiment file (:meth:`Experiment.load`).
CONTROLLER_OVERRIDES = "experiment.controller_overrides."


@dataclass(frozen=True)
class Experiment:
    """A closed-loop experiment, as read from an experiment TOML file."""

    name: str
    plant: str
    controller: str
    duration: float
    rate_hz: float
    reference: Reference
    disturbance: dict[str, Any]
    x0: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    substeps: int = 4
    #: Whole periods between the command computed at t_k and the period it is applied in
    #: (``[emulator] command_delay``; 1 = a real-time bench that applies command k from the
    #: next period boundary). 0: applied over [t_k, t_k+1), as the paper assumes.
    command_delay: int = 0
    precision: str = "f64"
    controller_overrides: dict[str, Any] = field(default_factory=dict)
    observer: str | None = None
    analysis: dict[str, Any] | None = None
    #: the ``[learning]`` table (:func:`read_learning`), None without one or with kind "none"
    learning: dict[str, Any] | None = None
    source: str = ""
    #: The overrides :meth:`load` applied to ``source`` (dotted key -> value), which
    #: :meth:`with_overrides` applies again before its own.
    overrides: dict[str, Any] = field(default_factory=dict, repr=False, compare=False)

    @property
    def Ts(self) -> float:
        """Control period ``1 / rate_hz`` [s]."""
        return 1.0 / self.rate_hz

    @property
    def n_steps(self) -> int:
        """Number of control periods of the run."""
        return int(round(self.duration * self.rate_hz))

    @classmethod
    def load(cls, path_or_name: str | Path,
             overrides: Mapping[str, Any] | None = None) -> Experiment:
        """Read and validate an experiment file; errors name the file and the field.

        ``overrides`` (``{"experiment.rate_hz": 5000.0, ...}``, from ``--set``) change the
        file's fields before validation (:mod:`piezoctl_core.overrides`). A key
        ``controller.X`` is ``experiment.controller_overrides.X`` (e.g.
        ``controller.drive.amplitude``: the drive table of an ``open_loop`` controller,
        validated by the controller's loader as its own file's fields). An invalid value or
        key an override set is ``--set``'s error, not the file's.

        Parameters
        ----------
        path_or_name : str or Path
            An experiment TOML file, or a name in ``config/experiments``.
        overrides : mapping of str to value, optional
            Dotted field -> value (``{"experiment.rate_hz": 5000.0}`` [Hz],
            ``{"experiment.duration": 0.5}`` [s], ``{"controller.u_limit": 5.0}``), as ``--set``.
        """
        from piezoctl_core.overrides import blame_overrides

        overrides = {(CONTROLLER_OVERRIDES + k[len("controller."):]
                      if k.startswith("controller.") else k): v
                     for k, v in (overrides or {}).items()}
        try:
            exp = cls._load(path_or_name, overrides)
        except ConfigError as exc:
            raise blame_overrides(exc, overrides) from None
        object.__setattr__(exp, "overrides", overrides)
        return exp

    def with_overrides(self, overrides: Mapping[str, Any]) -> Experiment:
        """This experiment's file read again with more overrides, validated as by :meth:`load`.

        The validated way to change a loaded experiment (``dataclasses.replace`` checks
        nothing): ``exp.with_overrides({"experiment.duration": 0.2})`` is
        ``Experiment.load(exp.source, {**exp.overrides, "experiment.duration": 0.2})``.

        Parameters
        ----------
        overrides : mapping of str to value
            Dotted field -> value, as :meth:`load`'s ``overrides`` and ``--set``
            (``"experiment.rate_hz"`` [Hz], ``"experiment.duration"`` [s],
            ``"reference.amplitude"`` [m], ``"controller.X"``, ...); they win over the
            overrides this experiment was loaded with.

        Returns
        -------
        Experiment
            A new experiment; ``self`` is unchanged. Changes made with
            ``dataclasses.replace`` are not carried over (only the file and overrides are).

        Raises
        ------
        ConfigError
            For an invalid value or unknown field, naming it (``--set: field
            experiment.rate_hz: 1e+09 Hz is outside 100..100000 Hz``), or when this
            experiment was not read from a file (``source`` empty).
        """
        if not self.source:
            raise ConfigError(self.name or "experiment", None,
                              "not read from a file: nothing to apply overrides to")
        return type(self).load(self.source, {**self.overrides, **overrides})

    @classmethod
    def _load(cls, path_or_name: str | Path, overrides: Mapping[str, Any]) -> Experiment:
        from piezoctl_core.overrides import apply_overrides

        # an onset --set beyond the run's end is refused; --duration 1 is a deliberate short
        # look (onsets not checked); a file's own onsets are not (yet) checked: see the README
        onsets = {k for k in ("reference.t0", "disturbance.t0") if k in overrides}
        short_look = "experiment.duration" in overrides or not onsets
        path = resolve_preset("experiments", path_or_name)
        root = Table(apply_overrides(load_toml(path), overrides, path), path)
        if not isinstance(root.data, dict):  # pragma: no cover - tomllib returns a dict
            raise ConfigError(path, None, "not a TOML table")
        root.reject_unknown(["experiment", "reference", "disturbance", "initial", "emulator",
                             "analysis", "learning"])
        e = root.sub("experiment")
        e.reject_unknown(
            ["name", "description", "plant", "controller", "observer", "duration", "rate_hz",
             "precision", "controller_overrides"]
        )
        refs: dict[str, str] = {}  # a path is relative to this file's folder, not the CWD
        for key, kind in (("plant", "plants"), ("controller", "controllers"),
                          ("observer", "observers")):
            if key == "observer" and not e.has("observer"):
                continue
            value = e.string(key)
            try:
                found = resolve_preset(kind, value, base=Path(path).parent)
            except FileNotFoundError as exc:
                raise e.error(key, str(exc)) from None
            refs[key] = str(found) if is_path(value) else value
        rate = e.number("rate_hz", 10_000.0, positive=True)
        if not RATE_MIN_HZ <= rate <= RATE_MAX_HZ:
            raise e.error("rate_hz", f"{rate:g} Hz is outside {RATE_MIN_HZ:g}..{RATE_MAX_HZ:g} Hz")
        duration = e.number("duration", positive=True)
        steps = round(duration * rate)
        if not STEPS_MIN <= steps <= STEPS_MAX:
            raise e.error("duration", f"{duration:g} s at {rate:g} Hz is {steps} steps, outside "
                          f"{STEPS_MIN}..{STEPS_MAX:g}")
        d = root.sub("disturbance", required=False)
        dkind = d.choice("kind", DISTURBANCE_KINDS, "none")
        d.reject_unknown({"none": ["kind"], "step": ["kind", "t0", "amplitude"],
                          "gaussian": ["kind", "std", "seed", "t0"]}[dkind])
        dist: dict[str, Any] = {"kind": dkind}
        if dkind == "step":
            dist.update(t0=d.number("t0", 0.0, nonnegative=True), amplitude=d.number("amplitude"))
            if abs(dist["amplitude"]) > DISTURBANCE_MAX:
                raise d.error("amplitude", f"|F_m| = {abs(dist['amplitude']):g} exceeds "
                              f"{DISTURBANCE_MAX:g}")
        elif dkind == "gaussian":
            dist.update(std=d.number("std", nonnegative=True, maximum=DISTURBANCE_MAX),
                        seed=d.integer("seed", 0, minimum=0),
                        t0=d.number("t0", 0.0, nonnegative=True))
            if dist["seed"] >= 2**63:
                raise d.error("seed", f"must be < 2**63, got {dist['seed']}")
        init = root.sub("initial", required=False)
        init.reject_unknown(["x0"])
        x0 = tuple(init.numbers("x0", 4, default=[0.0] * 4))
        emu = root.sub("emulator", required=False)
        emu.reject_unknown(["substeps", "command_delay"])
        analysis = None
        if root.has("analysis"):  # an analysis instead of a simulation (cli: piezoctl sim)
            a = root.sub("analysis")
            a.reject_unknown(["kind", "f_min_hz", "f_max_hz", "n_points"])
            analysis = {"kind": a.choice("kind", ANALYSIS_KINDS),
                        "f_min_hz": a.number("f_min_hz", 0.01, positive=True),
                        "f_max_hz": a.number("f_max_hz", 1000.0, positive=True),
                        "n_points": a.integer("n_points", 400, minimum=2)}
            if analysis["f_max_hz"] <= analysis["f_min_hz"]:
                raise a.error("f_max_hz", "must be larger than f_min_hz")
            if analysis["n_points"] > BODE_POINTS_MAX:
                raise a.error("n_points", f"must be <= {BODE_POINTS_MAX}")
        overrides = e.data.get("controller_overrides", {})
        if not isinstance(overrides, dict):
            raise e.error("controller_overrides", f"must be a table, got {overrides!r}")
        substeps = emu.integer("substeps", 4, minimum=1)
        if substeps > SUBSTEPS_MAX:
            raise emu.error("substeps", f"must be <= {SUBSTEPS_MAX}, got {substeps}")
        command_delay = emu.integer("command_delay", 0, minimum=0)
        if command_delay > COMMAND_DELAY_MAX:
            raise emu.error("command_delay",
                            f"must be <= {COMMAND_DELAY_MAX} periods, got {command_delay}")
        reference = Reference.from_table(root.sub("reference"))
        if reference.kind in ("sine", "square") and reference.frequency > rate / 2:
            raise ConfigError(path, "reference.frequency",
                              f"{reference.frequency:g} Hz is above the Nyquist frequency "
                              f"{rate / 2:g} Hz of rate_hz")
        if reference.wave is not None and reference.wave.max_frequency > rate / 2:
            raise ConfigError(path, "reference",
                              f"{reference.wave.max_frequency:g} Hz is above the Nyquist "
                              f"frequency {rate / 2:g} Hz of rate_hz")
        if not short_look:
            check_onsets(path, duration, reference.t0, dist.get("t0"))
        learning = read_learning(root, path, reference, rate)
        return cls(
            name=e.string("name", Path(path).stem),
            plant=refs["plant"],
            controller=refs["controller"],
            duration=duration,
            rate_hz=rate,
            reference=reference,
            disturbance=dist,
            x0=x0,  # type: ignore[arg-type]
            substeps=substeps,
            command_delay=command_delay,
            precision=e.choice("precision", ["f64", "f32"], "f64"),
            controller_overrides=overrides,
            observer=refs.get("observer"),
            analysis=analysis,
            learning=learning,
            source=str(path),
        )


#: The reference kinds a learning table can follow (periodic ones) and the largest period.
LEARNING_REFERENCES = ("sine", "square", "triangle", "multisine")
LEARNING_PERIOD_MAX = 1 << 20


def read_learning(root: Table, path: str | Path, reference: Reference,
                  rate: float) -> dict[str, Any] | None:
    """The experiment's ``[learning]`` table, validated (docs/learning.md).

    Parameters
    ----------
    root : Table
        The experiment document.
    path : str or Path
        Its file, for the messages.
    reference : Reference
        The experiment's reference: learning needs a periodic one whose period is a whole
        number of samples.
    rate : float
        The sample rate [Hz].

    Returns
    -------
    dict or None
        None without a table or with ``kind = "none"``; else ``kind, gain, lead, filter
        [Hz], inverse, robust, periods, freeze, limit [m], table (a path or None), n``
        (samples per period).

    Raises
    ------
    ConfigError
        An unknown key (:data:`piezoctl_core.schema.LEARNING_SCHEMA`), a value out of its
        range or a reference that is not periodic, naming ``learning.<key>``.
    """
    from piezoctl_core.schema import LEARNING_SCHEMA

    if not root.has("learning"):
        return None
    t = root.sub("learning").check(LEARNING_SCHEMA)
    kind = t.choice("kind", ["none", "ilc"], "none")
    if kind == "none":
        return None
    if reference.kind not in LEARNING_REFERENCES:
        raise ConfigError(path, "learning.kind", f"learning needs a periodic reference "
                          f"({', '.join(LEARNING_REFERENCES)}), got reference.kind = "
                          f"{reference.kind!r}")
    period = (reference.wave.period if reference.kind == "multisine" else
              1.0 / (reference.wave.frequency if reference.wave is not None
                     else reference.frequency))
    n = round(period * rate)
    if not (2 <= n <= LEARNING_PERIOD_MAX and abs(n - period * rate) <= 1e-6 * n):
        raise ConfigError(path, "learning.kind", f"the reference's period {period:g} s is "
                          f"{period * rate:.6g} samples at {rate:g} Hz: learning needs a whole "
                          f"number of samples, 2..{LEARNING_PERIOD_MAX}")
    gain = t.number("gain", 0.5, positive=True, maximum=2.0)
    lead = t.integer("lead", 0, minimum=0)
    if lead >= n:
        raise t.error("lead", f"must be < the period's {n} samples, got {lead}")
    filt = t.number("filter", rate / 20.0, positive=True, maximum=rate / 2.0)
    inverse = t.boolean("inverse", True)
    robust = t.number("robust", 0.1, nonnegative=True, maximum=0.5)
    periods = t.integer("periods", 20, minimum=0)
    freeze = t.number("freeze", 2.0, nonnegative=True)
    if 0.0 < freeze < 1.0:
        raise t.error("freeze", f"must be 0 (never) or >= 1, got {freeze!r}")
    limit = t.number("limit", 1e-5, positive=True, maximum=TIP_RANGE_M)
    table = t.string("table") if t.has("table") else None
    if table is not None and not Path(table).is_absolute():
        table = str(Path(path).parent / table) if (Path(path).parent / table).exists() else table
    return {"kind": kind, "gain": gain, "lead": lead, "filter": filt, "inverse": inverse,
            "robust": robust, "periods": periods,
            "freeze": freeze, "limit": limit, "table": table, "n": n}


def check_onsets(path: str | Path, duration: float, reference_t0: float,
                 disturbance_t0: float | None) -> None:
    """A reference or disturbance that starts at or after the end of the run is an error
    (``--set reference.t0=10`` in a 5 s run would run 5 s of nothing). Not checked when
    ``--duration`` / ``--set experiment.duration`` shortens a run on purpose; only an
    onset that ``--set`` gives is checked (:meth:`Experiment.load`).

    Parameters
    ----------
    path : str or Path
        The experiment file, for the message.
    duration : float
        The run's duration [s].
    reference_t0, disturbance_t0 : float or None
        Their onsets [s] (None: no disturbance).

    Raises
    ------
    ConfigError
        Naming ``reference.t0`` or ``disturbance.t0``, the value and the duration.
    """
    for field_, t0 in (("reference.t0", reference_t0), ("disturbance.t0", disturbance_t0)):
        if t0 is not None and t0 > 0 and t0 >= duration:
            raise ConfigError(path, field_, f"{t0:g} s is not before the end of the run "
                              f"(experiment.duration = {duration:g} s)")


def check_overrides(exp: Experiment, allowed: dict[str, type]) -> None:
    """Validate an experiment's ``controller_overrides`` against ``{name: type}``.

    Parameters
    ----------
    exp : Experiment
    allowed : dict
        Override name to its type (``float`` also takes an integer).

    Raises
    ------
    ConfigError
        Unknown name, wrong type, or ``u_limit`` outside (0, 80] V; names the experiment
        file and ``experiment.controller_overrides.<name>``.
    """
    from piezoctl_core.config import F32_MAX, check_keys

    check_keys(dict.fromkeys(exp.controller_overrides), exp.source, dict.fromkeys(allowed),
               "experiment.controller_overrides.")
    for key, value in exp.controller_overrides.items():
        field_ = f"experiment.controller_overrides.{key}"
        want = allowed[key]
        if want is dict and not isinstance(value, dict):
            raise ConfigError(exp.source, field_, f"must be a table, got {value!r}")
        ok = isinstance(value, want) and not (want is not bool and isinstance(value, bool))
        if want is float and isinstance(value, int) and not isinstance(value, bool):
            ok = True
        if not ok:
            raise ConfigError(exp.source, field_, f"must be {want.__name__}, got {value!r}")
        if want is float and not (math.isfinite(value) and abs(value) <= F32_MAX):
            raise ConfigError(exp.source, field_, f"must be a finite number, got {value!r}")
        if key == "u_limit" and not 0 < value <= U_ABS_MAX_V:
            raise ConfigError(exp.source, field_,
                              f"must be in (0, {U_ABS_MAX_V:g}] V, got {value!r}")


#: The amplifier's absolute output limit (the C's PZ_U_ABS_MAX).
U_ABS_MAX_V = 80.0
