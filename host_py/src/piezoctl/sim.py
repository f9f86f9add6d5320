"""In-process closed loop: the C controller (cffi) against the emulated plant.

Full state feedback as in the paper: at t_k the controller reads x(t_k) and r(t_k), its
command u_k is held over [t_k, t_k + Ts) (zero-order hold), and the plant advances one
period with fixed-step RK4.
"""

from __future__ import annotations

import json
import logging
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from piezoctl_emulator.disturbance import make_disturbance
from piezoctl_emulator.plant import Plant
from piezoctl_emulator.presets import load_plant

from piezoctl.controller import Controller, load_controller
from piezoctl.experiment import Experiment, check_overrides
from piezoctl.metrics import compute_metrics
from piezoctl.recorder import COLUMNS, Recorder

log = logging.getLogger("piezoctl.sim")

OVERRIDES = {"use_fhat": bool, "antiwindup": bool, "u_limit": float}


def build_controller(exp: Experiment) -> Controller:
    """The controller an experiment names, with its overrides applied."""
    check_overrides(exp, OVERRIDES)
    return load_controller(exp.controller, exp.Ts, exp.precision, exp.controller_overrides)


@dataclass
class SimResult:
    """What a simulation produced: the log by column, metrics, and the files written."""

    experiment: Experiment
    log: dict[str, np.ndarray]
    metrics: dict[str, float]
    out_dir: Path | None
    wall_time_s: float


class Progress:
    """A progress line on stderr, at most every 0.5 s of wall time."""

    def __init__(self, label: str, total: int, enabled: bool = True) -> None:
        self.label, self.total, self.enabled = label, total, enabled
        self._last = 0.0
        self._t0 = time.monotonic()

    def update(self, done: int) -> None:
        now = time.monotonic()
        tty = sys.stderr.isatty()
        every = 0.5 if tty else 5.0  # a log file gets a line every 5 s, a terminal one line
        if self.enabled and (now - self._last >= every or done == self.total):
            self._last = now
            pct = 100.0 * done / self.total
            line = f"{self.label}: {pct:5.1f}% ({done}/{self.total} steps, {now - self._t0:.1f} s)"
            sys.stderr.write(("\r" + line + ("\n" if done == self.total else "")) if tty
                             else line + "\n")
            sys.stderr.flush()


def simulate(exp: Experiment, out_dir: str | Path | None = None, progress: bool = False,
             controller_factory: Callable[[Experiment], Controller] = build_controller,
             plant: tuple[Any, Any] | None = None,
             perturb: Callable[[int], tuple[float, float, float]] | None = None) -> SimResult:
    """Run an experiment in process; write ``log.csv``, ``metrics.json`` and ``plot.png``
    to ``out_dir`` when given.

    ``plant`` = ``(PlantParams, MRCModel | None)`` replaces the experiment's plant preset
    (robustness analysis runs the same experiment on perturbed plants). ``perturb(k)``
    adds to the measurements (tip, Q, dQ/dt) the observer sees at sample k (sensitivity
    analysis, e.g. the impulse response from a measurement channel).
    """
    t_wall = time.monotonic()
    params, hysteresis = plant if plant is not None else load_plant(exp.plant)
    plant = Plant(params, hysteresis, Ts=exp.Ts, substeps=exp.substeps)
    plant.reset(exp.x0)
    ctrl = controller_factory(exp)
    obs = None
    if exp.observer is not None:
        from piezoctl.observer import load_observer

        obs = load_observer(exp.observer, exp.Ts, exp.precision)
        obs.reset()
    dist = make_disturbance(exp.disturbance, exp.Ts)
    ref = exp.reference
    Ts, n, phi_l = exp.Ts, exp.n_steps, params.phi_l

    out_path = Path(out_dir) if out_dir is not None else None
    if out_path is not None:
        out_path.mkdir(parents=True, exist_ok=True)
        rec = Recorder(out_path / "log.csv")
    else:
        rec = _MemoryRecorder()
    bar = Progress(f"sim {exp.name}", n, enabled=progress)
    log.info("sim %s: plant=%s controller=%s %g s at %g Hz", exp.name, exp.plant,
             exp.controller, exp.duration, exp.rate_hz)
    clock = time.monotonic
    t_start = clock()
    true_states: list = []  # with an observer: the true x, to report its estimation error
    try:
        x = plant.x
        for k in range(n):
            t = k * Ts
            r = ref(t)
            t0 = clock()
            # with an observer the controller sees the estimate from the ideal sensors
            # (tip, Q, dQ/dt), exactly as `piezoctl run` does from the wire
            if obs is not None:
                meas = (phi_l * x[0], x[2], x[3])
                if perturb is not None:
                    meas = tuple(a + b for a, b in zip(meas, perturb(k), strict=True))
                xc = obs.correct(meas).x
                true_states.append(x)
            else:
                xc = x
            out = ctrl.step(xc, r)
            if obs is not None:
                obs.predict(out.u)
            f_m = dist.value(t)
            rec.append((t, r, phi_l * x[0], out.u, out.u_unsat, xc[0], xc[1], xc[2], xc[3],
                        out.s, out.z, out.fhat, f_m, out.status, t0 - t_start, clock() - t0))
            x = plant.step(out.u, f_m)
            if k % 2000 == 0:
                bar.update(k)
        bar.update(n)
    finally:
        rec.close()
    data = rec.array()
    metrics = compute_metrics(data, ctrl.params.u_limit, Ts)
    if true_states:
        err = np.column_stack([data[c] for c in ("q", "qdot", "Q", "Qdot")]) - np.array(true_states)
        for name, col in zip(("q", "qdot", "Q", "Qdot"), err.T, strict=True):
            metrics[f"observer_rms_error_{name}"] = float(np.sqrt(np.mean(col**2)))
    if out_path is not None:
        from piezoctl.plotting import plot_run

        meta = {"experiment": exp.name, "source": exp.source, "plant": exp.plant,
                "controller": exp.controller, "observer": exp.observer,
                "precision": exp.precision,
                "rate_hz": exp.rate_hz, "duration_s": exp.duration}
        (out_path / "metrics.json").write_text(json.dumps({**meta, **metrics}, indent=2) + "\n")
        plot_run(data, out_path / "plot.png", title=f"{exp.name} ({exp.controller})",
                 u_limit=ctrl.params.u_limit)
        if true_states:
            from piezoctl.plotting import plot_observer

            plot_observer(data, np.array(true_states), out_path / "observer.png",
                          title=f"{exp.name}: observer {exp.observer}")
    return SimResult(exp, data, metrics, out_path, time.monotonic() - t_wall)


class _MemoryRecorder:
    """The Recorder interface without a file (library use, tests)."""

    def __init__(self) -> None:
        self._rows: list = []

    def append(self, row) -> None:
        self._rows.append(row)

    def close(self) -> None:
        pass

    def array(self) -> dict[str, np.ndarray]:
        data = np.array(self._rows, dtype=float).reshape(-1, len(COLUMNS))
        return {c: data[:, i] for i, c in enumerate(COLUMNS)}
