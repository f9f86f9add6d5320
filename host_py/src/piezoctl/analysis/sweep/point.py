"""One point on a worker: the drawn plant, the linearised check and the nonlinear run in
C (:func:`evaluate_point`), with per-process caches of what the points share."""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import fields, replace
from typing import Any

import numpy as np
from piezoctl_core.config import ConfigError
from piezoctl_core.experiment import Experiment

from piezoctl.analysis.sweep.spec import PARAMETERS, SweepSpec

_CACHE: dict[Any, Any] = {}


def _cached(key: Any, make: Callable[[], Any]) -> Any:
    if key not in _CACHE:
        if len(_CACHE) > 256:
            _CACHE.clear()
        _CACHE[key] = make()
    return _CACHE[key]


def _controller_params(exp: Experiment, changes: Mapping[str, float]) -> tuple[Any, Any]:
    """(controller factory, key) for the experiment's controller with grid changes."""
    from piezoctl.engines.sim import build_controller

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
    """One row: the point's values, the linearised check and the nonlinear run's figures.

    Parameters
    ----------
    spec : SweepSpec
        The sweep.
    point : mapping
        The point (:func:`piezoctl.analysis.sweep.spec.points`): ``factors`` (coefficient name ->
        factor of its nominal value) and ``grid`` (``plant.X`` / ``controller.X`` /
        reference key -> value).
    """
    from piezoctl_emulator.plant import Plant
    from piezoctl_emulator.presets import load_plant

    from piezoctl.analysis.robust import closed_loop_matrix, controller_jacobian
    from piezoctl.engines.batch import disturbance_series, reference_series, run_batch
    from piezoctl.laws.controller import FAULT_MASK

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
    """Rows for a chunk of points (one Dask task).

    Parameters
    ----------
    spec : SweepSpec
        The sweep.
    pts : sequence of mapping
        The chunk's points (see :func:`evaluate_point`).
    """
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1):  # 5x5 matrices: BLAS threads only cost
        return [evaluate_point(spec, p) for p in pts]
