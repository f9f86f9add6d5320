"""Sweeps and Monte Carlo over the plant uncertainty box, on Dask (``piezoctl sweep``).

A sweep file (``config/sweeps/*.toml``) names a base experiment and controller and what
varies: a grid and/or seeded random draws per plant parameter::

    [sweep]
    name = "paper_box_montecarlo"
    experiment = "paper_step_disturbance"  # base experiment (reference, disturbance, rate)
    controller = "icsmc_paper"             # optional: replaces the experiment's
    plant = "paper"                        # optional: replaces the experiment's
    n = 1000                               # random draws (per grid point); --n overrides
    seed = 1
    duration = 5.0                         # optional: replaces the experiment's
    settle_tol = 0.02                      # tail error / reference amplitude for "settled"
    nonlinear = true                       # false: the linearised check only

    [random]                               # relative to the nominal plant
    m = { dist = "uniform", rel = 0.10 }   # factor uniform in [1 - rel, 1 + rel]
    k = { dist = "normal", sigma = 0.05 }  # factor 1 + sigma * N(0, 1)

    [grid]                                 # every combination (x the random draws)
    "plant.k2" = [0.9, 1.0, 1.1]           # factor on a plant parameter
    "controller.lam" = [50.0, 100.0]       # a scalar field of the controller's parameters
    "reference.amplitude" = [5e-6, 1e-5]   # m
    "experiment.rate_hz" = [5000.0, 10000.0]

Every point runs the nonlinear closed loop of the experiment in C (:mod:`piezoctl.batch`)
and the linearised stability check of :mod:`piezoctl.robust` (the discrete closed loop
with the C controller's own Jacobian), and gives one row:

* ``unstable``: spectral radius >= 1, or the voltage at the limit over the last 10 % of
  the run, or a non-finite state;
* ``not_settled``: otherwise, when max |r - y| over the last 10 % is >= ``settle_tol``
  times the largest |r|;
* ``stable``: otherwise. (``invalid``: the drawn plant is not a plant, e.g. m <= 0.)

Row i's random draw comes from ``numpy.random.default_rng([seed, i])``, so a sweep with
``--n 100`` is the first 100 points of the one with ``--n 10000``. Each point is keyed by
a hash of everything that defines it; finished chunks go to ``DIR/parts/`` as they
arrive, so an interrupted sweep keeps them and a rerun skips them.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import logging
import math
import os
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any

import numpy as np
from piezoctl_core.config import ConfigError, Table, load_toml, resolve_preset
from piezoctl_core.experiment import STEPS_MAX, STEPS_MIN, Experiment

__all__ = ["PARAMETERS", "UNITS", "SweepSpec", "evaluate_points", "load_sweep", "run_sweep",
           "wilson_interval"]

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

    Raises
    ------
    ConfigError
        One line naming the file and the field.
    FileNotFoundError
        No such file or preset.
    """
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
            raise rt.error(name, f"not a plant parameter; allowed: {', '.join(PARAMETERS)}")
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


# ------------------------------------------------------------------ points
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


# ------------------------------------------------------------------ one point (on a worker)
_CACHE: dict[Any, Any] = {}


def _cached(key: Any, make: Callable[[], Any]) -> Any:
    if key not in _CACHE:
        if len(_CACHE) > 256:
            _CACHE.clear()
        _CACHE[key] = make()
    return _CACHE[key]


def _controller_params(exp: Experiment, changes: Mapping[str, float]) -> tuple[Any, Any]:
    """(controller factory, key) for the experiment's controller with grid changes."""
    from piezoctl.sim import build_controller

    def factory() -> Any:
        ctrl = build_controller(exp)
        if not changes:
            return ctrl
        names = {f.name for f in fields(ctrl.params)}
        for k in changes:
            if k not in names:
                raise ConfigError(exp.controller, f"grid controller.{k}",
                                  f"not a field of {type(ctrl.params).__name__}")
        return type(ctrl)(ctrl.params.with_(**changes), exp.precision)

    key = ("ctrl", exp.controller, exp.Ts, exp.precision,
           repr(sorted(exp.controller_overrides.items())), repr(sorted(changes.items())))
    return factory, key


def evaluate_point(spec: SweepSpec, point: Mapping[str, Any]) -> dict[str, Any]:
    """One row: the point's values, the linearised check and the nonlinear run's figures."""
    from piezoctl_emulator.plant import Plant
    from piezoctl_emulator.presets import load_plant

    from piezoctl.batch import disturbance_series, reference_series, run_batch
    from piezoctl.controller import FAULT_MASK
    from piezoctl.robust import closed_loop_matrix, controller_jacobian

    exp = spec.experiment
    g = point["grid"]
    plant_f: dict[str, float] = dict(point["factors"])
    ctrl_changes: dict[str, float] = {}
    ref = exp.reference
    for key, v in g.items():
        head, _, tail = key.partition(".")
        if head == "plant":
            plant_f[tail] = plant_f.get(tail, 1.0) * v
        elif head == "controller":
            ctrl_changes[tail] = v
        elif head == "reference":
            ref = replace(ref, **{tail: v})
        else:
            exp = replace(exp, **{tail: v})
    exp = replace(exp, reference=ref)
    row: dict[str, Any] = {"point_id": point["point_id"], "index": point["index"],
                           "draw": point["draw"], **{k: float(v) for k, v in g.items()}}
    nominal, hyst = _cached(("plant", exp.plant), lambda: load_plant(exp.plant))
    for p in PARAMETERS:
        f = plant_f.get(p, 1.0)
        row[f"factor_{p}"] = f
        row[p] = getattr(nominal, p) * f
    nan = math.nan
    row.update({"status": "invalid", "linear_stable": False, "spectral_radius": nan,
                "slowest_pole_rad_s": nan, "peak_abs_u_V": nan, "rms_error_m": nan,
                "final_error_m": nan, "tail_max_error_m": nan,
                "deviation_after_disturbance_m": nan, "time_at_limit_s": nan,
                "time_at_limit_tail_s": nan, "fault_bits": 0, "n_steps": 0})
    try:
        params = replace(nominal, **{p: row[p] for p in PARAMETERS})
    except ValueError:
        return row  # e.g. a normal draw with m <= 0
    factory, ckey = _controller_params(exp, ctrl_changes)
    Jx, Jz = _cached(("jac", *ckey), lambda: controller_jacobian(factory))
    A, B, _ = Plant(params, hyst.copy() if hyst else None, exp.Ts).linearized()
    eig = np.linalg.eigvals(closed_loop_matrix(A, B, exp.Ts, params.phi_l, Jx, Jz))
    rho = float(np.max(np.abs(eig)))
    row["spectral_radius"] = rho
    row["slowest_pole_rad_s"] = float(-np.log(rho) / exp.Ts) if rho > 0 else math.inf
    row["linear_stable"] = rho < 1.0
    if not spec.nonlinear:
        row["status"] = "stable" if rho < 1.0 else "unstable"
        return row
    ctrl = _cached(ckey, factory)
    ctrl.reset()
    obs = None
    if exp.observer is not None:
        from piezoctl.observer import load_observer

        obs = _cached(("obs", exp.observer, exp.Ts, exp.precision),
                      lambda: load_observer(exp.observer, exp.Ts, exp.precision))
        obs.reset()
    n, Ts = exp.n_steps, exp.Ts
    skey = ("series", repr(exp.reference), repr(sorted(exp.disturbance.items())), n, Ts)

    def series() -> tuple[np.ndarray, np.ndarray]:
        from piezoctl_emulator.disturbance import make_disturbance

        return (reference_series(exp.reference, n, Ts),
                disturbance_series(make_disturbance(exp.disturbance, Ts), n, Ts))

    r, f_m = _cached(skey, series)
    run = run_batch(ctrl, obs, params, hyst.copy() if hyst else None, Ts=Ts, n=n,
                    substeps=exp.substeps, x0=exp.x0, r=r, f_m=f_m, precision=exp.precision,
                    timing=False)
    log = run.log()
    e = log["r"] - log["y"]
    u = log["u"]
    u_lim = float(ctrl.params.u_limit) * (1 - 1e-6)
    tail = log["t"] >= log["t"][-1] - 0.1 * exp.duration
    at_lim = np.abs(u) >= u_lim
    status = log["status"].astype(np.int64)
    finite = bool(np.all(np.isfinite(e)) and np.all(np.isfinite(u)))
    tail_err = float(np.max(np.abs(e[tail]))) if finite else math.inf
    d_t0 = exp.disturbance.get("t0") if exp.disturbance.get("kind") != "none" else None
    after = log["t"] >= d_t0 if d_t0 is not None else np.zeros(n, dtype=bool)
    ntail = max(1, int(0.05 * n))
    row.update({
        "peak_abs_u_V": float(np.max(np.abs(u))),
        "rms_error_m": float(np.sqrt(np.mean(e ** 2))),
        "final_error_m": float(np.mean(e[-ntail:])),
        "tail_max_error_m": tail_err,
        "deviation_after_disturbance_m": float(np.max(np.abs(e[after]))) if after.any() else nan,
        "time_at_limit_s": float(np.count_nonzero(at_lim) * Ts),
        "time_at_limit_tail_s": float(np.count_nonzero(at_lim[tail]) * Ts),
        "fault_bits": int(np.bitwise_or.reduce(status & FAULT_MASK)) if n else 0,
        "n_steps": int(n),
    })
    scale = max(float(np.max(np.abs(log["r"]))), 1e-12)
    if rho >= 1.0 or not finite or row["time_at_limit_tail_s"] > 0.0:
        row["status"] = "unstable"
    elif tail_err >= spec.settle_tol * scale:
        row["status"] = "not_settled"
    else:
        row["status"] = "stable"
    return row


def evaluate_points(spec: SweepSpec, pts: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Rows for a chunk of points (one Dask task)."""
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1):  # 5x5 matrices: BLAS threads only cost
        return [evaluate_point(spec, p) for p in pts]


# ------------------------------------------------------------------ results
def _schema(rows: Sequence[Mapping[str, Any]], spec: SweepSpec) -> Any:
    import pyarrow as pa

    table = pa.Table.from_pylist(list(rows))
    fields_ = [f.with_metadata({"unit": UNITS[f.name]}) if f.name in UNITS else f
               for f in table.schema]
    meta = {"units": json.dumps({f.name: UNITS[f.name] for f in table.schema
                                 if f.name in UNITS}),
            "sweep": json.dumps({"name": spec.name, "source": spec.source,
                                 **spec.fingerprint()})}
    return table.cast(pa.schema(fields_, metadata=meta))


def _write_parquet(rows: Sequence[Mapping[str, Any]], spec: SweepSpec, path: Path) -> None:
    import pyarrow.parquet as pq

    tmp = path.with_name(path.name + ".tmp")
    pq.write_table(_schema(rows, spec), tmp)
    os.replace(tmp, path)  # atomic: a part is either whole or absent


def _read_rows(paths: Iterable[Path]) -> list[dict[str, Any]]:
    import pyarrow.parquet as pq

    rows: list[dict[str, Any]] = []
    for p in paths:
        try:
            rows.extend(pq.read_table(p).to_pylist())
        except Exception:  # noqa: BLE001 - a torn file from a crash: its points rerun
            continue
    return rows


def wilson_interval(k: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion ``k/n`` (scipy's ``binomtest``)."""
    if n == 0:
        return (0.0, 1.0)
    from scipy.stats import binomtest

    ci = binomtest(k, n).proportion_ci(confidence_level=confidence, method="wilson")
    return (float(ci.low), float(ci.high))


def summarize(rows: Sequence[Mapping[str, Any]], spec: SweepSpec, wall_s: float | None
              ) -> dict[str, Any]:
    """``summary.json``: counts, fractions with 95 % Wilson intervals, the worst points."""
    n = len(rows)
    count = {s: sum(r["status"] == s for r in rows) for s in STATUSES}
    varied = [f"factor_{r.name}" for r in spec.random] + [k for k, _ in spec.grid]

    def brief(r: Mapping[str, Any]) -> dict[str, Any]:
        keep = ["index", "point_id", "status", "spectral_radius", "tail_max_error_m",
                "peak_abs_u_V", *varied]
        return {k: r[k] for k in keep if k in r}

    finite_rho = [r for r in rows if math.isfinite(r["spectral_radius"])]
    by_rho = sorted(finite_rho, key=lambda r: -r["spectral_radius"])[:10]
    by_err = sorted((r for r in rows if math.isfinite(r["tail_max_error_m"])),
                    key=lambda r: -r["tail_max_error_m"])[:10]
    out = {
        "sweep": spec.name, "source": spec.source, "experiment": spec.experiment.name,
        "controller": spec.experiment.controller, "plant": spec.experiment.plant,
        "n": n, "counts": count,
        "fraction_unstable": count["unstable"] / n if n else math.nan,
        "fraction_unstable_ci95": wilson_interval(count["unstable"], n),
        "fraction_not_settled": count["not_settled"] / n if n else math.nan,
        "fraction_not_settled_ci95": wilson_interval(count["not_settled"], n),
        "fraction_invalid": count["invalid"] / n if n else math.nan,
        "worst_spectral_radius": [brief(r) for r in by_rho],
        "worst_tail_error": [brief(r) for r in by_err],
        "varied": varied,
    }
    if wall_s is not None:
        out["wall_time_s"] = wall_s
    return out


def separating_pair(rows: Sequence[Mapping[str, Any]], columns: Sequence[str]
                    ) -> tuple[str, str] | None:
    """The two columns whose linear discriminant (least squares on ±1 labels, standardised
    features) best separates unstable from the other points; None with < 2 columns."""
    if len(columns) < 2:
        return None
    y = np.array([1.0 if r["status"] == "unstable" else -1.0 for r in rows])
    X = {c: np.array([float(r[c]) for r in rows]) for c in columns}
    best, best_acc = None, -1.0
    for a, b in itertools.combinations(columns, 2):
        cols = []
        for c in (a, b):
            v = X[c]
            sd = float(np.std(v))
            cols.append((v - np.mean(v)) / sd if sd > 0 else v * 0.0)
        M = np.column_stack([np.ones_like(y), *cols])
        w, *_ = np.linalg.lstsq(M, y, rcond=None)
        acc = float(np.mean(np.sign(M @ w) == y))
        if acc > best_acc:
            best, best_acc = (a, b), acc
    return best


def plot_sweep(rows: Sequence[Mapping[str, Any]], spec: SweepSpec, out: Path) -> list[Path]:
    """``histograms.png`` (metrics) and ``unstable.png`` (the separating pair)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    metrics = [("spectral_radius", "spectral radius", 1.0), ("peak_abs_u_V", "peak |u| [V]", 1.0),
               ("rms_error_m", "RMS error [um]", 1e6), ("tail_max_error_m",
                                                       "max |e| last 10 % [nm]", 1e9),
               ("deviation_after_disturbance_m", "deviation after disturbance [um]", 1e6),
               ("time_at_limit_s", "time at limit [s]", 1.0)]
    fig, axes = plt.subplots(2, 3, figsize=(13, 7))
    for ax, (col, label, scale) in zip(axes.ravel(), metrics, strict=True):
        v = np.array([r[col] for r in rows], dtype=float) * scale
        v = v[np.isfinite(v)]
        if v.size:
            ax.hist(v, bins=min(50, max(5, int(math.sqrt(v.size)))), color="C0")
        ax.set_xlabel(label)
        ax.set_ylabel("points")
    n_uns = sum(r["status"] == "unstable" for r in rows)
    fig.suptitle(f"{spec.name}: {len(rows)} points, {n_uns} unstable")
    fig.tight_layout()
    p = out / "histograms.png"
    fig.savefig(p, dpi=100)
    plt.close(fig)
    paths.append(p)
    varied = [f"factor_{r.name}" for r in spec.random] + [k for k, _ in spec.grid]
    pair = separating_pair(rows, varied)
    fig, ax = plt.subplots(figsize=(6.5, 5.5))
    if pair is None:
        ax.text(0.5, 0.5, "fewer than two varied parameters", ha="center",
                transform=ax.transAxes)
    else:
        a, b = pair
        for status, color, size in (("stable", "C2", 6), ("not_settled", "C1", 10),
                                    ("unstable", "C3", 10), ("invalid", "k", 10)):
            sel = [r for r in rows if r["status"] == status]
            if sel:
                ax.scatter([r[a] for r in sel], [r[b] for r in sel], s=size, c=color,
                           label=f"{status} ({len(sel)})", alpha=0.7)
        ax.set_xlabel(a)
        ax.set_ylabel(b)
        ax.legend()
    ax.set_title(f"{spec.name}:\nthe two parameters that separate unstable points best",
                 fontsize=10)
    fig.tight_layout()
    p = out / "unstable.png"
    fig.savefig(p, dpi=100)
    plt.close(fig)
    paths.append(p)
    return paths


# ------------------------------------------------------------------ the driver
@dataclass
class SweepResult:
    """What a sweep produced."""

    rows: list[dict[str, Any]]
    summary: dict[str, Any]
    out_dir: Path
    computed: int
    skipped: int
    dashboard: str | None


def _chunks(seq: Sequence[Any], size: int) -> list[Sequence[Any]]:
    return [seq[i:i + size] for i in range(0, len(seq), size)]


def run_sweep(spec: SweepSpec, out_dir: str | Path, *, scheduler: str | None = None,
              workers: int | None = None, progress: bool = True, chunk_size: int | None = None,
              client: Any = None, on_chunk: Callable[[int, int], None] | None = None,
              log: Callable[[str], None] | None = None) -> SweepResult:
    """Run (or resume) a sweep into ``out_dir``.

    Parameters
    ----------
    spec : SweepSpec
        The sweep (:func:`load_sweep`, then ``with_n``).
    out_dir : path
        ``results.parquet``, ``summary.json``, plots; ``parts/`` while it runs.
    scheduler : str, optional
        ``tcp://HOST:PORT`` of an existing Dask scheduler; default a LocalCluster.
    workers : int, optional
        LocalCluster worker processes (default: one per core); 0 runs in this process
        without Dask (debugging, reference results).
    progress : bool
        A tqdm bar on stderr.
    chunk_size : int, optional
        Points per Dask task (default: about 8 tasks per worker, at most 64 points).
    client : distributed.Client, optional
        Use this client (tests); ``scheduler`` and ``workers`` are then ignored.
    on_chunk : callable, optional
        ``on_chunk(done, total)`` after each finished chunk.
    log : callable, optional
        Where to print the dashboard address and such (default ``print``).

    Returns
    -------
    SweepResult
    """
    say = log or print
    out = Path(out_dir)
    parts = out / "parts"
    parts.mkdir(parents=True, exist_ok=True)
    t0 = time.monotonic()
    pts = points(spec)
    wanted = {p["point_id"] for p in pts}
    existing = _read_rows([out / "results.parquet", *sorted(parts.glob("*.parquet"))]) \
        if (out / "results.parquet").exists() or any(parts.glob("*.parquet")) else []
    done = {r["point_id"]: r for r in existing}
    todo = [p for p in pts if p["point_id"] not in done]
    skipped = len(pts) - len(todo)
    if skipped:
        say(f"sweep {spec.name}: {skipped} of {len(pts)} points already done in {out}")
    dashboard = None
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(pts), initial=skipped, desc=f"sweep {spec.name}", unit="pt",
                   smoothing=0.05)
    try:
        if todo and workers == 0 and client is None and scheduler is None:
            for chunk in _chunks(todo, chunk_size or 16):
                _chunk_done(evaluate_points(spec, chunk), spec, parts, done, bar, on_chunk,
                            len(pts))
        elif todo:
            dashboard = _run_dask(spec, todo, parts, done, bar, scheduler, workers, chunk_size,
                                  client, on_chunk, len(pts), say)
    finally:
        if bar:
            bar.close()
        rows = sorted((r for pid, r in done.items() if pid in wanted), key=lambda r: r["index"])
        if rows:
            _write_parquet(rows, spec, out / "results.parquet")
            for p in parts.glob("*.parquet"):
                p.unlink()
    wall = time.monotonic() - t0
    summary = summarize(rows, spec, wall)
    summary["computed"] = len(todo)
    summary["skipped"] = skipped
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    plot_sweep(rows, spec, out)
    return SweepResult(rows, summary, out, len(todo), skipped, dashboard)


def _save_part(rows: Sequence[Mapping[str, Any]], spec: SweepSpec, parts: Path) -> None:
    key = hashlib.sha256("".join(r["point_id"] for r in rows).encode()).hexdigest()[:20]
    _write_parquet(rows, spec, parts / f"part-{key}.parquet")


def _chunk_done(rows: Sequence[Mapping[str, Any]], spec: SweepSpec, parts: Path,
                done: dict[str, Any], bar: Any, on_chunk: Any, total: int) -> None:
    """Save a computed chunk as a part file, count it done, show the progress."""
    _save_part(rows, spec, parts)
    for r in rows:
        done[r["point_id"]] = r
    if bar:
        bar.update(len(rows))
    if on_chunk:
        on_chunk(len(done), total)


def _run_dask(spec: SweepSpec, todo: Sequence[Mapping[str, Any]], parts: Path,
              done: dict[str, Any], bar: Any, scheduler: str | None, workers: int | None,
              chunk_size: int | None, client: Any, on_chunk: Any, total: int,
              say: Callable[[str], None]) -> str | None:
    from distributed import Client, LocalCluster, as_completed

    cluster = None
    own = client is None
    if client is None:
        if scheduler is not None:
            client = Client(scheduler, timeout="20s")
        else:
            n_workers = workers or os.cpu_count() or 1
            cluster = LocalCluster(n_workers=n_workers, threads_per_worker=1, processes=True,
                                   dashboard_address=":0", silence_logs=logging.CRITICAL)
            client = Client(cluster)
    try:
        dashboard = client.dashboard_link
        n_workers = max(1, len(client.scheduler_info().get("workers", {})))
        say(f"sweep {spec.name}: {len(todo)} points on {n_workers} Dask worker(s) at "
            f"{client.scheduler.address}; dashboard {dashboard}")
        size = chunk_size or max(1, min(64, math.ceil(len(todo) / (8 * n_workers))))
        spec_f = client.scatter(spec, broadcast=True)
        futures = [client.submit(evaluate_points, spec_f, chunk, pure=False, retries=3)
                   for chunk in _chunks(list(todo), size)]
        for fut in as_completed(futures):
            _chunk_done(fut.result(), spec, parts, done, bar, on_chunk, total)
        return dashboard
    finally:
        if own:
            client.close()
            if cluster is not None:
                cluster.close()
