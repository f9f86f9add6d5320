"""Experiment files (``config/experiments/*.toml``): plant, controller, reference,
disturbance, duration and rate."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from piezoctl_core.config import ConfigError, Table, load_toml, resolve_preset

REFERENCE_KINDS = ("step", "square", "sine", "zero")
DISTURBANCE_KINDS = ("none", "step", "gaussian")
ANALYSIS_KINDS = ("bode",)


@dataclass(frozen=True)
class Reference:
    """Tip reference r_d(t) [m].

    ``step``: ``offset`` until ``t0``, then ``offset + amplitude``.
    ``square``: ``offset ± amplitude`` with ``frequency`` from ``t0`` (first half-period +).
    ``sine``: ``offset + amplitude sin(2 pi f (t - t0) + phase)`` from ``t0``.
    ``zero``: 0.
    """

    kind: str = "zero"
    amplitude: float = 0.0
    t0: float = 0.0
    frequency: float = 1.0
    phase: float = 0.0
    offset: float = 0.0

    def __call__(self, t: float) -> float:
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
        kind = t.choice("kind", REFERENCE_KINDS)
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
        return cls(
            kind=kind,
            amplitude=t.number("amplitude"),
            t0=t.number("t0", 0.0, nonnegative=True),
            frequency=freq,
            phase=t.number("phase", 0.0),
            offset=t.number("offset", 0.0),
        )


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
    precision: str = "f64"
    controller_overrides: dict[str, Any] = field(default_factory=dict)
    observer: str | None = None
    analysis: dict[str, Any] | None = None
    source: str = ""

    @property
    def Ts(self) -> float:
        return 1.0 / self.rate_hz

    @property
    def n_steps(self) -> int:
        return int(round(self.duration * self.rate_hz))

    @classmethod
    def load(cls, path_or_name: str | Path) -> Experiment:
        """Read and validate an experiment file; errors name the file and the field."""
        path = resolve_preset("experiments", path_or_name)
        root = Table(load_toml(path), path)
        root.reject_unknown(["experiment", "reference", "disturbance", "initial", "emulator",
                             "analysis"])
        e = root.sub("experiment")
        e.reject_unknown(
            ["name", "description", "plant", "controller", "observer", "duration", "rate_hz",
             "precision", "controller_overrides"]
        )
        for key, kind in (("plant", "plants"), ("controller", "controllers"),
                          ("observer", "observers")):
            if key == "observer" and not e.has("observer"):
                continue
            try:
                resolve_preset(kind, e.string(key))
            except FileNotFoundError as exc:
                raise e.error(key, str(exc)) from None
        rate = e.number("rate_hz", 10_000.0, positive=True)
        duration = e.number("duration", positive=True)
        if duration * rate > 5e7:
            raise e.error("duration", f"{duration} s at {rate} Hz is more than 5e7 steps")
        d = root.sub("disturbance", required=False)
        dkind = d.choice("kind", DISTURBANCE_KINDS, "none")
        d.reject_unknown({"none": ["kind"], "step": ["kind", "t0", "amplitude"],
                          "gaussian": ["kind", "std", "seed", "t0"]}[dkind])
        dist: dict[str, Any] = {"kind": dkind}
        if dkind == "step":
            dist.update(t0=d.number("t0", 0.0, nonnegative=True), amplitude=d.number("amplitude"))
        elif dkind == "gaussian":
            dist.update(std=d.number("std", nonnegative=True), seed=d.integer("seed", 0, minimum=0),
                        t0=d.number("t0", 0.0, nonnegative=True))
        init = root.sub("initial", required=False)
        init.reject_unknown(["x0"])
        x0 = tuple(init.numbers("x0", 4, default=[0.0] * 4))
        emu = root.sub("emulator", required=False)
        emu.reject_unknown(["substeps"])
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
        overrides = e.data.get("controller_overrides", {})
        if not isinstance(overrides, dict):
            raise e.error("controller_overrides", f"must be a table, got {overrides!r}")
        return cls(
            name=e.string("name", Path(path).stem),
            plant=e.string("plant"),
            controller=e.string("controller"),
            duration=duration,
            rate_hz=rate,
            reference=Reference.from_table(root.sub("reference")),
            disturbance=dist,
            x0=x0,  # type: ignore[arg-type]
            substeps=emu.integer("substeps", 4, minimum=1),
            precision=e.choice("precision", ["f64", "f32"], "f64"),
            controller_overrides=overrides,
            observer=e.string("observer") if e.has("observer") else None,
            analysis=analysis,
            source=str(path),
        )


def check_overrides(exp: Experiment, allowed: dict[str, type]) -> None:
    for key, value in exp.controller_overrides.items():
        if key not in allowed:
            raise ConfigError(exp.source, f"experiment.controller_overrides.{key}",
                              f"unknown override (allowed: {', '.join(sorted(allowed))})")
        if not isinstance(value, allowed[key]):
            raise ConfigError(exp.source, f"experiment.controller_overrides.{key}",
                              f"must be {allowed[key].__name__}, got {value!r}")
