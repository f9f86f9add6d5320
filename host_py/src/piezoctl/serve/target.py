"""The target servo as the served bench (``piezoctl serve EXP --target PORT``).

:class:`TargetSession` is :class:`~piezoctl.serve.session.BenchSession` with the loop on
the target: a run is ``piezoctl target run``'s (:func:`piezoctl.engines.target.run_on_target`:
the upload of the law, observer, wave, recorder, feedforward, filter and learning, every
value read back, the arm, the recorder's gap-free stream, the stop with the ramp to 0 V,
the same files), in its own thread, so the server's clients never sit on the link while
the recorder streams. A stop asks the run to stop as Ctrl-C does ``target run``
(``SERVO_COMMAND 2``: the servo ramps to 0 V at ``SERVO_RAMP_V_PER_S``; the records up to
the stop, the ramp's included, are received and written).

What the session reports is the servo's own state: during a run the recorder's status
word (its servo flags: ramp, fault; the controller's ``STATUS_SATURATED``), between runs
the target's Heartbeat and ``SERVO_STATE`` / ``SERVO_FAULT`` (read every
:data:`WATCH_S` s, the fault in words: :func:`~piezoctl.engines.target.describe_fault`).
The stream to the viewers is the recorder's records as they arrive; the full record of a
run is its ``log.parquet`` (the columns and metadata of ``target run --format parquet``).

Parameters: the servo takes them only while idle (``servo.c``: a ParamSet while armed,
running or ramping is refused), so during a run every change is refused with that reason.
Between runs a change is validated by the files' rules and the target's (the front end's
tip range, the wave generator, the law ``target run`` uploads), uploaded as ``target
upload`` does and read back from the target (:func:`read_target`). The learning
(``[learning]``): the servo has no freeze or reset command during a run (it freezes on
its own rules, ``ILC_PERIODS``, ``ILC_GROW``, a fault); between runs ``reset`` makes the
next run start from a zero table, and ``learning.table`` (a ``--set`` key: the last
run's folder, ``state()["learning"]["table_file"]``) from a learned one (uploaded through
``WAVE_TABLE_SEL`` 2 and read back).
"""

from __future__ import annotations

import argparse
import logging
import math
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
from piezoctl_core.config import ConfigError

from piezoctl.serve.live import Busy
from piezoctl.serve.session import BenchSession, _metrics_summary
from piezoctl.serve.stop import STOP_REASON

__all__ = ["WATCH_S", "TargetSession", "read_target"]

log = logging.getLogger("piezoctl.serve")

#: Between runs the servo's state is read this often [s].
WATCH_S = 0.5
#: The target's parameters :func:`read_target` reads (besides the law's words).
TARGET_PARAMS = ("SAMPLE_RATE", "VOLTAGE_LIMIT", "WAVE_KIND", "WAVE_AMPLITUDE",
                 "WAVE_OFFSET", "WAVE_PERIOD", "WAVE_DELAY", "ILC_ENABLE", "FF_ENABLE",
                 "FILT_N")
#: The law's words read back (``pz_icsmc_params_t`` member -> ``--set`` / gains key).
LAW_WORDS = {"u_limit": "controller.u_limit", "lambda": "gains.lambda",
             "delta_d": "gains.delta_d"}
#: Why a change during a run is refused.
IDLE_ONLY = ("the servo takes parameters only while idle (a ParamSet while armed, running "
             "or ramping is refused by the target): stop the run, then set {key}")


def read_target(target: Any) -> dict[str, Any]:
    """The parameters the target holds, read back: ``params`` (:data:`TARGET_PARAMS` by
    name, the law's ``u_limit``, ``lambda``, ``delta_d``) and ``values`` (the ``--set``
    keys they are: ``reference.amplitude``, ``.offset``, ``.frequency`` of a generated
    wave, ``controller.u_limit``, ``gains.lambda``, ``gains.delta_d``).

    Parameters
    ----------
    target : Target
        The connected target.

    Returns
    -------
    dict
    """
    from piezoctl.engines.remote import firmware_params
    from piezoctl.engines.target_config import WAVE_KINDS

    p: dict[str, float] = {n: target.get(n) for n in TARGET_PARAMS}
    ids = {f["name"]: f["id"] for f in firmware_params()["pz_icsmc_params_t"]["fields"]}
    law = {name: target.get_param(ids[name]) for name in LAW_WORDS}
    kind = int(p["WAVE_KIND"])
    generated = kind in (WAVE_KINDS["step"], WAVE_KINDS["square"], WAVE_KINDS["sine"])
    periodic = kind in (WAVE_KINDS["square"], WAVE_KINDS["sine"])
    values: dict[str, Any] = {
        "reference.amplitude": p["WAVE_AMPLITUDE"] if generated else None,
        "reference.offset": p["WAVE_OFFSET"] if generated else None,
        "reference.frequency": (p["SAMPLE_RATE"] / p["WAVE_PERIOD"] if periodic else None),
    }
    values.update({key: law[name] for name, key in LAW_WORDS.items()})
    return {"params": {**p, **{f"CTRL_{n.upper()}": v for n, v in law.items()}},
            "values": values}


class TargetSession(BenchSession):
    """The target servo, one experiment, runs started and stopped on request (module
    docstring).

    Parameters
    ----------
    experiment : str
        Experiment preset name or TOML file.
    args : argparse.Namespace
        ``serve``'s options: ``target`` (the port, as ``target run --port``),
        ``link_timeout`` (the answer timeout, default 2 s), ``connect_timeout``,
        ``observer``, ``overrides`` (``--set``), ``rate``, ``duration``.
    out_root : Path
        Each run writes into ``out_root/runNNN``.

    Raises
    ------
    LinkError, OSError
        The port cannot be opened or the target does not answer.
    ConfigError
        The experiment is one the servo does not run (its rate, law, reference).
    """

    def __init__(self, experiment: str, args: argparse.Namespace, out_root: Path) -> None:
        from piezoctl.engines.target import open_target

        args.front_end = "target"
        self.port = str(args.target)
        self._link = threading.Lock()  # one user of the link at a time (run, watcher, set)
        self._servo: dict[str, Any] = {}
        self._last_status = 0
        self._last_u = math.nan
        self._target_read: dict[str, Any] = {}
        self._closed = threading.Event()
        self._rate = math.nan  # the target's, once connected
        # the files' rules and what target run refuses, before the port is opened
        super().__init__(experiment, args, out_root)
        self.target = open_target(self.port, timeout=args.link_timeout or 2.0,
                                  connect_timeout=getattr(args, "connect_timeout", 0) or 0.0)
        try:
            self._rate = float(self.target.get("SAMPLE_RATE"))
            self._info = self.target.info()
            self._validated(self.exp)  # and its rate
            with self._link:
                self._upload(self.exp, self.overrides)
                self._watch_once()
        except BaseException:
            self.target.close()
            raise
        self._watcher = threading.Thread(target=self._watch, name="pz-serve-target-watch",
                                         daemon=True)
        self._watcher.start()

    # --- parameters ---------------------------------------------------------------

    def _validated(self, exp: Any) -> Any:
        """The files' rules, the target front end's tip range, and what ``target run``
        refuses before the port is opened (the law, the wave), and the target's rate."""
        from piezoctl.engines.target_config import refuse_feedforward, wave_config

        exp = super()._validated(exp)
        refuse_feedforward(exp, "serve --target", servo=True)
        try:
            wave_config(exp)
        except ValueError as exc:
            raise ConfigError("--set", "reference", str(exc)) from None
        if math.isfinite(self._rate) and abs(self._rate - exp.rate_hz) > 1e-6 * exp.rate_hz:
            raise ConfigError("--set", "experiment.rate_hz", f"{exp.rate_hz:g} Hz: the "
                              f"target on {self.port} samples at {self._rate:g} Hz")
        return exp

    def _upload(self, exp: Any, overrides: dict[str, Any]) -> None:
        """Upload ``exp`` as ``target upload`` does and read it back (the link held)."""
        from piezoctl.engines.target import upload_setup
        from piezoctl.setup import resolve

        observer = self.args.observer or exp.observer or "paper_kalman"
        setup = resolve(exp, overrides, observer=observer, strict=False)
        upload_setup(self.target, setup, observer)  # idle or faulted: the fault stays
        self._target_read = read_target(self.target)

    def params(self) -> dict[str, Any]:
        """The parameters of the next run: ``values`` (the experiment as loaded),
        ``overrides``, and ``target``: what the target holds, read back
        (:func:`read_target`: ``values`` by ``--set`` key, ``params`` by name)."""
        return {**super().params(), "target": dict(self._target_read)}

    def _set_next(self, changes: dict[str, Any]) -> dict[str, Any]:
        """Validate ``changes``, upload the experiment with them, read it back (:meth:`_apply`)."""
        return self._apply({**self.overrides, **changes}, changes)

    def _apply(self, merged: dict[str, Any], changes: dict[str, Any]) -> dict[str, Any]:
        """The experiment with the overrides ``merged``, validated, uploaded and read
        back; one the target refuses is undone (the previous one uploaded again)."""
        from piezoctl_core.experiment import Experiment

        from piezoctl.engines.remote import RemoteError
        from piezoctl.engines.target import TargetError
        from piezoctl.link.transport import LinkError

        key = next(iter(changes), "learning.table")
        exp = self._validated(Experiment.load(self.name, merged))
        if not self._link.acquire(timeout=10.0):
            raise Busy("the target's link is busy (a run is starting): set again")
        try:
            if self.running():
                raise Busy(IDLE_ONLY.format(key=key))
            try:
                self._upload(exp, merged)
            except (TargetError, RemoteError, ValueError) as exc:
                try:
                    self._upload(self.exp, self.overrides)
                except (TargetError, RemoteError, LinkError, ValueError):
                    log.exception("could not upload the previous experiment again")
                raise ConfigError("--set", key, f"the target refused it: {exc}") from None
        finally:
            self._link.release()
        with self._lock:
            self.overrides, self.exp = merged, exp
        log.info("parameters set on the target: %s (read back: %s)", changes,
                 {k: self._target_read["values"].get(k) for k in changes})
        return self.params()

    def _set_live(self, changes: dict[str, Any]) -> dict[str, Any]:
        raise Busy(IDLE_ONLY.format(key=next(iter(changes))))

    def learning(self, action: str) -> dict[str, Any]:
        """The learning of ``[learning]`` on the servo (module docstring): during a run
        refused (the servo has no learning command); between runs ``reset`` makes the next
        run start from a zero table (``learning.table`` dropped; ``set_params({"learning.
        table": DIR})`` starts it from a saved one); ``freeze`` and ``unfreeze`` refused
        (nothing learns between runs).

        Parameters
        ----------
        action : {"freeze", "unfreeze", "reset"}

        Returns
        -------
        dict
            :meth:`params` after the change, and ``learning``: what the next run starts
            from (``starts_from``: ``"zero"``).

        Raises
        ------
        ConfigError
            No ``[learning]``; ``freeze`` / ``unfreeze``; a preset whose own table is
            where each run starts.
        Busy
            A run is under way.
        """
        from piezoctl_core.experiment import Experiment

        exp = self.exp
        if getattr(exp, "learning", None) is None:
            raise ConfigError(exp.source, "learning", f"{action}: {exp.name} has no "
                              "[learning] table: nothing to freeze or reset")
        if self.running():
            raise Busy(f"learning {action}: the servo's learning takes no command during "
                       "a run (its parameters only while idle); it freezes by its own "
                       "rules (ILC_PERIODS updates, ILC_GROW, a fault): stop the run, then "
                       "reset it for the next run")
        if action != "reset":
            raise ConfigError(exp.source, "learning", f"{action}: no run is under way, "
                              "nothing learns; on the servo the learning freezes by its own "
                              "rules during a run (ILC_PERIODS, ILC_GROW, a fault)")
        merged = {k: v for k, v in self.overrides.items() if k != "learning.table"}
        own = (Experiment.load(self.name, merged).learning or {}).get("table")
        if own:
            raise ConfigError(exp.source, "learning.table", f"reset: {exp.name}'s own "
                              f"[learning] table = {own!r} is where each run starts: "
                              "edit the file to start from zero")
        out = self._apply(merged, {"learning.table": None})
        return {**out, "learning": {"action": action, "starts_from": "zero"}}

    # --- runs ---------------------------------------------------------------------

    def stop(self, wait: float = 0.0) -> None:
        """Ask the servo to stop (``SERVO_COMMAND 2``: the ramp to 0 V); ``wait`` seconds
        at most for the run to end.

        Parameters
        ----------
        wait : float, optional
            Seconds to wait for the run thread (0: return at once).
        """
        from piezoctl.exitcodes import EXIT_INTERRUPT

        if not self._stop.is_set() and not hasattr(self._stop, "why"):
            self._stop.why = (EXIT_INTERRUPT, STOP_REASON)  # type: ignore[attr-defined]
        super().stop(wait)

    def shutdown(self, code: int | None = None) -> None:
        """Stop the run (the ramp to 0 V), wait for its files, close the link.

        Parameters
        ----------
        code : int, optional
            The stopping signal's exit code (130, 143, 129); None: as a client's stop.
        """
        if code is None:
            self.stop()
        super().shutdown(code)
        self._closed.set()
        w = getattr(self, "_watcher", None)
        if w is not None and w is not threading.current_thread():
            w.join(5)
        with self._link:
            try:
                self.target.close()
            except Exception:  # noqa: BLE001 - closing on the way out
                pass

    def _push(self, block: np.ndarray) -> None:
        """The live hook: the records as they arrive, to the viewers; the servo's flags."""
        from piezoctl.logs.recorder import COLUMNS

        if block.size:
            st = block[-1, COLUMNS.index("status")]
            if math.isfinite(st):
                self._last_status = int(st)
            self._last_u = float(block[-1, COLUMNS.index("u")])
        self.feed.push(block)

    def _run(self, rid: int, exp: Any, out: Path) -> None:
        from piezoctl.engines.remote import RemoteError
        from piezoctl.engines.target import StopRequest, TargetError, TargetFault, run_on_target
        from piezoctl.exitcodes import EXIT_DEVICE, EXIT_LINK
        from piezoctl.link.transport import LinkError
        from piezoctl.logs.logfiles import LogOptions
        from piezoctl.setup import resolve

        observer = self.args.observer or exp.observer or "paper_kalman"
        result: dict[str, Any] = {}
        res = None
        self._last_status, self._last_u = 0, math.nan
        try:
            with self._link:
                setup = resolve(exp, self.overrides, observer=observer, strict=False)
                opts = LogOptions(("parquet",), None, 1, self._push, {
                    "overrides": dict(self.overrides), "transport": self.port,
                    "bench": "target", "mode": "target", "served_by": "piezoctl serve",
                    "serve_run": rid})
                self._phase = "running"
                try:
                    res = run_on_target(setup, self.target, out, observer=observer,
                                        log_options=opts, stop_event=self._stop)
                except StopRequest as exc:  # the client's stop, or the server's signal
                    res = getattr(exc, "run", None)
                except TargetFault as exc:  # the records up to the fault are written
                    res = exc.run
                    result = {"code": exc.exit_code, "reason": str(exc)}
                except (TargetError, RemoteError) as exc:
                    result = {"code": EXIT_DEVICE, "reason": str(exc)}
                except (LinkError, OSError) as exc:
                    result = {"code": EXIT_LINK, "reason": f"{self.port}: {exc}"}
                except ValueError as exc:
                    result = {"code": EXIT_DEVICE, "reason": str(exc)}
                self._watch_once()
        except Exception as exc:  # noqa: BLE001 - the server reports it
            log.exception("run %d failed", rid)
            result = {"code": 1, "reason": f"{type(exc).__name__}: {exc}"}
        finally:
            if res is not None:
                self._after(res, result, out)
            result.setdefault("samples", self.feed.rows)
            self._run_ended(rid, result)

    def _after(self, res: Any, result: dict[str, Any], out: Path) -> None:
        """The run's result from the target's record; the records the viewers did not get
        live (those of the stop's ramp) to them."""
        from piezoctl.logs.recorder import COLUMNS

        log_ = res.log
        n = len(log_["t"]) if log_ is not None else 0
        if n > self.feed.rows:
            self._push(np.column_stack([log_[c][self.feed.rows:] for c in COLUMNS]))
        result.setdefault("code", res.exit_code)
        result.setdefault("reason", res.reason)
        m = res.metrics
        result["samples"] = n
        result["metrics"] = _metrics_summary(m)
        result["records"] = m.get("records")
        if m.get("fault"):
            result["fault"] = m["fault"].get("words")
        u = float(log_["u"][-1]) if n else math.nan
        result["output_V"] = u
        servo = self._servo.get("state")
        # the stop's ramp is in the record (its last command 0 V); after a completed run
        # the servo ramps past the record's end and is idle at 0 V
        result["ramped_to_0V"] = (u == 0.0) if res.exit_code != 0 else servo == "idle"
        lr = m.get("learning")
        if lr and lr.get("table_file"):
            result["learning"] = {k: lr.get(k) for k in ("updates", "frozen", "table_file")}

    # --- the servo's own state ----------------------------------------------------

    def _watch_once(self) -> None:
        """Heartbeat, SERVO_STATE, SERVO_FAULT (the link held by the caller)."""
        from piezoctl.engines.target import describe_fault

        tg = self.target
        try:
            hb = tg.heartbeat()
            st = tg.state()
            code = int(tg.get("SERVO_FAULT"))
            words = describe_fault({"code": code, "detail": None}, self._info) if \
                st == "fault" else None
            self._servo = {"state": st, "fault_code": code, "fault": words,
                           "uptime_ms": int(hb["uptime"]), "node_state": int(hb["state"]),
                           "read_at": time.time(), "link": "ok"}
        except Exception as exc:  # noqa: BLE001 - the state says the link failed
            self._servo = {**self._servo, "link": f"{type(exc).__name__}: {exc}",
                           "read_at": time.time()}

    def _watch(self) -> None:
        while not self._closed.wait(WATCH_S):
            if self.running() or not self._link.acquire(blocking=False):
                continue
            try:
                if not self._closed.is_set():
                    self._watch_once()
            finally:
                self._link.release()

    def state(self) -> dict[str, Any]:
        """The servo's own state (module docstring), JSON-ready: ``state`` (idle,
        starting, running, ramping, completed, stopped, faulted), ``flags``, ``servo``
        (SERVO_STATE, the fault in words, Heartbeat), ``samples``, ``output_V``."""
        from piezoctl.engines.target_config import FLAG_FAULT, FLAG_RAMP

        out = super().state()
        res = dict(self._result)
        servo = dict(self._servo)
        alive = self.running()
        if alive:
            if self._last_status & FLAG_FAULT:  # the records up to it still come
                out["state"] = "faulted"
                out["fault"] = (f"the servo latched a fault at sample {self.feed.rows - 1} "
                                "(its words once the run's records are in)")
            elif self._stop.is_set() or self._last_status & FLAG_RAMP:
                out["state"] = "ramping"
        elif self.run_id == 0 and servo.get("state") == "fault":
            out["state"], out["fault"] = "faulted", servo.get("fault")
        if out["state"] == "faulted" and not alive:  # in words, as target run prints it
            out["fault"] = res.get("fault") or out.get("fault") or servo.get("fault")
        if not alive and self.run_id:
            out["ramped_to_0V"] = res.get("ramped_to_0V")
            out["output_V"] = res.get("output_V")
        elif alive:
            out["output_V"] = self._last_u if math.isfinite(self._last_u) else None
        out.update({"transport": f"target {self.port}", "clock": "target",
                    "servo": servo, "records": res.get("records"),
                    "learning": res.get("learning")})
        return out
