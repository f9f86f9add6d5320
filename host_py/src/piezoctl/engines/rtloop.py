"""The C real-time host loop (``host_py/csrc/pz_rtloop.c``) started from Python.

:func:`run_c_loop` hands the link's file descriptor, the C observer and the C controller
instances, and the reference precomputed per sample (for the feedforward ICSMC also its
feedforward reference, r_f and four derivatives per sample) to ``pz_rtloop_run``, which runs in
its own thread (cffi releases the GIL for the call). Per period nothing is allocated and
no Python runs: read + decode the Measurement, check it, observer, controller, encode +
write the VoltageCommand, append the sample to a lock-free single-producer /
single-consumer ring. The calling thread drains the ring into the :class:`Recorder`
and turns Ctrl-C, SIGTERM or SIGHUP (:mod:`piezoctl.signals`) into a stop request (the loop
ramps to 0 V and exits 130, 143 or 129).

The safety rules, the exit codes and the stop messages are those of the Python loop in
:mod:`piezoctl.engines.runner` (docs/decisions/007-host-loop-safety.md), which stays the
reference: in lockstep both give the same log to the last bit.
"""

from __future__ import annotations

import logging
import math
import os
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from piezoctl import signals
from piezoctl.errors import PiezoctlError
from piezoctl.laws import c_kind

log = logging.getLogger("piezoctl.run")

#: Columns of a ring sample, in pz_rtloop_sample_t order (13 doubles + x[4] as 4).
_SAMPLE_DTYPE = np.dtype([
    ("t", "<f8"), ("r", "<f8"), ("y", "<f8"), ("u", "<f8"), ("u_unsat", "<f8"),
    ("x", "<f8", (4,)), ("s", "<f8"), ("z", "<f8"), ("fhat", "<f8"), ("t_wall", "<f8"),
    ("latency", "<f8"), ("k", "<u4"), ("status", "<u4"), ("gap", "<u4"), ("overrun", "<u4"),
])

#: Link timeout for sample 0 (a bench starting up; nothing has been commanded yet) [s].
FIRST_SAMPLE_TIMEOUT = 1.0

_CHANNELS = ("tip_displacement", "charge", "current")
_SCHED = {0: "SCHED_OTHER", 1: "SCHED_FIFO", 2: "SCHED_RR", 3: "SCHED_BATCH", 5: "SCHED_IDLE"}


class CLoopUnavailable(PiezoctlError, ValueError):
    """The C loop cannot run this combination (transport without a file descriptor, a
    controller that is not C, a remote stepper)."""


@dataclass
class LoopOutcome:
    """What a loop (C or Python) hands back to :func:`piezoctl.engines.runner.run_experiment`."""

    code: int
    reason: str
    k: int
    stale: int = 0
    missed: int = 0
    counters: dict[str, int] = field(default_factory=dict)
    extra: dict[str, Any] = field(default_factory=dict)
    ramped: bool = True
    ramp_error: str = ""


def controller_binding(ctrl: Any, lib: Any) -> tuple[int, Any]:
    """(PZ_LAW_* id of the C law table, instance pointer) of a controller, or
    CLoopUnavailable.

    Parameters
    ----------
    ctrl : Controller
        A C controller or the open loop.
    lib : cffi library
        The C build it runs in.
    """
    kind = c_kind(ctrl, lib)
    if kind is not None and kind != lib.PZ_LAW_NONE:
        if getattr(ctrl, "lib", None) is not lib:
            raise CLoopUnavailable("controller and observer precisions differ")
        return kind, ctrl._inst
    if kind is not None:
        return int(lib.PZ_LAW_NONE), None
    raise CLoopUnavailable(f"controller {type(ctrl).__name__} has no C step")


def transport_fd(transport: Any) -> int:
    """The link's file descriptor, or CLoopUnavailable (CAN, inproc)."""
    fileno = getattr(transport, "fileno", None)
    if fileno is None:
        raise CLoopUnavailable(f"transport {transport.name} has no file descriptor "
                               "(the C loop speaks the framed serial protocol)")
    return int(fileno())


def scheduling_note(res: Any, asked_priority: int, asked_lock: bool) -> str:
    """One line: what scheduling the loop had, and why not SCHED_FIFO / mlockall.

    Parameters
    ----------
    res : LoopOutcome
        The C loop's result (what it got).
    asked_priority : int
        The SCHED_FIFO priority asked for (0: none).
    asked_lock : bool
        Whether mlockall was asked for.
    """
    pol = _SCHED.get(int(res.sched_policy), f"policy {res.sched_policy}")
    parts = [f"{pol} priority {res.sched_priority}"]
    if asked_priority > 0 and res.sched_err_no:
        parts.append(f"SCHED_FIFO {asked_priority} refused ({os.strerror(res.sched_err_no)}: "
                     "needs CAP_SYS_NICE or an rtprio limit, see docs/realtime.md)")
    if asked_lock:
        parts.append("memory locked" if res.memory_locked else
                     f"mlockall refused ({os.strerror(res.mlock_err_no)}: needs "
                     "CAP_IPC_LOCK or a memlock limit)")
    return ", ".join(parts)


def _reason(res: Any, lib: Any, name: str, read_timeout: float) -> str:
    """The stop message, worded as the Python loop words it."""
    r, k = int(res.reason), int(res.k)
    if r == lib.PZ_RTLOOP_R_COMPLETED:
        return "completed"
    if r == lib.PZ_RTLOOP_R_TIMEOUT:
        wait = max(read_timeout, FIRST_SAMPLE_TIMEOUT) if k == 0 else read_timeout
        return f"link timeout: no measurement for sample {k} within {wait:g} s on {name}"
    if r == lib.PZ_RTLOOP_R_READ:
        why = os.strerror(res.err_no) if res.err_no else "end of file (peer closed)"
        return f"link error: {name}: read failed: {why}"
    if r == lib.PZ_RTLOOP_R_WRITE:
        return f"link error: {name}: write failed: {os.strerror(res.err_no)}"
    if r == lib.PZ_RTLOOP_R_STALE:
        return f"stale sequence numbers: {res.stale} samples older than {k}"
    if r == lib.PZ_RTLOOP_R_GAP:
        return f"sequence gap in lockstep: got {res.seq_got}, expected {res.seq_expected}"
    if r == lib.PZ_RTLOOP_R_NONFINITE:
        return f"sensor fault at sample {k}: {_CHANNELS[res.channel]} = {float(res.value)!r}"
    if r == lib.PZ_RTLOOP_R_RANGE:
        return (f"sensor fault at sample {k}: {_CHANNELS[res.channel]} = {res.value:g} outside "
                f"±{res.limit:g}")
    if r == lib.PZ_RTLOOP_R_DEVICE_STATUS:
        return f"device status 0x{res.status:04x} at sample {k} (watchdog or sensor range)"
    if r == lib.PZ_RTLOOP_R_FAULT_FRAME:
        from piezoctl_core.protocol import load_protocol

        code = int(res.fault_code)
        fname = next((e.name for e in load_protocol().errors if e.code == code), f"code {code}")
        if fname == "BUSY":  # worded as SerialTransport words the refusal
            return f"{name}: the bench refused this connection (BUSY: another client controls it)"
        return (f"fault frame from the bench at sample {k}: {fname} (status 0x{res.status:04x}, "
                f"detail {res.detail})")
    if r == lib.PZ_RTLOOP_R_CTRL_FAULT:
        return f"controller fault at sample {k}: status 0x{res.status:04x}"
    if r == lib.PZ_RTLOOP_R_STOP:  # the stop request's exit code: 130, 143 or 129
        return signals.reason(int(res.exit_code))
    return "invalid C loop configuration"


def run_c_loop(transport: Any, ctrl: Any, obs: Any, ref: np.ndarray, Ts: float, clock: str,
               read_timeout: float, ramp_steps: int, on_rows: Callable[[list[tuple]], None],
               on_progress: Callable[[int], None] | None = None, *, rt_priority: int = 0,
               lock_memory: bool = False, ring_capacity: int | None = None,
               drain_period: float = 0.01,
               consumer_delay: Callable[[], None] | None = None,
               feedforward: np.ndarray | None = None, learning: Any = None) -> LoopOutcome:
    """Run the C loop to the end of ``ref`` or to a stop (see the module docstring).

    Parameters
    ----------
    transport
        A framed-serial transport with ``fileno()`` (serial device, pty, TCP socket).
    ctrl, obs
        The C controller (or the open loop, which plays its ``[controller.drive]``
        waveform: :func:`piezoctl.engines.batch.drive_series`, clipped to ``±u_limit`` in C) and
        the reset C observer, same precision.
    ref : numpy.ndarray
        Reference per sample [m]; its length is the number of samples.
    Ts : float
        Control period [s].
    clock : {"lockstep", "realtime"}
        The bench's clock (realtime: the loop paces itself and counts deadline misses).
    read_timeout : float
        Seconds to wait for a measurement (the first: at least ``FIRST_SAMPLE_TIMEOUT``).
    ramp_steps : int
        Periods of the ramp to 0 V after a stop.
    on_rows
        Called from this thread with log rows (tuples in :data:`Recorder` column order).
    on_progress : callable, optional
        ``on_progress(samples_done)`` from this thread.
    rt_priority, lock_memory
        Ask for SCHED_FIFO at this priority (0: do not) and mlockall for the run.
    ring_capacity
        Ring size in samples (a power of two; default: 1 s of samples, at least 4096).
    drain_period : float, optional
        Seconds between two drains of the ring (rows to ``on_rows``).
    consumer_delay
        Test hook: called between drains (a slow consumer).
    feedforward : numpy.ndarray, shape (len(ref), 5), optional
        For an FF law of the table (``pz_law_takes_ff``): r_f and its derivatives 1..4 per
        sample (the controller's ``feedforward_series``); None: r and derivatives 0 (the
        static inverse). Not allowed for the other kinds.
    learning : piezoctl.engines.learning_host.HostLearning, optional
        The learning feedforward (``[learning]``): its C instance stepped per sample by the
        C loop (pz_rtloop.h), from ``learning.start`` on; ``learning.frozen_at`` is set.
    """
    fd = transport_fd(transport)
    lib, ffi = obs.lib, obs.ffi
    kind, inst = controller_binding(ctrl, lib)
    n = int(ref.size)
    if ring_capacity is None:
        ring_capacity = 1 << max(12, math.ceil(math.log2(max(2.0, 1.0 / Ts))))
    if ring_capacity < 2 or ring_capacity & (ring_capacity - 1):
        raise ValueError(f"ring_capacity must be a power of two >= 2, got {ring_capacity}")
    from piezoctl_core.protocol import load_protocol

    from piezoctl.link.sensor_limits import (
        CHARGE_RANGE_C,
        CURRENT_RANGE_A,
        DEVICE_FAULT_BITS,
        TIP_RANGE_M,
    )

    ref_c = ffi.new("double[]", n)
    ffi.memmove(ref_c, np.ascontiguousarray(ref, dtype=np.float64).tobytes(), 8 * n)
    cfg = ffi.new("pz_rtloop_config_t *")
    lib.pz_rtloop_config_default(cfg)
    cfg.fd, cfg.Ts, cfg.n_steps, cfg.ref = fd, Ts, n, ref_c
    rd_c = None  # kept alive (cffi owns it) until the loop has returned
    if feedforward is not None:
        ff = np.ascontiguousarray(feedforward, dtype=np.float64)
        if not lib.pz_law_takes_ff(kind) or ff.shape != (n, 5):
            raise ValueError(f"feedforward: a ({n}, 5) table for a feedforward law, "
                             f"got shape {ff.shape} for {type(ctrl).__name__}")
        rd_c = ffi.new("double[]", 5 * n)
        ffi.memmove(rd_c, ff.tobytes(), 8 * 5 * n)
        cfg.rd = rd_c
    drive_c = None  # the open-loop drive (kept alive like rd_c)
    if kind == lib.PZ_LAW_NONE:
        from piezoctl.engines.batch import drive_series

        drive = drive_series(ctrl, n)
        if drive is not None:  # the numbers the batch engine plays, clipped in C alike
            drive_c = ffi.new("double[]", n)
            ffi.memmove(drive_c, np.ascontiguousarray(drive, dtype=np.float64).tobytes(), 8 * n)
            cfg.drive, cfg.u_limit = drive_c, float(ctrl.params.u_limit)
    if getattr(ctrl, "driven", False) and drive_c is None:  # never 0 V instead of a drive
        raise CLoopUnavailable(f"controller {type(ctrl).__name__} has a drive the C loop "
                               "does not play")
    cfg.clock = lib.PZ_RTLOOP_REALTIME if clock == "realtime" else lib.PZ_RTLOOP_LOCKSTEP
    cfg.ctrl_kind = kind
    cfg.ctrl = ffi.NULL if inst is None else ffi.cast("void *", inst)
    cfg.obs = obs._inst
    filt = getattr(ctrl, "_filt", None)
    if getattr(ctrl, "u_filter", None) and filt is not None:
        # the law's filter stage on its command: the controller's own chain (its state is
        # reset with the controller), run in C after the law as pz_batch.c runs it
        if filt._lib is not lib:
            raise CLoopUnavailable("controller filter and observer precisions differ")
        cfg.filt_u, cfg.filt_limit = filt._f, float(ctrl.params.u_limit)
    if learning is not None:
        if kind == lib.PZ_LAW_NONE or learning.ilc.lib is not lib:
            raise CLoopUnavailable("learning: needs a closed-loop law of the observer's "
                                   "precision")
        cfg.ilc, cfg.ilc_from = learning.ilc._inst, int(learning.start)
    cfg.read_timeout, cfg.ramp_steps = read_timeout, ramp_steps
    cfg.first_read_timeout = max(read_timeout, FIRST_SAMPLE_TIMEOUT)
    cfg.tip_limit, cfg.charge_limit, cfg.current_limit = TIP_RANGE_M, CHARGE_RANGE_C, \
        CURRENT_RANGE_A
    cfg.device_fault_bits = DEVICE_FAULT_BITS
    cfg.protocol_version = load_protocol().version
    cfg.rt_priority, cfg.lock_memory = int(rt_priority), int(bool(lock_memory))
    ring = ffi.new("pz_rtloop_sample_t[]", ring_capacity)
    loop = ffi.new("pz_rtloop_t *")
    if lib.pz_rtloop_init(loop, cfg, ring, ring_capacity) != lib.PZ_OK:
        raise ValueError("pz_rtloop_init rejected the configuration")
    batch_n = min(ring_capacity, 4096)
    batch = ffi.new("pz_rtloop_sample_t[]", batch_n)
    buf = ffi.buffer(batch)
    nan = math.nan

    def drain() -> int:
        got = int(lib.pz_rtloop_drain(loop, batch, batch_n))
        if got:
            a = np.frombuffer(buf, dtype=_SAMPLE_DTYPE, count=got)
            x = a["x"].tolist()
            cols = [a[c].tolist() for c in ("t", "r", "y", "u", "u_unsat", "s", "z", "fhat",
                                              "status", "t_wall", "latency")]
            on_rows([(t, r, y, u, uu, xi[0], xi[1], xi[2], xi[3], s, z, fh, nan, st, tw, lat)
                     for t, r, y, u, uu, s, z, fh, st, tw, lat, xi in zip(*cols, x)])
        return got

    # completion is an Event, not Thread.is_alive(): a join interrupted by Ctrl-C can mark
    # a thread stopped while it still runs (CPython 3.11)
    done = threading.Event()

    def body() -> None:
        try:
            lib.pz_rtloop_run(loop)
        finally:
            done.set()

    worker = threading.Thread(target=body, name="pz_rtloop", daemon=True)
    worker.start()
    try:
        while not done.wait(drain_period):
            if consumer_delay is not None:
                consumer_delay()
            with signals.deferred():  # a batch taken from the ring is logged whole
                while drain() == batch_n:
                    pass
            if on_progress is not None:
                on_progress(int(lib.pz_rtloop_progress(loop)))
    except KeyboardInterrupt as exc:  # Ctrl-C, SIGTERM, SIGHUP: the loop exits with its code
        lib.pz_rtloop_request_stop(loop, signals.exit_code(exc))
        while True:
            try:
                if done.wait(0.05):
                    break
            except KeyboardInterrupt:  # a second Ctrl-C: the ramp is already under way
                pass
    while drain():
        pass
    res = loop.res
    if learning is not None:
        learning.from_c(int(res.ilc_frozen_k))
    reason = _reason(res, lib, transport.name, read_timeout)
    note = scheduling_note(res, int(rt_priority), bool(lock_memory))
    if rt_priority > 0 or lock_memory:
        (log.info if not (res.sched_err_no or res.mlock_err_no) else log.warning)(
            "C loop scheduling: %s", note)
    ramp_error = "" if res.ramped else (os.strerror(res.ramp_err_no) if res.ramp_err_no
                                        else "no reply")
    counters = {"dropped": int(res.dropped), "faults": int(res.faults),
                "commands": int(res.commands)}
    extra = {
        "loop": "c", "scheduling": note, "deadline_overruns": int(res.overruns),
        "ring_overruns": int(lib.pz_rtloop_ring_overruns(loop)),
        "cpu_per_period_s": float(res.cpu_s) / max(1, int(res.steps)),
        "loop_wall_s": float(res.wall_s), "measurement_queue_overflow": int(res.queue_overflow),
    }
    return LoopOutcome(int(res.exit_code), reason, int(res.k), int(res.stale), int(res.missed),
                       counters, extra, bool(res.ramped), ramp_error)
