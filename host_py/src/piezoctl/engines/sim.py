"""In-process closed loop: the C controller (cffi) against the emulated plant.

Full state feedback as in the paper: at t_k the controller reads x(t_k) and r(t_k), its
command u_k is held over [t_k, t_k + Ts) (zero-order hold), and the plant advances one
period with fixed-step RK4. With ``[emulator] command_delay = d`` (``Experiment.command_delay``)
the plant gets u_{k-d} over that period instead (0 V for k < d): what a real-time bench
that applies command k from the next period boundary does (d = 1), without the wall clock.
The log's ``u`` is the command computed at t_k.

Two engines run the same loop: ``"c"`` (default) runs the whole experiment in C
(:mod:`piezoctl.engines.batch`: controller_c against the emulator's C plant, record in arrays,
the log written chunk by chunk as the run goes); ``"python"`` steps the C controller from
Python against the Python plant, the reference the C engine is tested against.
"""

from __future__ import annotations

import logging
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from piezoctl_core.experiment import Experiment, check_overrides
from piezoctl_emulator.plant import Plant

from piezoctl.engines.result import RunResult
from piezoctl.laws.controller import Controller, load_controller
from piezoctl.logs.logfiles import open_recorder
from piezoctl.logs.metrics import compute_metrics
from piezoctl.logs.recorder import COLUMNS
from piezoctl.setup import OVERRIDES, Setup, resolve

log = logging.getLogger("piezoctl.sim")

#: The engine :func:`simulate` uses when it is not told (``--engine`` of sim/report/robust).
_default_engine = "c"


def set_default_engine(engine: str) -> None:
    """Make ``engine`` (``"c"`` or ``"python"``) the default of :func:`simulate`, e.g. for
    every run of ``piezoctl report --engine python``."""
    from piezoctl.engines.batch import ENGINES

    global _default_engine
    if engine not in ENGINES:
        raise ValueError(f"engine: must be one of {', '.join(ENGINES)}, got {engine!r}")
    _default_engine = engine


def build_controller(exp: Experiment) -> Controller:
    """The controller an experiment names, with its overrides applied."""
    check_overrides(exp, OVERRIDES)
    return load_controller(exp.controller, exp.Ts, exp.precision, exp.controller_overrides)


class Progress:
    """A progress bar on stderr (tqdm): redrawn in a terminal, at most one update every 5 s
    when stderr is a log file.

    Parameters
    ----------
    label : str
        Shown before the bar.
    total : int
        Number of steps.
    enabled : bool, optional
        False: nothing is written.
    """

    def __init__(self, label: str, total: int, enabled: bool = True) -> None:
        self.label, self.total, self.enabled = label, total, enabled
        self._bar: Any = None
        if enabled:
            from tqdm import tqdm

            tty = sys.stderr.isatty()
            self._bar = tqdm(total=total, desc=label, unit="step", file=sys.stderr,
                             mininterval=0.5 if tty else 5.0, ascii=not tty, leave=True)

    def update(self, done: int) -> None:
        """``done`` of ``total`` steps are finished (the bar closes at ``total``).

        Parameters
        ----------
        done : int
            Steps finished so far.
        """
        if self._bar is None:
            return
        self._bar.update(done - self._bar.n)
        if done >= self.total:
            self._bar.close()
            self._bar = None


def simulate(setup: Setup | Experiment, out_dir: str | Path | None = None,
             progress: bool = False,
             controller_factory: Callable[[Experiment], Controller] | None = None,
             plant: tuple[Any, Any] | None = None,
             perturb: Callable[[int], tuple[float, float, float]] | None = None,
             engine: str | None = None, log_options: Any = None,
             stop_on_interrupt: bool = False, devices: Any = None) -> RunResult:
    """Run an experiment in process; write ``log.csv``, ``metrics.json`` (once, with the
    verdict) and ``plot.png`` to ``out_dir`` when given.

    Parameters
    ----------
    setup : Setup or Experiment
        The resolved setup of the run (:func:`piezoctl.setup.resolve`: plant, law,
        observer, disturbance, bench, checks), or an experiment
        (:meth:`piezoctl_core.experiment.Experiment.load`) resolved here with
        ``controller_factory``, ``plant`` and ``devices`` (the loaders' own validation,
        ``strict=False``).
    out_dir : str or Path, optional
        Folder for ``log.csv``, ``metrics.json`` and ``plot.png`` (created); None: nothing
        written, the result holds the log and metrics.
    progress : bool, optional
        A progress bar on stderr.
    controller_factory : callable, optional
        ``factory(exp) -> Controller``; default: the experiment's preset with its
        overrides. Only with an Experiment. A controller the C loop does not know (a Python one of
        another kind) runs on the Python engine.
    plant : tuple, optional
        ``(PlantParams, MRCModel | None)`` replacing the experiment's plant preset
        (robustness analysis runs the same experiment on perturbed plants). Only with an
        Experiment.
    perturb : callable, optional
        ``perturb(k) -> (d_tip [m], d_Q [C], d_Qdot [A])`` added to the measurements the
        observer sees at sample k (sensitivity analysis, e.g. the impulse response from a
        measurement channel).
    engine : {"c", "python"}, optional
        ``"c"``: the whole loop in C (:mod:`piezoctl.engines.batch`); ``"python"``: the reference
        loop (the same log); None: the default (``"c"``, see :func:`set_default_engine`).
    log_options : piezoctl.logs.logfiles.LogOptions, optional
        Formats, channels, decimation and live feed of the files in ``out_dir``.
    stop_on_interrupt : bool, optional
        True: a KeyboardInterrupt (Ctrl-C, or SIGTERM / SIGHUP under
        :func:`piezoctl.signals.handled`) ends the run as its end would: the samples done
        are the log, metrics.json (with ``exit_code``, ``reason``, ``samples_planned``) and
        the plot are written, and the result's ``stopped`` is the signal's exit code.
        False (default): the log is closed with the samples done and the interrupt
        propagates.
    devices : piezoctl_emulator.devices.DeviceConfig, optional
        The bench's devices in the loop (the observer reads its sensors, the plant gets
        its amplifier's output: the readings of ``run --transport inproc --bench`` in
        lockstep, :func:`piezoctl.engines.batch.run_batch`); needs an observer (``exp.observer``)
        and the C engine. The log's ``y`` stays the true tip. Only with an Experiment
        (a Setup names its ``bench``).

    Returns
    -------
    RunResult
        The log by column (SI units), the metrics, the verdict (the law's with the flags
        noisy / out of range; ``meta["verdict_figures"]`` their figures), the folder written
        and the wall time.
    """
    from piezoctl.engines.batch import ENGINES

    t_wall = time.monotonic()
    if not isinstance(setup, Setup):
        setup = resolve(setup, law=controller_factory, plant=plant, bench=devices, strict=False)
    elif controller_factory is not None or plant is not None or devices is not None:
        raise ValueError("simulate: a Setup names its law, plant and bench; resolve() takes "
                         "controller_factory, plant and devices")
    exp = setup.experiment
    engine = engine or setup.engine or _default_engine
    if engine not in ENGINES:
        raise ValueError(f"engine: must be one of {', '.join(ENGINES)}, got {engine!r}")
    params, hysteresis, ctrl = setup.plant, setup.hysteresis, setup.law
    devices = setup.bench
    if hasattr(ctrl, "set_reference"):  # a reference feedforward (icsmc_ff) needs r', r'', ...
        ctrl.set_reference(exp.reference)
    obs = setup.observer
    dist = setup.disturbance
    ref = exp.reference
    Ts, n, phi_l = exp.Ts, exp.n_steps, params.phi_l
    from piezoctl.engines.learning_host import prepare

    learning = prepare(setup)  # [learning]: the same C as the servo, per sample
    if learning is not None and getattr(ctrl, "driven", False):
        raise ValueError(f"sim {exp.name}: [learning] corrects the reference of a feedback "
                         "law; an open-loop drive has none")
    if devices is not None and (obs is None or engine != "c"):
        raise ValueError(f"sim {exp.name}: the bench's devices need an observer and the C "
                         "engine")
    if engine == "c":
        from piezoctl.engines.batch import supported

        if devices is not None and not supported(ctrl, obs):
            raise ValueError(f"sim {exp.name}: the bench's devices need a controller the C "
                             f"loop runs, not {type(ctrl).__name__}")
        if devices is not None and hysteresis is not None and \
                getattr(hysteresis, "kind", "mrc") != "mrc":
            raise ValueError(f"sim {exp.name}: the bench's devices need the C plant (MRC "
                             "hysteresis)")
        if not supported(ctrl, obs):
            log.info("sim %s: %s is not a controller_c kind; Python engine", exp.name,
                     type(ctrl).__name__)
            engine = "python"
        elif hysteresis is not None and getattr(hysteresis, "kind", "mrc") != "mrc":
            log.info("sim %s: the C plant kernel has only the MRC hysteresis, %s runs on "
                     "the Python engine", exp.name, type(hysteresis).__name__)
            engine = "python"

    out_path = Path(out_dir) if out_dir is not None else None
    if out_path is not None:
        out_path.mkdir(parents=True, exist_ok=True)
        rec = open_recorder(out_path, exp, log_options)
    else:
        rec = _MemoryRecorder()
    bar = Progress(f"sim {exp.name}", n, enabled=progress)
    log.info("sim %s: plant=%s controller=%s %g s at %g Hz", exp.name, exp.plant,
             exp.controller, exp.duration, exp.rate_hz)
    clock = time.monotonic
    t_start = clock()
    true_states: list = []  # with an observer: the true x, to report its estimation error
    if engine == "c":
        data, true_x, stop = _run_c(exp, ctrl, obs, params, hysteresis, dist, rec, bar,
                                    perturb, stop_on_interrupt, devices, learning)
        return _finish(setup, data, true_x if true_x is not None else [], out_path, t_wall,
                       stop, engine, learning)
    plant = Plant(params, hysteresis, Ts=exp.Ts, substeps=exp.substeps)
    plant.reset(exp.x0)
    delay = int(exp.command_delay)
    queue = [0.0] * delay  # slot k % delay: the command of step k - delay
    stop: BaseException | None = None
    # with learning a feedforward law follows its rows r_f + c (the batch engine's numbers)
    ff_rows = (ctrl.feedforward_series(n).tolist() if learning is not None
               and hasattr(ctrl, "step_ff") else None)
    try:
        x = plant.x
        for k in range(n):
            t = k * Ts
            r = ref(t)
            t0 = clock()
            # with an observer the controller sees the estimate from the ideal sensors
            # (tip, Q, dQ/dt), exactly as `piezoctl run` does from the wire
            tip = phi_l * x[0]
            if obs is not None:
                meas = (phi_l * x[0], x[2], x[3])
                if perturb is not None:
                    meas = tuple(a + b for a, b in zip(meas, perturb(k), strict=True))
                xc = obs.correct(meas).x
                tip = meas[0]
                true_states.append(x)
            else:
                xc = x
            if learning is None:
                out = ctrl.step(xc, r)
            else:  # pz_batch.c's order: the correction from this sample's error
                c = learning.step(k, r, tip)
                if ff_rows is not None:
                    out = ctrl.step_ff(xc, learning.law_ref(ff_rows[k][0], c), ff_rows[k][1:])
                else:
                    out = ctrl.step(xc, learning.law_ref(r, c))
                learning.after(k, out.status)
            if obs is not None:
                obs.predict(out.u)
            f_m = dist.value(t)
            rec.append((t, r, phi_l * x[0], out.u, out.u_unsat, xc[0], xc[1], xc[2], xc[3],
                        out.s, out.z, out.fhat, f_m, out.status, t0 - t_start, clock() - t0))
            u_a = out.u
            if delay:
                u_a, queue[k % delay] = queue[k % delay], out.u
            x = plant.step(u_a, f_m)
            if k % 2000 == 0:
                bar.update(k)
        bar.update(n)
    except KeyboardInterrupt as exc:  # Ctrl-C, SIGTERM, SIGHUP: keep the samples done
        if not stop_on_interrupt:
            raise
        stop = exc
    finally:
        rec.close()
    data = rec.array()
    return _finish(setup, data, true_states[:len(data["t"])], out_path, t_wall, stop, engine,
                   learning)


def _run_c(exp: Experiment, ctrl: Controller, obs: Any, params: Any, hysteresis: Any,
           dist: Any, rec: Any, bar: Progress,
           perturb: Callable[[int], tuple[float, float, float]] | None,
           stop_on_interrupt: bool = False, devices: Any = None, learning: Any = None
           ) -> tuple[dict[str, np.ndarray], np.ndarray | None, BaseException | None]:
    """The experiment in C (:func:`piezoctl.engines.batch.run_batch`); the log chunk by chunk.
    With ``stop_on_interrupt`` a KeyboardInterrupt returns the chunks done (no true
    states) and the interrupt instead of raising it."""
    from piezoctl.engines.batch import disturbance_series, reference_series, run_batch

    Ts, n = exp.Ts, exp.n_steps
    pert = None
    if perturb is not None and obs is not None:
        pert = np.array([perturb(k) for k in range(n)], dtype=float).reshape(n, 3)

    done: list[Any] = [None, 0]  # the record so far and the steps in it

    def on_chunk(block: np.ndarray, k0: int, k1: int) -> None:
        from piezoctl import signals

        with signals.deferred():  # the chunk in log.csv is the chunk counted done
            if not isinstance(rec, _MemoryRecorder):
                rec.append_block(block[k0:k1])
            done[:] = block, k1
        bar.update(k1)

    try:
        run = run_batch(ctrl, obs, params, hysteresis.copy() if hysteresis else None, Ts=Ts,
                        n=n, substeps=exp.substeps, x0=exp.x0,
                        r=reference_series(exp.reference, n, Ts),
                        f_m=disturbance_series(dist, n, Ts), precision=exp.precision,
                        perturb=pert, on_chunk=on_chunk, command_delay=exp.command_delay,
                        devices=devices, learning=learning)
    except KeyboardInterrupt as exc:  # Ctrl-C, SIGTERM, SIGHUP: the chunks done
        if not stop_on_interrupt:
            raise
        block, k = done
        rows = block[:k] if block is not None else np.zeros((0, len(COLUMNS)))
        return {c: rows[:, i] for i, c in enumerate(COLUMNS)}, None, exc
    finally:
        rec.close()
    return run.log(), run.x_true, None


def _finish(setup: Setup, data: dict[str, np.ndarray], true_states: Any,
            out_path: Path | None, t_wall: float, stop: BaseException | None = None,
            engine: str = "c", learning: Any = None) -> RunResult:
    """Metrics, the verdict, metrics.json (written once) and the plots from a finished (or
    stopped: ``stop``) run's log."""
    exp, ctrl = setup.experiment, setup.law
    Ts = exp.Ts
    metrics = compute_metrics(data, ctrl.params.u_limit, Ts) if data["t"].size else \
        {"n_samples": 0}
    stopped = 0
    if stop is not None:
        from piezoctl import signals

        stopped = signals.exit_code(stop)
        metrics.update(exit_code=stopped, reason=signals.reason(stopped),
                       samples_planned=exp.n_steps)
        log.warning("sim %s: %s at sample %d of %d; the samples done are written",
                    exp.name, signals.reason(stopped), metrics["n_samples"], exp.n_steps)
    if len(true_states):
        err = np.column_stack([data[c] for c in ("q", "qdot", "Q", "Qdot")]) - np.array(true_states)
        for name, col in zip(("q", "qdot", "Q", "Qdot"), err.T, strict=True):
            metrics[f"observer_rms_error_{name}"] = float(np.sqrt(np.mean(col**2)))
    if learning is not None:  # the table into the run folder, the record into metrics.json
        if stopped:
            learning.stop(int(metrics["n_samples"]))
        metrics["learning"] = learning.finish(data, out_path, exp.rate_hz)
    verdict, figs = _judge(setup, data, metrics, stopped)
    meta = {"experiment": exp.name, "source": exp.source, "plant": exp.plant,
            "controller": exp.controller, "observer": exp.observer,
            "precision": exp.precision,
            "rate_hz": exp.rate_hz, "duration_s": exp.duration}
    if out_path is not None:
        from piezoctl.logs.judge import metrics_record, write_metrics
        from piezoctl.logs.plots import plot_run, run_title

        write_metrics(out_path / "metrics.json",
                      metrics_record({**meta, **metrics}, setup.overrides, verdict, figs))
        if data["t"].size:
            plot_run(data, out_path / "plot.png", run_title(exp), ctrl.params.u_limit, exp=exp,
                     metrics=metrics)
        if len(true_states):
            from piezoctl.logs.plotting import plot_observer

            plot_observer(data, np.array(true_states), out_path / "observer.png",
                          title=f"{exp.name}: observer {exp.observer}")
    if learning is not None:  # the learned table, also without a folder
        meta["learning_table"] = learning.ilc.table()
    return RunResult(log=data, metrics=metrics, verdict=verdict,
                     meta={**meta, "engine": engine, "verdict_figures": figs}, experiment=exp,
                     out_dir=out_path, exit_code=stopped,
                     reason=metrics.get("reason", "completed"),
                     wall_time_s=time.monotonic() - t_wall)


def _judge(setup: Setup, data: dict[str, np.ndarray], metrics: dict[str, Any],
           stopped: int) -> tuple[Any, dict[str, Any] | None]:
    """The run's verdict (the law's own, :func:`piezoctl.logs.verdict.sim_verdict`, with
    the flags of :func:`piezoctl.logs.judge.judge_with_flags`) and the flags' figures;
    a stopped run's is :class:`~piezoctl.logs.judge.Interrupted`."""
    from piezoctl.logs.judge import Interrupted, judge_with_flags
    from piezoctl.logs.verdict import sim_verdict

    exp, c = setup.experiment, setup.checks
    if stopped:
        return Interrupted(f"{metrics['reason']} at sample {metrics['n_samples']} of "
                           f"{exp.n_steps}", stopped), None
    return judge_with_flags(exp, data, sim_verdict(data, c.u_limit), u_limit=c.u_limit,
                            driven=c.driven, front_end=c.front_end,
                            slew_v_per_s=c.slew_v_per_s)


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
