"""The host loop: measurement -> observer -> C controller -> command, at a fixed rate,
over any :mod:`piezoctl.link.transport`.

Safety (docs/decisions/007-host-loop-safety.md): on Ctrl-C, SIGTERM or SIGHUP
(:mod:`piezoctl.signals`), a link error, a sensor fault (non-finite, out of range, stale or
missing sequence number) or a Fault frame, the loop ramps the command to 0 V, stops and
returns a non-zero exit code with the reason. The log is flushed at least every 0.1 s, so
a killed process leaves a readable log.
"""

from __future__ import annotations

import logging
import math
from pathlib import Path
from typing import Any

import numpy as np
from piezoctl_core.experiment import Experiment

from piezoctl.engines.host_loop import (  # noqa: F401 - also read as runner.X
    EXIT_CONFIG,
    EXIT_DEVICE,
    EXIT_INTERRUPT,
    EXIT_LINK,
    EXIT_OK,
    EXIT_SENSOR,
    RemoteStepper,
    Stop,
    _python_loop,
    check_measurement,
)
from piezoctl.engines.result import RunResult
from piezoctl.engines.rtloop import FIRST_SAMPLE_TIMEOUT
from piezoctl.engines.sim import Progress
from piezoctl.link.sensor_limits import (  # noqa: F401 - also read as runner.X
    CHARGE_RANGE_C,
    CURRENT_RANGE_A,
    DEVICE_FAULT_BITS,
    TIP_RANGE_M,
)
from piezoctl.link.transport import Transport
from piezoctl.logs.logfiles import open_recorder
from piezoctl.logs.metrics import compute_metrics
from piezoctl.setup import Setup, feedforward_table, resolve  # noqa: F401 - runner.feedforward_table

log = logging.getLogger("piezoctl.run")

#: Lockstep dead-peer timeout [s] (wall clock, the only one in lockstep): long enough that a
#: host or bench paused by a loaded machine (stalls of 1-2 s were seen on a shared 2-core VM)
#: is not taken for a dead peer, short enough that a dead one stops the run promptly.
LOCKSTEP_LINK_TIMEOUT_S = 5.0


LOOPS = ("auto", "c", "python")
#: The log columns a remote stepper does not give (the state estimate and the law's
#: internals stay on the target): NaN by construction, not judged by the verdict.
NOT_LOGGED_REMOTE = ("u_unsat", "q", "qdot", "Q", "Qdot", "s", "z", "fhat")


def run_experiment(setup: Setup | Experiment, transport: Transport, out_dir: str | Path,
                   observer: str | None = None, clock: str = "lockstep", read_timeout: float | None = None,
                   ramp_steps: int = 20, progress: bool = True,
                   remote: RemoteStepper | None = None, loop: str = "auto",
                   rt_priority: int | None = None, lock_memory: bool | None = None,
                   log_options: Any = None, bench_info: Any = None, live: Any = None,
                   **c_loop_options: Any) -> RunResult:
    """Run ``exp`` through ``transport``; write log.csv, metrics.json, plot.png to out_dir.

    Before sample 0 and before anything is written, the bench's rate, clock mode and
    protocol version are checked against the run (:func:`piezoctl.link.bench_check.check_bench`
    raises :class:`~piezoctl.link.bench_check.BenchMismatch`, exit 2 or 3).

    Parameters
    ----------
    setup : Setup or Experiment
        The resolved setup of the run (:func:`piezoctl.setup.resolve` with its
        ``observer``: law, observer, feedforward table, checks), or an experiment
        (controller, reference, duration [s], rate [Hz]) resolved here with ``observer``.
    transport : Transport
        The link to the bench (:func:`piezoctl.link.transport.open_transport`,
        :class:`~piezoctl.link.transport.InprocTransport`, ``SerialTransport``, ``CanTransport``).
    out_dir : str or Path
        Folder for ``log.csv``, ``metrics.json`` and ``plot.png`` (created).
    observer : str, optional
        Observer preset name or TOML file (``config/observers/``), e.g. ``"paper_kalman"``;
        needed with an Experiment without one (a Setup names its observer).
    clock : {"lockstep", "realtime"}, optional
        Lockstep: the bench advances one period per command; realtime: paced by the wall
        clock.
    read_timeout : float, optional
        Seconds to wait for a measurement before the link is declared lost (default: the
        clock mode's).
    ramp_steps : int, optional
        Control periods of the ramp to 0 V after a fault or a stop.
    progress : bool, optional
        A progress bar on stderr.
    remote : RemoteStepper, optional
        Runs the control step (observer + controller) remotely, e.g. on the firmware; the
        host still checks every sample, logs and keeps the safety.
    loop : {"auto", "c", "python"}, optional
        ``"c"``: every per-sample operation in the C loop of :mod:`piezoctl.engines.rtloop` (a
        transport with a file descriptor: serial, pty, TCP); ``"python"``: the reference
        loop; ``"auto"`` (default): C where it can run, else Python (CAN, inproc, a remote
        stepper).
    rt_priority : int, optional
        SCHED_FIFO priority of the C loop; default 80 in real time, off in lockstep.
    lock_memory : bool, optional
        mlockall for the C loop; default True in real time, False in lockstep.
    log_options : piezoctl.logs.logfiles.LogOptions, optional
        Formats, channels, decimation and live feed of the files.
    bench_info : dict, optional
        What the bench said at connect (:func:`piezoctl.link.bench_check.query_bench`); None:
        asked here.
    live : piezoctl.serve.live.LiveChanges, optional
        Changes taken while the loop runs (``piezoctl serve``; the Python loop only).
    **c_loop_options
        Passed to the C loop (:mod:`piezoctl.engines.rtloop`).

    Returns
    -------
    RunResult
        Exit code (the codes of ``piezoctl run``), reason, steps done, metrics, log, and
        the verdict of a completed run (:func:`piezoctl.logs.verdict.run_verdict` with the
        flags; ``meta["verdict_figures"]`` their figures, also of a stopped run).
    """
    from piezoctl.engines.rtloop import CLoopUnavailable, controller_binding, transport_fd
    from piezoctl.link.bench_check import bench_summary, check_bench, query_bench

    if loop not in LOOPS:
        raise ValueError(f"loop must be one of {', '.join(LOOPS)}, got {loop!r}")
    if not isinstance(setup, Setup):
        if observer is None and setup.observer is None:
            raise ValueError(f"run {setup.name}: name an observer (the host loop estimates "
                             "the state from the measurements)")
        setup = resolve(setup, observer=observer, strict=False)
    exp = setup.experiment
    if setup.observer is None:
        raise ValueError(f"run {exp.name}: the setup names no observer (the host loop "
                         "estimates the state from the measurements)")
    observer = setup.observer_name
    Ts, n = exp.Ts, exp.n_steps
    ctrl = setup.law
    ff = setup.feedforward
    if ff is not None and remote is not None:
        raise ValueError(f"{exp.controller!r} is kind icsmc_ff (reference feedforward): a "
                         "remote stepper runs the feedback law only; run it on the host "
                         "(no --remote)")
    if remote is not None and getattr(ctrl, "driven", False):
        raise ValueError(f"{exp.controller!r} is an open-loop drive ([controller.drive]): a "
                         "remote stepper runs its own feedback law and would not play it; "
                         "run it on the host (no --remote)")
    obs = setup.observer
    from piezoctl.engines.learning_host import prepare

    learning = prepare(setup)  # [learning]: the same pz_ilc C in both loops
    if learning is not None and (remote is not None or getattr(ctrl, "driven", False)):
        raise ValueError(f"run {exp.name}: [learning] corrects the reference of the host's "
                         "feedback law: not with a remote stepper or an open-loop drive")
    use_c = False
    if live is not None and loop != "python":
        raise ValueError("live changes are taken by the Python loop only (loop='python')")
    if loop != "python":
        try:
            if remote is not None:
                raise CLoopUnavailable("a remote stepper runs in the Python loop")
            transport_fd(transport)
            controller_binding(ctrl, obs.lib)
            use_c = True
        except CLoopUnavailable as exc:
            if loop == "c":
                raise ValueError(f"--loop c: {exc}") from None
    if read_timeout is None:
        read_timeout = LOCKSTEP_LINK_TIMEOUT_S if clock == "lockstep" else max(10 * Ts, 0.02)
    if bench_info is None:
        bench_info = query_bench(transport, max(read_timeout, FIRST_SAMPLE_TIMEOUT))
    check_bench(bench_info, exp.rate_hz, clock, transport.name, exp.name)
    inproc = transport.name == "inproc"
    if clock == "realtime" and hasattr(transport, "set_sample_period"):
        transport.set_sample_period(Ts)  # CAN: gaps measured from the arrival times
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rec = open_recorder(out, exp, log_options)
    bar = Progress(f"run {exp.name} [{transport.name}]", n, enabled=progress)
    try:
        if use_c:
            from piezoctl.engines.rtloop import run_c_loop

            realtime = clock == "realtime"
            ref = np.array([exp.reference(k * Ts) for k in range(n)], dtype=float)

            def rows(batch: list[tuple]) -> None:
                for row in batch:
                    rec.append(row)

            res = run_c_loop(transport, ctrl, obs, ref, Ts, clock, read_timeout, ramp_steps,
                             rows, lambda k: bar.update(k - k % 1000),
                             rt_priority=(80 if realtime else 0) if rt_priority is None
                             else rt_priority,
                             lock_memory=realtime if lock_memory is None else lock_memory,
                             feedforward=ff, learning=learning, **c_loop_options)
        else:
            res = _python_loop(exp, transport, ctrl, obs, rec, bar, clock, read_timeout,
                               ramp_steps, remote, ff, live, learning)
        if res.code == EXIT_OK:
            bar.update(n)
        else:
            log.error("stopping at sample %d: %s", res.k, res.reason)
            if res.ramped:
                log.info("output ramped to 0 V")
            else:
                log.warning("could not ramp to 0 V (%s); relying on the amplifier watchdog",
                            res.ramp_error)
    finally:
        # the bench first: a server drops a client that stays silent while a long log is
        # flushed on a loaded machine, and the next client should not wait for the disk
        transport.close()
        if remote is not None:
            remote.close()
        rec.close()
    code, reason = res.code, res.reason

    data = rec.array()
    metrics: dict[str, Any] = {}
    if data["t"].size:
        metrics = compute_metrics(data, ctrl.params.u_limit, Ts)
        metrics.update(loop_timing(data, Ts, clock))
    from piezoctl.logs.verdict import sample_loss

    # missed samples: samples of the run without a row in the log (a completed run: of all
    # n; a stopped one: up to its last row), the definition the verdict and the plot use
    loss = sample_loss(data["t"], Ts, n if code == EXIT_OK else None)
    c = transport.counters
    counters = {"dropped": c.dropped, "faults": c.faults, "commands": c.commands,
                **res.counters}
    metrics.update({"exit_code": code, "reason": reason, "transport": transport.name,
                    "clock": clock, "stale_samples": res.stale, "missed_samples": loss.missed,
                    "missed_fraction": loss.fraction, "longest_gap_periods": loss.longest_gap,
                    "sample_gaps": len(loss.gaps), "loop_missed_count": res.missed,
                    "measurement_queue_overflow": 0, "ring_overruns": 0,
                    "bench": bench_summary(bench_info, inproc),
                    "columns_not_logged": list(NOT_LOGGED_REMOTE) if remote is not None
                    else [],
                    "frames_dropped": counters["dropped"], "fault_frames": counters["faults"],
                    "commands_sent": counters["commands"], "loop": "python", **res.extra})
    if learning is not None:  # the table into the run folder, the record into metrics.json
        metrics["learning"] = learning.finish(data, out, exp.rate_hz)
    verdict, figs = _judge(setup, data, metrics, code)
    from piezoctl.logs.judge import metrics_record, write_metrics

    write_metrics(out / "metrics.json", metrics_record({"experiment": exp.name, **metrics},
                                                       setup.overrides, verdict, figs))
    if data["t"].size:
        from piezoctl.logs.plots import plot_run, run_title, wire_subtitle

        bench = getattr(log_options, "info", {}).get("bench")
        # over a wire the plant, disturbance and x0 are the bench's: the experiment file's
        # disturbance is not marked, the title does not name its plant
        title = run_title(exp) if inproc else f"{exp.name}: {exp.controller} on the bench's plant"
        plot_run(data, out / "plot.png", title, ctrl.params.u_limit, exp=exp,
                 metrics=metrics, subtitle=wire_subtitle(transport.name, bench, observer, clock,
                                                         getattr(remote, "name", None)),
                 show_disturbance=inproc, gaps=loss.gaps, Ts=Ts)
    return RunResult(log=data, metrics=metrics, verdict=verdict,
                     meta={"experiment": exp.name, "engine": f"{metrics['loop']}-loop",
                           "transport": transport.name, "clock": clock, "observer": observer,
                           "verdict_figures": figs},
                     experiment=exp, out_dir=out, exit_code=code, reason=reason)


def _judge(setup: Setup, data: dict[str, np.ndarray], metrics: dict[str, Any],
           code: int) -> tuple[Any, dict[str, Any] | None]:
    """A completed run's verdict (:func:`piezoctl.logs.verdict.run_verdict` with the flags
    of :func:`piezoctl.logs.judge.judge_with_flags`) and the flags' figures; a stopped run
    keeps its exit code (no verdict) and has the figures when it logged two samples."""
    from piezoctl.logs.judge import judge_with_flags
    from piezoctl.logs.verdict import Verdict, run_verdict

    exp, c = setup.experiment, setup.checks
    n = int(data["t"].size)
    not_logged = metrics.get("columns_not_logged", ())
    if code == EXIT_OK:
        law = run_verdict(data, c.u_limit, exp.Ts, exp.n_steps, not_logged)
    elif n > 1:  # stopped: the flags say what led there
        law = Verdict("ok", "")
    else:
        return None, None
    verdict, figs = judge_with_flags(exp, data, law, u_limit=c.u_limit, driven=c.driven,
                                     front_end=c.front_end, slew_v_per_s=c.slew_v_per_s,
                                     not_logged=not_logged)
    return (verdict if code == EXIT_OK else None), figs


def loop_timing(data: dict[str, np.ndarray], Ts: float, clock: str) -> dict[str, float]:
    """Period, jitter and latency statistics of a run (wall clock).

    Parameters
    ----------
    data : dict of str to ndarray
        The run's ``t_wall`` [s] and ``latency`` [s] columns.
    Ts : float
        Control period [s].
    clock : str
        ``"lockstep"`` or ``"realtime"`` (deadline misses are counted in real time).
    """
    tw, lat = data["t_wall"], data["latency"]
    period = np.diff(tw) if tw.size > 1 else np.array([math.nan])
    res = {
        "loop_rate_hz": float(1.0 / np.mean(period)) if tw.size > 1 else math.nan,
        "period_p50_s": float(np.percentile(period, 50)),
        "period_p99_s": float(np.percentile(period, 99)),
        "period_jitter_s": float(np.std(period)),
        "latency_p50_s": float(np.percentile(lat, 50)),
        "latency_p99_s": float(np.percentile(lat, 99)),
        "latency_max_s": float(np.max(lat)),
    }
    from piezoctl.logs.verdict import deadline_misses

    # a deadline miss (the one definition, also the live view's): the command left more
    # than one period after the measurement arrived, in real time; none in lockstep
    res["deadline_misses"] = deadline_misses(lat, Ts, clock)
    if clock == "realtime":
        # a deadline overrun: the command for sample k left after the end of its period on
        # the schedule anchored at the first sample (T0 + (k+1) Ts); the C loop counts the same
        t0 = tw[0] - data["t"][0]
        res["deadline_overruns"] = int(np.count_nonzero(tw + lat > t0 + data["t"] + Ts))
    return res
