"""The sweep file: :class:`SweepSpec`, :func:`load_sweep` and the points it defines
(:func:`points`: the grid product times seeded draws, each with its key)."""

from __future__ import annotations

import hashlib
import itertools
import json
import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
from piezoctl_core.config import ConfigError, Table, load_toml, resolve_preset, unknown_key
from piezoctl_core.experiment import STEPS_MAX, STEPS_MIN, Experiment

#: Plant parameters that can be drawn or put on a grid (relative factors).
PARAMETERS = ("m", "g", "k", "k1", "L", "R", "k2", "k3")
DISTRIBUTIONS = ("uniform", "normal")
STATUSES = ("stable", "not_settled", "unstable", "invalid")
#: Version of the row definition, part of every point's key.
ROW_VERSION = 1

#: Units of the result columns (also in the parquet schema metadata).
UNITS: dict[str, str] = {
    "spectral_radius": "1", "slowest_pole_rad_s": "rad/s", "peak_abs_u_V": "V",
    "rms_error_m": "m", "final_error_m": "m", "tail_max_error_m": "m",
    "deviation_after_disturbance_m": "m", "time_at_limit_s": "s",
    "time_at_limit_tail_s": "s", "fault_bits": "bit mask (controller status & FAULT_MASK)",
    "n_steps": "1", **{p: u for p, u in zip(PARAMETERS, (
        "kg", "N*s/m", "N/m", "N/C", "H", "ohm", "V/C", "V/m"), strict=True)},
    **{f"factor_{p}": "1 (relative to nominal)" for p in PARAMETERS},
    "reference.amplitude": "m", "experiment.rate_hz": "Hz", "experiment.duration": "s",
}


@dataclass(frozen=True)
class RandomParam:
    """One drawn plant parameter: ``uniform`` (``width`` = rel) or ``normal`` (σ)."""

    name: str
    dist: str
    width: float


@dataclass(frozen=True)
class SweepSpec:
    """A parsed sweep file (see the module docstring)."""

    name: str
    source: str
    experiment: Experiment
    random: tuple[RandomParam, ...]
    grid: tuple[tuple[str, tuple[float, ...]], ...]
    n: int
    seed: int
    settle_tol: float
    nonlinear: bool

    def fingerprint(self) -> dict[str, Any]:
        """What, besides a point's own values, determines its row."""
        e = self.experiment
        return {"v": ROW_VERSION, "experiment": e.name, "plant": e.plant,
                "controller": e.controller, "duration": repr(e.duration),
                "rate_hz": repr(e.rate_hz), "precision": e.precision,
                "reference": repr(e.reference), "disturbance": repr(sorted(e.disturbance.items())),
                "x0": repr(e.x0), "substeps": e.substeps,
                "overrides": repr(sorted(e.controller_overrides.items())),
                "observer": e.observer, "settle_tol": repr(self.settle_tol),
                "nonlinear": self.nonlinear, "seed": self.seed,
                "random": [(r.name, r.dist, repr(r.width)) for r in self.random]}

    def with_n(self, n: int | None) -> SweepSpec:
        """The same sweep with ``n`` draws (None: unchanged)."""
        if n is None:
            return self
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            raise ConfigError("<arguments>", "--n", f"must be an integer >= 1, got {n!r}")
        return replace(self, n=n)


def _grid_key_ok(key: str) -> bool:
    head, _, tail = key.partition(".")
    if head == "plant":
        return tail in PARAMETERS
    if head == "experiment":
        return tail in ("rate_hz", "duration")
    if head == "reference":
        return tail in ("amplitude", "offset", "frequency")
    return head == "controller" and tail.isidentifier()


#: Points of one sweep at most (n times the grid).
MAX_POINTS = 1_000_000


def load_sweep(path_or_name: str | Path, overrides: dict[str, Any] | None = None) -> SweepSpec:
    """Read and check a sweep file (a path, or a name in ``config/sweeps``); ``overrides``
    (``--set sweep.n=200``) change its fields before the check.

    Parameters
    ----------
    path_or_name : str or Path
        A sweep TOML file, or a name in ``config/sweeps``.
    overrides : dict, optional
        Dotted field -> value (``{"sweep.n": 200}``), as ``--set``.

    Raises
    ------
    ConfigError
        One line naming the file and the field.
    FileNotFoundError
        No such file or preset.
    """
    from piezoctl_core.overrides import blame_overrides

    try:
        return _load_sweep(path_or_name, overrides)
    except ConfigError as exc:
        raise blame_overrides(exc, overrides) from None


def _load_sweep(path_or_name: str | Path, overrides: dict[str, Any] | None) -> SweepSpec:
    from piezoctl_core.overrides import apply_overrides

    path = resolve_preset("sweeps", path_or_name)
    root = Table(apply_overrides(load_toml(path), overrides, path), path)
    root.reject_unknown(["sweep", "random", "grid"])
    s = root.sub("sweep")
    s.reject_unknown(["name", "description", "experiment", "controller", "plant", "n", "seed",
                      "duration", "settle_tol", "nonlinear", "precision"])
    exp = Experiment.load(s.preset("experiment", "experiments"))  # paths: beside this file
    changes: dict[str, Any] = {}
    for key, kind in (("controller", "controllers"), ("plant", "plants")):
        if key in s.data:
            changes[key] = s.preset(key, kind)
    if "duration" in s.data:
        changes["duration"] = s.number("duration", positive=True)
        steps = round(changes["duration"] * exp.rate_hz)
        if not STEPS_MIN <= steps <= STEPS_MAX:
            raise s.error("duration", f"{changes['duration']:g} s at {exp.rate_hz:g} Hz is "
                          f"{steps} steps, outside {STEPS_MIN}..{STEPS_MAX:g}")
    if "precision" in s.data:
        changes["precision"] = s.choice("precision", ["f64", "f32"])
    exp = replace(exp, **changes)
    n = s.integer("n", 1, minimum=1)
    if n > MAX_POINTS:
        raise s.error("n", f"must be <= {MAX_POINTS:g}, got {n}")
    seed = s.integer("seed", 0, minimum=0)
    nonlinear = s.boolean("nonlinear", True)
    randoms: list[RandomParam] = []
    rt = root.sub("random", required=False)
    for name in rt.data:
        if name not in PARAMETERS:
            raise unknown_key(path, f"random.{name}", PARAMETERS)  # not a plant parameter
        one = rt.sub(name)
        dist = one.choice("dist", list(DISTRIBUTIONS))
        if dist == "uniform":
            one.reject_unknown(["dist", "rel"])
            width = one.number("rel", positive=True)
            if width >= 1.0:
                raise one.error("rel", f"must be < 1 (a factor 1 - rel <= 0 is no plant), "
                                f"got {width!r}")
        else:
            one.reject_unknown(["dist", "sigma"])
            width = one.number("sigma", positive=True)
        randoms.append(RandomParam(name, dist, width))
    grid: list[tuple[str, tuple[float, ...]]] = []
    gt = root.sub("grid", required=False)
    for key, values in gt.data.items():
        if not _grid_key_ok(key):
            raise gt.error(key, "not a sweepable key; use plant.<m|g|k|k1|L|R|k2|k3>, "
                           "controller.<field>, reference.<amplitude|offset|frequency> or "
                           "experiment.<rate_hz|duration>")
        if not isinstance(values, list) or not values or not all(
                isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
                for v in values):
            raise gt.error(key, f"must be a non-empty list of finite numbers, got {values!r}")
        grid.append((key, tuple(float(v) for v in values)))
    if not randoms:
        n = 1  # nothing random: one draw per grid point
    total = n * math.prod(len(v) for _, v in grid)
    if total > MAX_POINTS:
        raise ConfigError(path, "grid", f"{total} points (n times the grid) is more than "
                          f"{MAX_POINTS:g}")
    return SweepSpec(name=s.string("name", Path(path).stem), source=str(path), experiment=exp,
                     random=tuple(randoms), grid=tuple(grid), n=n, seed=seed,
                     settle_tol=s.number("settle_tol", 0.02, positive=True),
                     nonlinear=nonlinear)


def points(spec: SweepSpec) -> list[dict[str, Any]]:
    """All points of a sweep: the grid product times ``n`` seeded draws, with their keys."""
    fp = spec.fingerprint()
    names = [k for k, _ in spec.grid]
    combos = list(itertools.product(*[v for _, v in spec.grid])) if spec.grid else [()]
    draws = [_draw(spec, j) for j in range(spec.n)]
    out = []
    for gi, combo in enumerate(combos):
        g = dict(zip(names, combo, strict=True))
        for j, factors in enumerate(draws):
            key = json.dumps({"spec": fp, "grid": {k: repr(v) for k, v in g.items()},
                              "draw": j}, sort_keys=True)
            out.append({"point_id": hashlib.sha256(key.encode()).hexdigest()[:20],
                        "index": gi * spec.n + j, "draw": j, "grid": g, "factors": factors})
    return out


def _draw(spec: SweepSpec, j: int) -> dict[str, float]:
    rng = np.random.default_rng([spec.seed, j])
    f: dict[str, float] = {}
    for r in spec.random:
        if r.dist == "uniform":
            f[r.name] = 1.0 + float(rng.uniform(-r.width, r.width))
        else:
            f[r.name] = 1.0 + r.width * float(rng.standard_normal())
    return f
