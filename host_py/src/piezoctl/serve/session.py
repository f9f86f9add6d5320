"""The bench a server owns: one experiment, one transport, one run at a time.

:class:`BenchSession` runs the experiment's loop as ``piezoctl run`` does
(:func:`piezoctl.engines.runner.run_experiment`: the same checks of the bench before
sample 0, the same safety, log, metrics, plot and verdict), in its own thread, so the
server's event loop and its clients never sit between a measurement and its command. The
loop is the Python reference loop (``--loop python``): it is the loop that reads the stop
request (:class:`~piezoctl.serve.stop.StopTransport`) between two samples.

What the session reports (:meth:`BenchSession.state`) is the loop's own state: ``running``
while the loop thread runs, ``ramping`` from the moment the loop took a stop request until
it returned, then ``completed`` (with the verdict of ``run``), ``stopped`` (the reason and
whether the loop ramped to 0 V, in its own words) or ``faulted`` (link, sensor or device
fault in words, exit 3, 4, 5). Flags: ``saturated`` (samples with the controller's
STATUS_SATURATED bit) and ``degraded`` (missed samples beyond the verdict's limits).

Parameters are the keys of ``--set`` (``reference.amplitude``, ``experiment.duration``,
``controller.u_limit``, ...). A change is validated by the rules of the files (the
experiment is loaded again with it, and every file it names is checked as ``run`` checks
them), and the front end's tip range; between runs it is kept for the next start and
read back from the experiment so loaded. During a run the keys of
:data:`~piezoctl.serve.live.LIVE_KEYS` are changed live (:mod:`piezoctl.serve.live`): the
loop takes the change at a sample boundary and the read-back is the loop's own; the change
and its sample go into the run's ``log.meta.json`` (``live_changes``).
"""

from __future__ import annotations

import argparse
import collections
import json
import logging
import math
import threading
import time
from pathlib import Path
from typing import Any

from piezoctl_core.config import ConfigError

from piezoctl.serve.live import Busy, LiveChanges, record_live
from piezoctl.serve.stop import StopTransport
from piezoctl.serve.stream import ScopeFeed

__all__ = ["PARAM_KEYS", "BenchSession", "Busy", "read_back"]

log = logging.getLogger("piezoctl.serve")

#: The parameters the page shows (any ``--set`` key can be set).
PARAM_KEYS = ("experiment.duration", "experiment.rate_hz", "reference.kind",
              "reference.amplitude", "reference.frequency", "reference.offset",
              "controller.u_limit")
#: Exit codes of a fault (link, sensor, device).
FAULT_CODES = (3, 4, 5)


def _get(exp: Any, key: str) -> Any:
    section, _, name = key.partition(".")
    if section == "experiment":
        return getattr(exp, name, None)
    if section == "reference":
        return getattr(exp.reference, name, None)
    if section == "controller":
        if name == "u_limit" and name not in exp.controller_overrides:
            from piezoctl.commands.sim import _u_limit

            return _u_limit(exp)
        return exp.controller_overrides.get(name)
    if section == "disturbance":
        return exp.disturbance.get(name)
    return None


def read_back(exp: Any, keys: Any = ()) -> dict[str, Any]:
    """The values a loaded experiment has for :data:`PARAM_KEYS` and ``keys``.

    Parameters
    ----------
    exp : Experiment
        The experiment as loaded (with its overrides).
    keys : iterable of str, optional
        More ``--set`` keys to read.
    """
    out = {}
    for k in dict.fromkeys((*PARAM_KEYS, *keys)):
        v = _get(exp, k)
        out[k] = v if not isinstance(v, float) or math.isfinite(v) else None
    return out


class _Capture(logging.Handler):
    """The loop's own log lines of a run (``piezoctl.run``), e.g. "output ramped to 0 V"."""

    def __init__(self, sink: collections.deque) -> None:
        super().__init__(logging.INFO)
        self.sink = sink

    def emit(self, record: logging.LogRecord) -> None:
        try:
            self.sink.append(record.getMessage())
        except Exception:  # noqa: BLE001 - never let logging stop the loop
            pass


class BenchSession:
    """One bench, one experiment, runs started and stopped on request (module docstring).

    Parameters
    ----------
    experiment : str
        Experiment preset name or TOML file.
    args : argparse.Namespace
        ``run``'s options: transport, clock, observer, bench, seed, watchdog_ms,
        link_timeout, front_end, overrides (``--set``), rate, duration.
    out_root : Path
        Each run writes into ``out_root/runNNN``.
    """

    def __init__(self, experiment: str, args: argparse.Namespace, out_root: Path) -> None:
        from piezoctl import cli_lab

        self.name = experiment
        self.args = args
        self.out_root = Path(out_root)
        exp, ov = cli_lab.load_experiment(experiment, args)
        self.overrides: dict[str, Any] = dict(ov)
        self.exp = self._validated(exp)
        self.feed = ScopeFeed(self.exp.Ts)
        self.run_id = 0
        self.runs: dict[int, dict[str, Any]] = {}
        self.events: collections.deque[str] = collections.deque(maxlen=50)
        self._lock = threading.Lock()
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._transport: StopTransport | None = None
        self._phase = "idle"
        self._result: dict[str, Any] = {}
        self._started_at = math.nan
        self._live: LiveChanges | None = None
        self._run_u_limit = math.nan
        self.on_change: Any = None  # called (from the loop thread) when a run ends

    # --- parameters ---------------------------------------------------------------

    def _validated(self, exp: Any) -> Any:
        from piezoctl.preflight import check_experiment

        observer = self.args.observer or exp.observer or "paper_kalman"
        check_experiment(exp, observer=observer)
        fe = getattr(self.args, "front_end", "host") or "host"
        from piezoctl.logs.chain_verdict import FrontEnd

        tip = (FrontEnd.target() if fe == "target" else FrontEnd.host()).tip_m
        ref = exp.reference
        peak = abs(float(ref.offset)) + abs(float(ref.amplitude))
        if peak > tip:
            raise ConfigError("--set", "reference", f"|offset| + |amplitude| = {peak:g} m is "
                              f"beyond the {fe} front end's tip range ±{tip:g} m")
        return exp

    def params(self) -> dict[str, Any]:
        """The parameters the next run uses, read back from the experiment as loaded."""
        return {"values": read_back(self.exp, self.overrides), "overrides": dict(self.overrides)}

    def set_params(self, changes: dict[str, Any]) -> dict[str, Any]:
        """Validate ``changes`` (``--set`` key -> value) with the files' rules; keep them.

        Parameters
        ----------
        changes : dict
            Dotted ``--set`` keys and their values (numbers, strings, booleans).

        Returns
        -------
        dict
            :meth:`params` after the change (read back from the experiment loaded with it).

        Raises
        ------
        ConfigError
            A key, type or range the file would refuse (nothing is changed).
        Busy
            The run ended before the loop took a live change.
        """
        if self.running() and not (self._live is not None and self._live.closed):
            return self._set_live(changes)
        return self._set_next(changes)

    def _set_next(self, changes: dict[str, Any]) -> dict[str, Any]:
        """``changes`` for the next run (no loop runs, or it is past its last sample)."""
        from piezoctl_core.experiment import Experiment

        merged = {**self.overrides, **changes}
        exp = self._validated(Experiment.load(self.name, merged))
        with self._lock:
            self.overrides, self.exp = merged, exp
        log.info("parameters set: %s", json.dumps(changes, default=str))
        return self.params()

    def _set_live(self, changes: dict[str, Any]) -> dict[str, Any]:
        from piezoctl.serve.live import set_live

        return set_live(self, changes)

    def learning(self, action: str) -> dict[str, Any]:
        """Freeze, unfreeze or reset the running loop's learning of ``[learning]``
        (:func:`piezoctl.serve.live.learning`)."""
        from piezoctl.serve.live import learning

        return learning(self, action)

    # --- runs ---------------------------------------------------------------------

    def running(self) -> bool:
        """Whether the loop thread runs."""
        t = self._thread
        return t is not None and t.is_alive()

    def start(self) -> int:
        """Start a run of the experiment with the current parameters; returns its id.

        Raises
        ------
        Busy
            A run is already under way.
        """
        with self._lock:
            if self.running():
                raise Busy(f"run {self.run_id} is under way: stop it first")
            self.run_id += 1
            rid = self.run_id
            out = self.out_root / f"run{rid:03d}"
            self.runs[rid] = {"id": rid, "dir": out, "done": False}
            self._stop = threading.Event()
            self._phase = "starting"
            self._result = {}
            self._live = None
            self.events.clear()
            self.feed.reset(self.exp.Ts)
            self._started_at = time.time()
            exp = self.exp
            self._thread = threading.Thread(target=self._run, args=(rid, exp, out),
                                            name=f"pz-serve-run{rid}")
            self._thread.start()
        log.info("run %d started (%s, %d samples)", rid, exp.name, exp.n_steps)
        return rid

    def stop(self, wait: float = 0.0) -> None:
        """Ask the loop to stop (it ramps to 0 V between two samples); ``wait`` seconds
        at most for it to end.

        Parameters
        ----------
        wait : float, optional
            Seconds to wait for the loop thread (0: return at once).
        """
        self._stop.set()
        t = self._thread
        if wait and t is not None:
            t.join(wait)

    def shutdown(self, code: int | None = None) -> None:
        """Stop the run (ramp to 0 V) and wait for its files.

        Parameters
        ----------
        code : int, optional
            The stopping signal's exit code (130, 143, 129): the run ends with it and its
            reason (as ``run`` on that signal); None: as a client's stop.
        """
        if code is not None and not self._stop.is_set():
            from piezoctl import signals

            self._stop.why = (code, "server " + signals.reason(code))  # type: ignore[attr-defined]
        self._stop.set()
        t = self._thread
        if t is not None:
            t.join()

    def _open(self, exp: Any) -> Any:
        from piezoctl_emulator.options import make_bench

        from piezoctl.link.transport import open_transport

        spec = self.args.transport
        bench = None
        if spec == "inproc":
            bench = make_bench(exp, self.args, self.args.clock, link_timeout=False)
        return open_transport(spec, bench_factory=lambda: bench)

    def _run(self, rid: int, exp: Any, out: Path) -> None:
        from piezoctl.engines.runner import run_experiment
        from piezoctl.exitcodes import EXIT_LINK
        from piezoctl.link.bench_check import BenchMismatch, bench_summary, check_bench, query_bench
        from piezoctl.link.transport import LinkError
        from piezoctl.logs.logfiles import LogOptions

        args = self.args
        observer = args.observer or exp.observer or "paper_kalman"
        handler = _Capture(self.events)
        run_log = logging.getLogger("piezoctl.run")
        run_log.addHandler(handler)
        level = run_log.level  # the loop's info lines ("output ramped to 0 V") reach us
        if run_log.getEffectiveLevel() > logging.INFO:
            run_log.setLevel(logging.INFO)
        result: dict[str, Any] = {}
        try:
            try:
                inner = self._open(exp)
            except (LinkError, ValueError, OSError) as exc:
                result = {"code": EXIT_LINK, "reason": f"cannot open {args.transport}: {exc}"}
                return
            try:
                lt0 = args.link_timeout or (5.0 if args.clock == "lockstep" else 1.0)
                info = query_bench(inner, max(lt0, 1.0))
                check_bench(info, exp.rate_hz, args.clock, inner.name, exp.name)
            except (BenchMismatch, LinkError) as exc:
                inner.close()
                result = {"code": getattr(exc, "exit_code", EXIT_LINK), "reason": str(exc)}
                return
            tr = StopTransport(inner, self._stop)
            self._transport = tr
            bench = args.bench or ("ideal (inproc emulator)" if args.transport == "inproc"
                                   else "not named (--bench LABEL)")
            opts = LogOptions(("parquet",), None, 1, self.feed.push, {
                "overrides": dict(self.overrides), "transport": args.transport,
                "clock": args.clock, "bench": bench, "observer_used": observer,
                "remote": None, "served_by": "piezoctl serve", "serve_run": rid,
                "plant_disturbance_x0": bench_summary(None, args.transport == "inproc")[
                    "plant_disturbance_x0"]})
            from piezoctl.commands.sim import _u_limit

            self._run_u_limit = float(_u_limit(exp))
            live = self._live = LiveChanges(exp.Ts)
            self._phase = "running"
            try:
                res = run_experiment(exp, tr, out, observer=observer, clock=args.clock,
                                     progress=False, loop="python", log_options=opts,
                                     read_timeout=args.link_timeout, bench_info=info,
                                     live=live)
            finally:
                record_live(out, live.applied)
            result = {"code": res.exit_code, "reason": res.reason, "samples": res.steps,
                      "metrics": _metrics_summary(res.metrics)}
            if res.exit_code == 0 and res.log is not None:
                result.update(_verdict(exp, res, out, args))
        except Exception as exc:  # noqa: BLE001 - the server reports it, the bench is closed
            log.exception("run %d failed", rid)
            result = {"code": 1, "reason": f"{type(exc).__name__}: {exc}"}
        finally:
            run_log.removeHandler(handler)
            run_log.setLevel(level)
            tr_ = self._transport
            result.setdefault("samples", self.feed.rows)
            if tr_ is not None:
                result["output_V"] = tr_.last_u
                result["ramp_commands"] = len(tr_.after_stop)
            result["events"] = list(self.events)
            self._run_ended(rid, result)

    def _run_ended(self, rid: int, result: dict[str, Any]) -> None:
        """Publish run ``rid``'s result (state "ended") and tell the server."""
        with self._lock:
            self._result = result
            self._phase = "ended"
            self.runs[rid]["done"] = True
            self.runs[rid]["code"] = result.get("code")
        log.info("run %d ended: exit %s: %s", rid, result.get("code"), result.get("reason"))
        cb = self.on_change
        if cb is not None:
            try:
                cb()
            except Exception:  # noqa: BLE001 - a viewer's hook never ends the loop's thread
                pass

    # --- state --------------------------------------------------------------------

    def state(self) -> dict[str, Any]:
        """The loop's own state (see the module docstring), JSON-ready."""
        from piezoctl.logs.verdict import MISSED_FRACTION_LIMIT, MISSED_GAP_LIMIT

        feed = self.feed
        tr = self._transport
        phase = self._phase
        res = dict(self._result)
        alive = self.running()
        if alive:
            state = "ramping" if tr is not None and tr.ramping else (
                "running" if phase == "running" else "starting")
        elif self.run_id == 0:
            state = "idle"
        else:
            code = res.get("code")
            if code == 0 or (code == 9):
                state = "completed"
            elif code in FAULT_CODES or code == 1:
                state = "faulted"
            else:
                state = "stopped"
        missed, rows = feed.missed, feed.rows
        flags = []
        if feed.saturated:
            flags.append("saturated")
        expected = rows + missed
        if expected and (missed > MISSED_FRACTION_LIMIT * expected
                         or feed.longest_gap > MISSED_GAP_LIMIT):
            flags.append("degraded")
        if res.get("verdict") == "degraded" and "degraded" not in flags:
            flags.append("degraded")
        ramped = None
        for line in res.get("events", ()):
            if line.startswith("output ramped to 0 V"):
                ramped = True
            elif line.startswith("could not ramp"):
                ramped = False
        out: dict[str, Any] = {
            "state": state, "flags": flags, "run": self.run_id or None,
            "experiment": self.exp.name, "transport": self.args.transport,
            "clock": self.args.clock, "samples": rows, "planned": self.exp.n_steps,
            "t": feed.t_last if math.isfinite(feed.t_last) else None,
            "missed": missed, "longest_gap": feed.longest_gap,
            "saturated_samples": feed.saturated,
            "output_V": tr.last_u if tr is not None else None,
            "exit_code": res.get("code"), "reason": res.get("reason"),
            "fault": res.get("reason") if state == "faulted" else None,
            "ramped_to_0V": ramped, "verdict": res.get("verdict"),
            "verdict_line": res.get("verdict_line"), "metrics": res.get("metrics"),
            "Ts": self.exp.Ts,
            "live_changes": list(self._live.applied) if self._live is not None else [],
        }
        return out

    def run_dir(self, rid: int) -> Path | None:
        """The folder of run ``rid`` (None: no such run)."""
        r = self.runs.get(rid)
        return None if r is None else Path(r["dir"])

    def run_list(self) -> list[dict[str, Any]]:
        """Every run of this server: id, done, exit code."""
        return [{"id": r["id"], "done": r["done"], "code": r.get("code")}
                for r in self.runs.values()]


def _metrics_summary(m: dict[str, Any]) -> dict[str, Any]:
    keys = ("rms_error_m", "final_error_m", "peak_abs_u_V", "missed_samples",
            "missed_fraction", "longest_gap_periods", "loop_rate_hz", "latency_p99_s",
            "deadline_misses", "cpu_per_period_s", "frames_dropped")
    out = {}
    for k in keys:
        v = m.get(k)
        if isinstance(v, float) and not math.isfinite(v):
            v = None
        out[k] = v
    return out


def _verdict(exp: Any, res: Any, out: Path, args: argparse.Namespace) -> dict[str, Any]:
    """The verdict ``run`` gives a completed run: the engine's own (``res.verdict``, also in
    metrics.json), else judged here as ``run`` did before the engine judged."""
    verdict = getattr(res, "verdict", None)
    if verdict is None and not hasattr(res, "verdict"):
        from piezoctl.commands.run import _bench_slew
        from piezoctl.commands.sim import (  # type: ignore[attr-defined]
            _record_verdict,
            _u_limit,
            judge_with_flags,
        )
        from piezoctl.logs.verdict import run_verdict

        not_logged = res.metrics.get("columns_not_logged", ())
        law = run_verdict(res.log, _u_limit(exp), exp.Ts, exp.n_steps, not_logged)
        verdict, figs = judge_with_flags(exp, res.log, law, front_end=getattr(
            args, "front_end", "host") or "host", slew_v_per_s=_bench_slew(args),
            not_logged=not_logged)
        _record_verdict(out / "metrics.json", verdict, figs)
    if verdict is None:
        return {}
    return {"verdict": verdict.kind, "verdict_line": verdict.line(),
            "verdict_exit_code": verdict.exit_code}
