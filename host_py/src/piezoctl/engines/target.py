"""The firmware as a servo: the host configures the target and records, the loop runs
on the target paced by its analog front end (docs/firmware.md "Servo").

:class:`Target` speaks protocol v1 to the firmware over any pyserial URL
(``socket://127.0.0.1:PORT`` for QEMU, ``/dev/ttyACM0[@BAUD]`` for a board): parameters
(ParamGet / ParamSet, every write read back), the wave table (WaveTable, read back), the
servo commands (``SERVO_COMMAND``: arm, stop with the ramp to 0 V, recorder trigger,
clear fault) and the recorder stream (``RecorderRecord`` frames with a gap-free index).
:func:`run_on_target` does a whole experiment and writes the same ``log.csv`` /
``metrics.json`` / ``plot.png`` as ``piezoctl sim`` (the host's recorder, metrics and plot
code).
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from piezoctl.engines.result import RunResult
from piezoctl.engines.target_config import (
    CHANNELS,
    CMD_ARM,
    CMD_CLEAR,
    CMD_STOP,
    CMD_TRIGGER,
    DEFAULT_CHANNELS,
    FLAG_FAULT,
    FLAG_RAMP,
    GENERATED_KINDS,
    SERVO_STATES,
    WAVE_KINDS,
    WAVE_TABLE_POINTS,
    recorder_config,
    refuse_feedforward,
    table_wave,
    wave_config,
)
from piezoctl.engines.target_faults import TargetError, describe_fault, fault_exit_code
from piezoctl.engines.target_link import Target, open_target

__all__ = ["CHANNELS", "CMD_ARM", "CMD_CLEAR", "CMD_STOP", "CMD_TRIGGER", "DEFAULT_CHANNELS",
           "FLAG_FAULT", "FLAG_RAMP", "GENERATED_KINDS", "SERVO_STATES", "WAVE_KINDS",
           "WAVE_TABLE_POINTS", "Target", "TargetError", "TargetFault",
           "check_gap_free", "describe_fault", "fault_exit_code", "open_target",
           "recorder_config", "records_to_log", "refuse_feedforward", "run_on_target",
           "read_learning", "table_wave", "upload_feedforward", "upload_filter",
           "upload_learning", "upload_learning_start", "upload_setup", "StopRequest",
           "wave_config"]


class TargetFault(TargetError):
    """The target latched a fault during a run (the message says which, in words).

    Parameters
    ----------
    message : str
        The fault in words (:func:`describe_fault`).
    exit_code : int
        The exit code of the command (:func:`fault_exit_code`).
    run : RunResult, optional
        What was recorded up to the fault.

    Attributes
    ----------
    exit_code : int
        :func:`fault_exit_code` of the fault.
    run : RunResult or None
        What was recorded up to the fault (log, metrics; the files are written).
    """

    def __init__(self, message: str, exit_code: int, run: RunResult | None = None) -> None:
        super().__init__(message)
        self.exit_code = exit_code
        self.run = run



class StopRequest(KeyboardInterrupt):
    """A stop asked for from another thread (``run_on_target(stop_event=...)``): the run ends
    as on Ctrl-C (the ramp to 0 V, the records up to the stop written) with this exit
    code and reason instead of the signal's.

    Parameters
    ----------
    exit_code : int
        The run's exit code (``metrics.json`` ``exit_code``).
    reason : str
        Its reason (``metrics.json`` ``reason``).
    """

    def __init__(self, exit_code: int, reason: str) -> None:
        super().__init__(reason)
        self.exit_code = int(exit_code)
        self.reason = str(reason)


def check_gap_free(records: list[tuple[int, tuple[float, ...]]]) -> None:
    """Raise :class:`TargetError` unless the indices are 0, 1, 2, ... without a gap."""
    idx = np.array([r[0] for r in records], dtype=np.int64)
    bad = np.nonzero(idx != np.arange(len(idx)))[0]
    if len(bad):
        i = int(bad[0])
        raise TargetError(f"recorder: record {i} has index {int(idx[i])}: "
                          f"{int(idx[i]) - i} sample(s) lost")


def records_to_log(records: list[tuple[int, tuple[float, ...]]], channels: tuple[str, ...],
                   Ts: float, rate_div: int = 1) -> dict[str, np.ndarray]:
    """Records -> the columns of log.csv (missing ones NaN; status as the integer).

    Parameters
    ----------
    records : list of (int, tuple of float)
        ``(index, values)`` as received, values in the order of :data:`CHANNELS`.
    channels : tuple of str
        The recorded channels.
    Ts : float
        Control period [s].
    rate_div : int, optional
        The recorder's decimation (one record per ``rate_div`` samples).
    """
    from piezoctl.logs.recorder import COLUMNS

    order = [c for c in CHANNELS if c in channels]
    n = len(records)
    vals = np.array([r[1][:len(order)] for r in records], dtype=np.float64).reshape(n, len(order))
    log = {c: np.full(n, math.nan) for c in COLUMNS}
    log["t"] = np.array([r[0] for r in records], dtype=np.float64) * Ts * rate_div
    for j, c in enumerate(order):
        if c in log:
            log[c] = vals[:, j]
    if "status" in order:
        log["status"] = vals[:, order.index("status")].astype(np.int64).astype(np.float64)
    return log


def upload_setup(target: Target, setup: Any, observer: str) -> Any:
    """Upload an experiment as ``piezoctl target upload`` does: the law (checked), the
    observer, the wave (and its table), the recorder, the feedforward, the filter stage
    and the learning (``ILC_ENABLE`` 0 without ``[learning]``); every value read back.

    Parameters
    ----------
    target : Target
        The connected target (idle).
    setup : Setup
        The resolved setup (:func:`piezoctl.setup.resolve`).
    observer : str
        The observer preset.

    Returns
    -------
    IcsmcParams
        The law's parameters uploaded.
    """
    params = target.upload_experiment(setup, observer)  # the ICSMC (checked), the observer
    wave, table = wave_config(setup.experiment)
    if table is not None:  # an excitation reference: sampled into the wave table
        target.upload_table(table)
    target.configure({**wave, **recorder_config()})
    upload_feedforward(target, params, setup.experiment)  # icsmc_ff: its table, read back
    upload_filter(target, setup)  # [filter]: the stage's sections, read back (FILT_N 0 without)
    if upload_learning(target, setup.experiment, observer) is None:  # [learning], read back
        target.set("ILC_ENABLE", 0)
    return params


def upload_feedforward(target: Target, params: Any, exp: Any) -> dict[str, Any] | None:
    """Upload the reference feedforward of an ``icsmc_ff`` law (docs/learning.md): its
    nominal model (``FF_MODEL_*``), the table of r_f and its derivatives per sample
    (:func:`piezoctl.engines.target_config.feedforward_table`, through ``WaveTable`` with
    ``WAVE_TABLE_SEL`` 1, every value read back), ``FF_N``, ``FF_LOOP`` and ``FF_ENABLE``.
    Any other law: ``FF_ENABLE`` 0.

    Parameters
    ----------
    target : Target
        The connected target.
    params : IcsmcParams or IcsmcFfParams
        The law's parameters (:meth:`Target.upload_experiment`).
    exp : Experiment
        The experiment.

    Returns
    -------
    dict or None
        ``rows`` (FF_N) and ``loop`` (FF_LOOP) uploaded, None without the feedforward.
    """
    if type(params).__name__ != "IcsmcFfParams":
        try:
            target.set("FF_ENABLE", 0)
        except KeyError:  # a firmware before the feedforward: nothing to switch off
            pass
        return None
    from piezoctl.engines.target_config import feedforward_table

    rows, loop = feedforward_table(exp, params.smooth_s)
    cap = int(target.get("FF_N_MAX"))
    if len(rows) > cap:
        raise TargetError(f"{exp.name}: the feedforward's table of {len(rows)} rows exceeds "
                          f"the target's FF_N_MAX {cap} (a periodic reference from t = 0 "
                          "needs the smoothed periods and one more; rebuild with FF_N_MAX)")
    md = params.model
    target.configure({f"FF_MODEL_{k.upper()}": float(getattr(md, k))
                      for k in ("m", "g", "k", "k1", "k2", "k3", "L", "R")})
    target.set("WAVE_TABLE_SEL", 1)
    try:
        target.upload_table([float(v) for v in rows.ravel()], cap * 5)
    finally:
        target.set("WAVE_TABLE_SEL", 0)
    target.configure({"FF_N": len(rows), "FF_LOOP": loop, "FF_ENABLE": 1})
    return {"rows": len(rows), "loop": loop}


def upload_learning(target: Target, exp: Any, observer: str) -> Any:
    """Upload the experiment's learning feedforward (``[learning]``, docs/learning.md):
    its filter from the model's loop on the twin (:func:`piezoctl.engines.learning_twin.
    learning_params`), the period, the freeze rules and the start after the warm periods;
    every value read back. Without ``[learning]`` the learning is switched off.

    Parameters
    ----------
    target : Target
        The connected target.
    exp : Experiment
        The experiment.
    observer : str
        The observer preset (the model's loop is measured with it).

    Returns
    -------
    IlcParams or None
        What was uploaded.
    """
    if getattr(exp, "learning", None) is None:
        return None  # ILC_ENABLE is 0 unless a learning run is under way (read_learning)
    from piezoctl.engines.learning_twin import learning_params, warm_periods

    params, _ = learning_params(exp, observer)
    cap = int(target.get("ILC_N_MAX"))
    if params.n > cap:
        raise TargetError(f"{exp.name}: the learning's period of {params.n} samples exceeds "
                          f"the target's ILC_N_MAX {cap}")
    target.configure({"ILC_N": params.n, "ILC_HARMONICS": params.harmonics,
                      "ILC_LIMIT": params.limit, "ILC_GROW": params.grow,
                      "ILC_PERIODS": params.periods,
                      "ILC_START": warm_periods(exp) * params.n})
    for h in range(params.harmonics + 1):
        target.configure({"ILC_SEL": h, "ILC_L_RE": params.L[h].real,
                          "ILC_L_IM": params.L[h].imag, "ILC_Q": params.Q[h]})
    upload_learning_start(target, params)
    target.set("ILC_ENABLE", 1)
    return params


def upload_learning_start(target: Target, params: Any) -> None:
    """Upload the table the run starts from (``learning.table``, a saved
    ``learning_table.csv``; none: zero): its harmonics as the float32 C computes them from
    the file (:meth:`piezoctl.laws.learning.Ilc.coefficients`, so the target starts where
    the twin does, to the bit), through ``WaveTable`` with ``WAVE_TABLE_SEL`` 2 (a_0..a_64
    at 0..64, b_0..b_64 at 65..129), every frame read back. The servo sets them into the
    learning at the arm.

    Parameters
    ----------
    target : Target
        The connected target.
    params : IlcParams
        The learning (``params.table``: the file, or None).
    """
    from piezoctl.laws.learning import Ilc

    hmax = 64  # PZ_ILC_HARM_MAX: the firmware's layout
    ab = np.zeros(2 * (hmax + 1))
    if params.table:
        a, b = Ilc(params, "f32").coefficients()
        ab[:a.size], ab[hmax + 1:hmax + 1 + b.size] = a, b
    target.set("WAVE_TABLE_SEL", 2)
    try:
        target.upload_table([float(v) for v in ab], ab.size)
    finally:
        target.set("WAVE_TABLE_SEL", 0)


def read_learning(target: Target, params: Any, exp: Any, out_dir: str | Path | None
                  ) -> dict[str, Any]:
    """After a run: the learning's updates and freeze reasons, and its table read back
    sample by sample (``ILC_TABLE_INDEX`` / ``ILC_TABLE_VALUE``) into
    ``out_dir/learning_table.csv``.

    Parameters
    ----------
    target : Target
        The connected target (idle).
    params : IlcParams
        What :func:`upload_learning` uploaded.
    exp : Experiment
        The experiment (its rate for the file).
    out_dir : str or Path or None
        The run folder (None: the table is not written).

    Returns
    -------
    dict
        ``updates``, ``frozen`` (words), ``table_file``, and the uploaded parameters
        (``n, start, limit, grow, periods, L_re, L_im, Q``: what a twin needs to run the
        same learning). The learning is switched off again (ILC_ENABLE 0).
    """
    from piezoctl.laws.learning import FROZEN_REASONS, TABLE_FILE, save_table

    frozen = int(target.get("ILC_FROZEN"))
    table = []
    for k in range(params.n):
        target.set("ILC_TABLE_INDEX", k)
        table.append(target.get("ILC_TABLE_VALUE"))
    target.set("ILC_ENABLE", 0)
    path = None
    if out_dir is not None:
        Path(out_dir).mkdir(parents=True, exist_ok=True)
        path = save_table(Path(out_dir) / TABLE_FILE, np.array(table), exp.rate_hz)
    return {"updates": int(target.get("ILC_UPDATES")),
            "frozen": ", ".join(w for b, w in FROZEN_REASONS.items() if frozen & b),
            "table_file": str(path) if path else None,
            # what was uploaded, so that a twin can run the same learning
            "n": params.n, "start": int(target.get("ILC_START")), "limit": params.limit,
            "grow": params.grow, "periods": params.periods,
            "table": str(params.table) if params.table else None,
            "L_re": [v.real for v in params.L], "L_im": [v.imag for v in params.L],
            "Q": list(params.Q)}


def upload_filter(target: Target, exp: Any) -> dict[str, Any] | None:
    """Upload the law's filter stage (the controller preset's ``[filter]``, docs/frf.md):
    each biquad section through ``FILT_SEL`` / ``FILT_B0..FILT_A2``, the clip
    ``FILT_LIMIT`` (the law's ``u_limit``) and ``FILT_N``, every value read back (float32).
    Without ``[filter]``: ``FILT_N`` 0 (the stage off).

    Parameters
    ----------
    target : Target
        The connected target.
    exp : Setup or Experiment
        The resolved setup (its law) or the experiment (its controller loaded here).

    Returns
    -------
    dict or None
        ``sections`` (FILT_N) and ``limit_V`` uploaded, None without a stage.
    """
    from piezoctl.setup import Setup

    if isinstance(exp, Setup):
        ctrl, exp = exp.law, exp.experiment
    else:
        from piezoctl.laws.controller import load_controller

        ctrl = load_controller(exp.controller, exp.Ts, "f32", exp.controller_overrides)
    sections = getattr(ctrl, "u_filter", None) or []
    if not sections:
        try:
            target.set("FILT_N", 0)
        except KeyError:  # a firmware before the filter stage: nothing to switch off
            pass
        return None
    cap = int(target.get("FILT_MAX"))
    if len(sections) > cap:
        raise TargetError(f"{exp.controller}: [filter] has {len(sections)} sections, the "
                          f"target's FILT_MAX is {cap}")
    target.set("FILT_N", 0)  # off while the sections change
    for i, sec in enumerate(sections):
        b0, b1, b2, a1, a2 = (float(v) for v in sec)
        target.configure({"FILT_SEL": i, "FILT_B0": b0, "FILT_B1": b1, "FILT_B2": b2,
                          "FILT_A1": a1, "FILT_A2": a2})
    limit = float(ctrl.params.u_limit)
    target.configure({"FILT_LIMIT": limit, "FILT_N": len(sections)})
    return {"sections": len(sections), "limit_V": limit}


def run_on_target(exp: Any, target: Target, out_dir: str | Path | None, *,
                  observer: str = "paper_kalman", extra: dict[str, float] | None = None,
                  table: list[float] | None = None, record_timeout: float = 30.0,
                  progress: bool = False, log_options: Any = None,
                  stop_event: Any = None) -> RunResult:
    """Configure the target for ``exp``, run it, record ``exp.n_steps`` samples, stop.

    Uploads the experiment's controller (with overrides, at Ts) and the observer design,
    the wave (:func:`wave_config`, or ``table``), the recorder (all log channels, every
    sample, triggered at the wave start, ``exp.n_steps`` records) and ``extra`` parameters (safety limits,
    policies); every value is read back. Then arms the servo; the front end (the sampling
    hardware, or the QEMU bridge) paces the loop; the host only receives records. Ctrl-C
    (SIGTERM, SIGHUP: :mod:`piezoctl.signals`) stops the target with the ramp to 0 V,
    receives the records still on the way, writes the records up to the stop (log,
    metrics with verdict ``interrupted``, ``exit_code`` / ``reason`` /
    ``samples_planned``, plot) and re-raises the KeyboardInterrupt with that result as
    its ``run``. A fault on the target ends the
    run at once: the records up to it are kept and written (log, metrics with
    ``exit_code`` / ``reason`` / ``fault``, plot), then :class:`TargetFault` is raised
    (its ``run`` is that result, its message the fault in words). ``log_options``
    (:class:`piezoctl.logs.logfiles.LogOptions`): the log's formats, channels, decimation.

    Parameters
    ----------
    exp : Setup or Experiment
        The resolved setup (:func:`piezoctl.setup.resolve`: its law's parameters are
        uploaded) or the experiment; its rate must be the firmware's ``SAMPLE_RATE`` [Hz].
    target : Target
        The connected target (:func:`open_target`).
    out_dir : str or Path or None
        Folder for ``log.csv``, ``metrics.json`` and ``plot.png``; None: nothing written.
    observer : str, optional
        Observer preset designed for ``exp.Ts`` and uploaded.
    extra : dict of str to float, optional
        More parameters by name (safety limits, policies), set after the wave and recorder.
    table : list of float, optional
        A wave table [m] that replaces the experiment's reference.
    record_timeout : float, optional
        Longest wall time [s] without a record before the run is declared broken.
    progress : bool, optional
        A progress bar on stderr.
    log_options : piezoctl.logs.logfiles.LogOptions, optional
        Formats, channels, decimation of the log.
    stop_event : threading.Event, optional
        Set from another thread to stop the run as Ctrl-C does (looked at as the records
        come); its ``why`` attribute, ``(exit code, reason)``, names the stop (default
        130, "interrupted (Ctrl-C)"). The :class:`StopRequest` is raised with the result
        as its ``run``, as the KeyboardInterrupt is.
    """
    from piezoctl.logs.metrics import compute_metrics
    from piezoctl.logs.recorder import COLUMNS
    from piezoctl.setup import Setup

    setup, exp = (exp, exp.experiment) if isinstance(exp, Setup) else (None, exp)
    rate = target.get("SAMPLE_RATE")
    if abs(rate - exp.rate_hz) > 1e-6 * exp.rate_hz:
        raise TargetError(f"the target samples at {rate:g} Hz, {exp.name} needs "
                          f"{exp.rate_hz:g} Hz: rebuild the firmware with RATE_HZ={exp.rate_hz:g}")
    if target.state() == "fault":
        target.command(CMD_CLEAR)
    params = target.upload_experiment(setup or exp, observer)
    wave, sampled = wave_config(exp)
    if table is not None:  # an explicit table replaces the experiment's reference
        wave, _ = table_wave(table)
    else:
        table = sampled  # None, or the excitation sampled into the table (wave says so)
    if table is not None:
        target.upload_table(table)
    n = exp.n_steps
    rec = recorder_config(length=n)  # exactly the experiment's samples, then the stream ends
    target.configure({**wave, **rec, **(extra or {})})
    feedforward = upload_feedforward(target, params, exp)
    learning = upload_learning(target, exp, observer)
    filt = upload_filter(target, setup or exp)  # [filter]: the stage's sections, read back
    info = target.info()
    target.records.clear()
    target.faults.clear()
    target._fault_record = None
    target.command(CMD_ARM)
    stop: KeyboardInterrupt | None = None
    try:
        last = [0.0]
        live = getattr(log_options, "live", None)
        fed, t_arm = [0], time.monotonic()

        def show(k: int) -> None:
            now = time.monotonic()
            if live is not None and k > fed[0]:  # the --live view: the records so far
                part = records_to_log(target.records[fed[0]:k], DEFAULT_CHANNELS, exp.Ts)
                part["t_wall"] = np.full(k - fed[0], now - t_arm)  # when the host got them
                live(np.column_stack([part[c] for c in COLUMNS]))
                fed[0] = k
            if progress and now - last[0] > 5.0:
                last[0] = now
                print(f"target {exp.name}: {k}/{n} records", flush=True)
            if stop_event is not None and stop_event.is_set():  # asked for by another thread
                from piezoctl.exitcodes import EXIT_INTERRUPT

                raise StopRequest(*(getattr(stop_event, "why", None) or
                                    (EXIT_INTERRUPT, "interrupted (Ctrl-C)")))

        records = target.collect(n, record_timeout, show)
    except KeyboardInterrupt as exc:  # Ctrl-C, SIGTERM, SIGHUP: stop, keep the records
        stop = exc
    except BaseException:
        try:
            target.stop()
        except Exception:  # noqa: BLE001 - best effort on an already failing run
            pass
        raise
    if stop is not None:
        from piezoctl import signals

        target.stop()  # the ramp to 0 V (a repeated SIGTERM / SIGHUP is ignored meanwhile)
        records = _drain(target, n)
        seen = None
        stopped = getattr(stop, "exit_code", None) or signals.exit_code(stop)
    else:
        target.stop()
        seen = target.fault_seen()  # the run ended at a fault: keep what came up to it
    check_gap_free(records)
    log = records_to_log(records, DEFAULT_CHANNELS, exp.Ts)
    metrics: dict[str, Any] = {}
    if records:
        metrics = compute_metrics(log, float(params.u_limit), exp.Ts)
    metrics["records"] = len(records)
    metrics["recorder_dropped"] = int(target.get("REC_DROPPED"))
    if learning is not None:
        metrics["learning"] = read_learning(target, learning, exp, out_dir)
    if filt is not None:
        metrics["filter"] = filt
    if feedforward is not None:
        metrics["feedforward"] = feedforward
    fault_exc = None
    if seen is not None:
        fault, k = seen
        words = describe_fault(fault, info, k)
        code = fault_exit_code(int(fault["code"]))
        taken = int(target.get("REC_COUNT"))
        if k is None and taken > len(records) + metrics["recorder_dropped"]:
            # bounded: the records stopped for the answer timeout, the recorder took more
            words += (f"; link error: records {len(records)}..{taken - 1} of the recorder did "
                      f"not arrive within {target.timeout:g} s")
        metrics.update({"exit_code": code, "reason": f"target fault: {words}",
                        "fault": {"code": int(fault["code"]), "detail": fault.get("detail"),
                                  "sample": k, "words": words}})
        fault_exc = TargetFault(f"target fault: {words}", code)
    elif stop is not None:
        said = getattr(stop, "reason", None) or signals.reason(stopped)
        why = f"{said} at sample {len(records)} of {n}"
        metrics.update({"exit_code": stopped, "reason": said,
                        "samples_planned": n, "verdict": "interrupted",
                        "verdict_reason": why, "verdict_exit_code": stopped})
    else:
        metrics.update({"exit_code": 0, "reason": "completed"})
    out_path = Path(out_dir) if out_dir is not None else None
    meta = {"experiment": exp.name, "source": exp.source, "plant": exp.plant,
            "controller": exp.controller, "observer": observer, "precision": "f32",
            "rate_hz": exp.rate_hz, "duration_s": exp.duration, "mode": "target",
            "target": {k: v for k, v in info.items()}}
    if out_path is not None:
        from piezoctl.logs.logfiles import open_recorder
        from piezoctl.logs.plots import plot_run, run_title

        out_path.mkdir(parents=True, exist_ok=True)
        if log_options is not None and log_options.live is not None:
            from dataclasses import replace

            log_options = replace(log_options, live=None)  # fed as the records came
        with open_recorder(out_path, exp, log_options) as r:
            for i in range(len(records)):
                r.append(tuple(int(log[c][i]) if c == "status" else float(log[c][i])
                               for c in COLUMNS))
        (out_path / "metrics.json").write_text(json.dumps({**meta, **metrics}, indent=2) + "\n")
        if records:
            plot_run(log, out_path / "plot.png", run_title(exp), float(params.u_limit),
                     exp=exp, metrics=metrics,
                     subtitle=f"on the target via {getattr(target, 'name', '')} · observer "
                     f"{observer} (f32, loop paced by the front end)"
                     + (f" · {metrics['reason']}" if fault_exc is not None else "")
                     + (f" · {metrics['verdict_reason']}" if stop is not None else ""))
    res = RunResult(log=log, metrics=metrics, meta={**meta, "engine": "target"}, experiment=exp,
                    out_dir=out_path, exit_code=int(metrics["exit_code"]),
                    reason=str(metrics["reason"]), info=info, faults=list(target.faults))
    if fault_exc is not None:
        fault_exc.run = res
        raise fault_exc
    if stop is not None:
        stop.run = res  # type: ignore[attr-defined]  # the samples done, written
        raise stop
    return res


def _drain(target: Target, n: int) -> list[tuple[int, tuple[float, ...]]]:
    """After a stop: receive the records the recorder took that are still on the way
    (it streams behind the loop), until all ``REC_COUNT - REC_DROPPED`` are in or none
    came for the answer timeout; the gap-free records from index 0 (at most ``n``)."""
    want = min(n, int(target.get("REC_COUNT")) - int(target.get("REC_DROPPED")))
    last_n, last_t = len(target.records), time.monotonic()
    while len(target.records) < want and time.monotonic() - last_t < target.timeout:
        target.poll(0.05)
        if len(target.records) != last_n:
            last_n, last_t = len(target.records), time.monotonic()
    records = target.records[:n]
    k = 0
    while k < len(records) and records[k][0] == k:
        k += 1
    return records[:k]
