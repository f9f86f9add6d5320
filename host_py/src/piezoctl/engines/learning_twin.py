"""The learning feedforward on the float32 twin of the target's servo (issue 21,
docs/learning.md): the model's loop for the learning filter and its convergence check, a
learning run, and the figures the issue asks for (peak error over the last period, the
triangle's linearity over the central 80 % of each ramp).

The twin is :func:`piezoctl.engines.servo_reference.simulate_servo` (the servo's per-sample
code with the host's float32 C, the emulator's plant, devices and ADC / DAC); the learning
is the C of ``pz/pz_ilc.h`` (:class:`piezoctl.laws.learning.Ilc`), the code the target runs.
"""

from __future__ import annotations

import dataclasses
import math
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from piezoctl.engines.servo_reference import simulate_servo
from piezoctl.laws.learning import Ilc, IlcParams, convergence, harmonics_for, robust_filter

__all__ = ["LearningRun", "learning_params", "loop_response", "mismatched_plant",
           "run_learning", "tracking_figures", "warm_periods"]

#: The probe's peak for the loop's response [m] (small against 10 um, large against the ADC).
PROBE_M = 3e-7


def warm_periods(exp: Any) -> int:
    """Whole periods before the learning starts: those the start of the reference's
    feedforward smoothing covers (1 at least: the first period's transient is not a
    repeating error).

    Parameters
    ----------
    exp : Experiment
        With ``exp.learning`` (its ``n``).
    """
    from piezoctl.laws.controller import load_controller

    n = exp.learning["n"]
    ctrl = load_controller(exp.controller, exp.Ts, "f64", exp.controller_overrides)
    smooth = float(getattr(ctrl.params, "smooth_s", 0.0))
    return max(1, math.ceil(smooth * exp.rate_hz / n - 1e-9))


def _frozen(params: IlcParams, table: np.ndarray | None = None) -> Ilc:
    ilc = Ilc(dataclasses.replace(params, table=None, limit=max(params.limit, 1e-5)), "f32")
    if table is not None:
        ilc.load(table)
    ilc.freeze()
    return ilc


def loop_response(exp: Any, observer: str, harmonics: int, *, devices: Any = None,
                  periods: int = 3, seed: int = 0) -> np.ndarray:
    """The loop the learning acts on (correction added to the reference -> true tip) at the
    harmonics 0..H of the period, on the twin: a random-phase multisine of every harmonic
    (peak :data:`PROBE_M`) as a frozen table, its response against the run without it, in
    periodic steady state after ``periods`` warm periods.

    Parameters
    ----------
    exp : Experiment
        With ``exp.learning``; its plant is the design model for the learning filter (or
        a mismatched plant, :func:`mismatched_plant`, for a robustness check).
    observer : str
        Observer preset.
    harmonics : int
        H.
    devices : DeviceConfig, optional
        Default ideal (the model).
    periods : int, optional
        Warm periods before the measured one.
    seed : int, optional
        The probe's phases.

    Returns
    -------
    ndarray, complex, shape (H + 1,)
    """
    n = exp.learning["n"]
    base = IlcParams(n=n, L=(0.0,) * (harmonics + 1), Q=(1.0,) * (harmonics + 1))
    rng = np.random.default_rng(seed)
    spec = np.zeros(n // 2 + 1, dtype=complex)
    spec[:harmonics + 1] = np.exp(1j * rng.uniform(0, 2 * np.pi, harmonics + 1))
    spec[0] = 1.0
    probe = np.fft.irfft(spec, n)
    probe *= PROBE_M / np.max(np.abs(probe))
    short = exp.with_overrides({"experiment.duration": (periods + 1) * n / exp.rate_hz}) \
        if exp.source else exp
    short = dataclasses.replace(short, plant=exp.plant)
    ys = []
    for table in (None, probe):
        ilc = _frozen(base, table)
        cols = simulate_servo(short, devices, observer=observer, learning=ilc,
                              n=(periods + 1) * n)
        ys.append(cols["y_true"][-n:])
    applied = np.fft.rfft(_frozen(base, probe).table())
    return (np.fft.rfft(ys[1] - ys[0]) / applied)[:harmonics + 1]


def learning_params(exp: Any, observer: str, P_model: np.ndarray | None = None,
                    P_corners: list[np.ndarray] | None = None
                    ) -> tuple[IlcParams, np.ndarray | None]:
    """The experiment's learning with its filter made from the model's loop: with
    ``[learning] robust = r`` > 0 (default 0.1) the filter must also converge on the
    plants +-r off the model (:func:`piezoctl.laws.learning.robust_filter`).

    Parameters
    ----------
    exp : Experiment
        With ``exp.learning``.
    observer : str
        Observer preset (for :func:`loop_response`).
    P_model : ndarray, optional
        The model's loop (measured once, e.g. for several runs); None: measured here when
        ``[learning] inverse = true``.
    P_corners : list of ndarray, optional
        The corner plants' loops (default measured here when ``robust`` > 0).

    Returns
    -------
    (IlcParams, ndarray or None)
        The parameters and the model's loop used.
    """
    lr = exp.learning
    H = harmonics_for(lr["filter"], lr["n"] / exp.rate_hz, lr["n"])
    if not lr.get("inverse", True):
        return IlcParams.from_experiment(exp, None), None
    if P_model is None:
        P_model = loop_response(exp, observer, H)
    rob = lr.get("robust", 0.1)
    if rob <= 0:
        return IlcParams.from_experiment(exp, P_model), P_model
    if P_corners is None:
        P_corners = [loop_response(mismatched_plant(exp, s), observer, H) for s in (rob, -rob)]
    L, Q = robust_filter(P_model, P_corners, lr["gain"])
    base = IlcParams.from_experiment(exp, P_model)
    return dataclasses.replace(base, L=tuple(complex(v) for v in L),
                               Q=tuple(float(v) for v in Q)), P_model


def mismatched_plant(exp: Any, scale: float) -> Any:
    """``exp`` on its plant with m, k2 scaled by 1 + scale and k, k1, k3 by 1 - scale (a
    plant that differs from the design model; the controller keeps its nominal plant).

    Parameters
    ----------
    exp : Experiment
        The experiment.
    scale : float
        E.g. +0.1 or -0.1.

    Returns
    -------
    Experiment
        A copy whose ``plant`` is a temporary file.
    """
    from piezoctl_core.config import load_toml, resolve_preset

    path = resolve_preset("plants", exp.plant)
    doc = load_toml(path)
    p = doc["plant"]
    for key, s in (("m", 1 + scale), ("k2", 1 + scale), ("k", 1 - scale), ("k1", 1 - scale),
                   ("k3", 1 - scale)):
        p[key] = float(p[key]) * s
    p["name"] = f"{p.get('name', 'plant')}_x{1 + scale:g}"
    lines = []
    for table, body in doc.items():
        lines.append(f"[{table}]")
        for k, v in body.items():
            lines.append(f"{k} = {v!r}" if not isinstance(v, str) else f'{k} = "{v}"')
    tmp = Path(tempfile.mkdtemp(prefix="pz_mismatch_")) / f"{p['name']}.toml"
    tmp.write_text("\n".join(lines) + "\n")
    return dataclasses.replace(exp, plant=str(tmp))


@dataclass
class LearningRun:
    """A twin run with learning: the log columns, the learning and its figures.

    Attributes
    ----------
    cols : dict
        :func:`simulate_servo`'s columns (``c`` the correction).
    ilc : Ilc
        The learning after the run (``table()``, ``frozen_why()``).
    figures : dict
        :func:`tracking_figures` of the last period.
    per_period : list of float
        The peak |y_true - r| of every whole period [% of the reference's amplitude].
    convergence : float or None
        max_h |Q_h (1 - L_h P_h)| with the model's P (None: no model).
    """

    cols: dict[str, np.ndarray]
    ilc: Ilc
    figures: dict[str, float]
    per_period: list[float]
    convergence: float | None


def run_learning(exp: Any, *, observer: str, devices: Any = None, learn: bool = True,
                 periods: int | None = None, P_model: np.ndarray | None = None,
                 plant_exp: Any = None) -> LearningRun:
    """Run ``exp`` on the twin with its learning (or, ``learn=False``, the same loop with
    the table frozen at 0: the feedforward / feedback alone).

    Parameters
    ----------
    exp : Experiment
        With ``exp.learning``.
    observer : str
        Observer preset.
    devices : DeviceConfig, optional
        The bench (default ideal).
    learn : bool, optional
        False: the table stays 0.
    periods : int, optional
        Periods to run after the warm ones (default ``[learning] periods`` + 1: the last
        is measured).
    P_model : ndarray, optional
        The model's loop (default measured, :func:`loop_response`).
    plant_exp : Experiment, optional
        The same experiment on another plant (:func:`mismatched_plant`); the learning
        filter stays the design model's.

    Returns
    -------
    LearningRun
    """
    params, P_model = learning_params(exp, observer, P_model) if learn else (
        IlcParams(n=exp.learning["n"]), None)
    n = params.n
    warm = warm_periods(exp)
    run_p = (exp.learning["periods"] + 1) if periods is None else periods
    total = (warm + run_p) * n
    ilc = Ilc(params, "f32")
    if not learn:
        ilc.freeze()
    world = plant_exp if plant_exp is not None else exp
    cols = simulate_servo(world, devices, observer=observer, learning=ilc, n=total,
                          learn_from=warm * n)
    err = cols["y_true"] - cols["r"]
    amp = _amplitude(exp)
    per = [float(np.max(np.abs(err[j * n:(j + 1) * n])) / amp * 100) for j in range(total // n)]
    conv = None
    if P_model is not None:
        conv = float(convergence(P_model, np.array(params.L), np.array(params.Q)).max())
    return LearningRun(cols, ilc, tracking_figures(exp, cols["r"][-n:], cols["y_true"][-n:]),
                       per, conv)


def _amplitude(exp: Any) -> float:
    ref = exp.reference
    return abs(ref.wave.amplitude if ref.wave is not None else ref.amplitude)


def tracking_figures(exp: Any, r: np.ndarray, y: np.ndarray) -> dict[str, float]:
    """The issue's figures over one period of reference ``r`` and true tip ``y``.

    Parameters
    ----------
    exp : Experiment
        For the reference's kind and amplitude.
    r, y : ndarray
        One period [m].

    Returns
    -------
    dict
        ``peak_pct`` (peak |y - r| / amplitude), and for a triangle ``ramp_pct`` (peak
        |y - r| over the central 80 % of each ramp / peak-to-peak).
    """
    e = np.abs(y - r)
    amp = _amplitude(exp)
    out = {"peak_pct": float(np.max(e) / amp * 100), "peak_m": float(np.max(e))}
    if exp.reference.kind == "triangle":
        n = len(r)
        k = np.arange(n)
        ph = (k / n) % 1.0  # the triangle: up over [0, 0.25) and [0.75, 1), down in between
        up = (((ph + 0.25) % 1.0) >= 0.05) & (((ph + 0.25) % 1.0) <= 0.45)
        down = (ph >= 0.30) & (ph <= 0.70)
        mask = up | down
        out["ramp_pct"] = float(np.max(e[mask]) / (2 * amp) * 100)
    return out
