"""The Python host loop: every per-sample step in Python, calling the C law (cffi).

The reference the C real-time loop (:mod:`piezoctl.engines.rtloop`) is checked against,
and the loop of a transport without a file descriptor (CAN, inproc) or of a remote
stepper: :func:`_python_loop` with the checks of every sample (:func:`check_measurement`,
:class:`Stop`), the sequence unwrap and the ramp to 0 V. Run by
:func:`piezoctl.engines.runner.run_experiment`.
"""

from __future__ import annotations

import math
import time
from typing import Any, Protocol

import numpy as np
from piezoctl_core.experiment import Experiment

from piezoctl import signals
from piezoctl.engines.rtloop import FIRST_SAMPLE_TIMEOUT, LoopOutcome
from piezoctl.engines.sim import Progress
from piezoctl.laws.controller import FAULT_MASK, StepOutput
from piezoctl.link.sensor_limits import (
    CHARGE_RANGE_C,
    CURRENT_RANGE_A,
    DEVICE_FAULT_BITS,
    TIP_RANGE_M,
)
from piezoctl.link.transport import LinkError, Measurement, Transport
from piezoctl.logs.recorder import Recorder

# exit codes (documented in `piezoctl run --help`)
EXIT_OK, EXIT_CONFIG, EXIT_LINK, EXIT_SENSOR, EXIT_DEVICE, EXIT_INTERRUPT = 0, 2, 3, 4, 5, 130


class Stop(Exception):
    """Ends the loop: ``code`` is the exit code, ``reason`` says why.

    Parameters
    ----------
    code : int
        Exit code of the run (``EXIT_*``).
    reason : str
        Why it stopped, one line.
    """

    def __init__(self, code: int, reason: str) -> None:
        super().__init__(reason)
        self.code, self.reason = code, reason


def check_measurement(m: Measurement, k: int) -> None:
    """Raise :class:`Stop` for a sample the controller must not act on.

    Parameters
    ----------
    m : Measurement
        The sample as received.
    k : int
        Its sample index.
    """
    vals = {"tip_displacement": m.tip, "charge": m.charge, "current": m.current}
    for name, v in vals.items():
        if not math.isfinite(v):
            raise Stop(EXIT_SENSOR, f"sensor fault at sample {k}: {name} = {v!r}")
    for name, v, lim in (("tip_displacement", m.tip, TIP_RANGE_M),
                         ("charge", m.charge, CHARGE_RANGE_C),
                         ("current", m.current, CURRENT_RANGE_A)):
        if abs(v) > lim:
            raise Stop(EXIT_SENSOR, f"sensor fault at sample {k}: {name} = {v:g} outside "
                                    f"±{lim:g}")
    if m.status & DEVICE_FAULT_BITS:
        raise Stop(EXIT_DEVICE, f"device status 0x{m.status:04x} at sample {k} "
                                "(watchdog or sensor range)")


class RemoteStepper(Protocol):
    """A controller that runs elsewhere (the firmware) and is fed measurements: it does
    its own state estimation. ``step`` returns the command for sample ``k``."""

    name: str
    u_limit: float

    def step(self, k: int, tip: float, charge: float, current: float, r: float) -> StepOutput:
        """The command for sample ``k`` from the target's own estimate.

        Parameters
        ----------
        k : int
            Sample index.
        tip : float
            Measured tip displacement [m].
        charge : float
            Measured charge [C].
        current : float
            Measured current [A].
        r : float
            Reference [m].
        """
        ...

    def close(self) -> None:
        """Close the link to the target."""


def _python_loop(exp: Experiment, transport: Transport, ctrl: Any, obs: Any, rec: Recorder,
                 bar: Progress, clock: str, read_timeout: float, ramp_steps: int,
                 remote: RemoteStepper | None, ff: np.ndarray | None = None,
                 live: Any = None, learning: Any = None) -> LoopOutcome:
    """The reference loop: every per-sample step in Python, calling the C law (cffi).
    ``ff``: the feedforward table of :func:`feedforward_table` (row k for sample k).
    ``learning``: a :class:`piezoctl.engines.learning_host.HostLearning` (``[learning]``):
    the pz_ilc C per sample through cffi, in the C loop's order (pz_rtloop.h).
    ``live``: a :class:`piezoctl.serve.live.LiveChanges` (``piezoctl serve``): its slot is
    looked at once per sample, a change in it taken at that sample boundary."""
    Ts, n = exp.Ts, exp.n_steps
    ff_rows = ff.tolist() if ff is not None else None
    play = ctrl.at if getattr(ctrl, "driven", False) else None  # OpenLoop with a drive
    nan4 = (math.nan,) * 4
    ref = exp.reference
    slot = live.slot if live is not None else None
    if live is not None:
        live.bind(ref, ctrl, learning)
    seen_faults = 0
    k = 0
    u_last = 0.0
    code, reason = EXIT_OK, "completed"
    stale = missed = 0
    t_start = time.monotonic()
    cpu0 = time.thread_time()

    def next_measurement(expect: int) -> Measurement:
        nonlocal stale, missed
        wait = max(read_timeout, FIRST_SAMPLE_TIMEOUT) if expect == 0 else read_timeout
        while True:
            m = transport.read_measurement(wait)
            if m is None:
                raise Stop(EXIT_LINK, f"link timeout: no measurement for sample {expect} "
                                      f"within {wait:g} s on {transport.name}")
            lag = (m.seq - expect) & 0xFFFF
            if lag == 0:
                return m if clock == "lockstep" else _newest(m)
            if lag >= 0x8000:  # older than expected: a stale duplicate, drop it
                stale += 1
                if stale > 100:
                    raise Stop(EXIT_SENSOR, f"stale sequence numbers: {stale} samples older "
                                            f"than {expect}")
                continue
            if clock == "lockstep":
                raise Stop(EXIT_SENSOR, f"sequence gap in lockstep: got {m.seq}, expected "
                                        f"{expect & 0xFFFF}")
            missed += lag  # real time: samples were lost; act on the newest one
            return _newest(m)

    def _newest(m: Measurement) -> Measurement:
        """Real time: if more samples are already waiting, act on the newest one."""
        nonlocal missed
        while (later := transport.read_measurement(0.0)) is not None:
            missed += 1
            m = later
        return m

    try:
        transport.request_sample()
        m = next_measurement(0)
        while k < n:
            if len(transport.faults) > seen_faults:
                f = transport.faults[seen_faults]
                seen_faults = len(transport.faults)
                raise Stop(EXIT_DEVICE, f"fault frame from the bench at sample {k}: {f.name} "
                                        f"(status 0x{f.status:04x}, detail {f.detail})")
            if clock == "realtime":
                k_new = max(k, _unwrap(m.seq, k))
                if k_new >= n:
                    break
                if remote is None:  # gap rule: the amplifier held u_last meanwhile
                    for _ in range(k_new - k):
                        obs.predict(u_last)
                if learning is not None:  # skipped samples teach nothing, keep the phase
                    for kk in range(k, k_new):
                        learning.skip(kk)
                k = k_new
            if slot:  # a live change (piezoctl serve): from this sample on
                ref, ctrl = live.take(k)
            check_measurement(m, k)
            t = k * Ts
            r = ref(t)
            if remote is None:
                est = obs.correct((m.tip, m.charge, m.current))
                if play is not None:  # the open-loop drive: sample k of the waveform
                    o = play(k)
                elif learning is not None:  # the correction from this sample's error
                    c = learning.step(k, r, m.tip)
                    if ff_rows is None:
                        o = ctrl.step(est.x, learning.law_ref(r, c))
                    else:
                        row = ff_rows[k]
                        o = ctrl.step_ff(est.x, learning.law_ref(row[0], c), row[1:])
                    learning.after(k, o.status)
                elif ff_rows is None:
                    o = ctrl.step(est.x, r)
                else:  # the feedforward ICSMC: r_f and its derivatives at sample k
                    row = ff_rows[k]
                    o = ctrl.step_ff(est.x, row[0], row[1:])
                x = est.x
            else:
                o = remote.step(k, m.tip, m.charge, m.current, r)
                x = nan4  # the state estimate lives on the target
            if o.status & FAULT_MASK:
                raise Stop(EXIT_DEVICE, f"controller fault at sample {k}: status 0x{o.status:04x}")
            with signals.deferred():  # a command sent is a sample logged, whatever stops us
                transport.write_command(k, o.u)
                if remote is None:  # real time: command k acts from the next period boundary
                    obs.predict(u_last if clock == "realtime" else o.u)
                u_last = o.u
                now = time.monotonic()
                rec.append((t, r, m.tip, o.u, o.u_unsat, x[0], x[1], x[2], x[3], o.s, o.z,
                            o.fhat, math.nan, o.status, m.t_rx - t_start, now - m.t_rx))
                k += 1
            if k % 1000 == 0:
                bar.update(k)
            if k < n:
                m = next_measurement(k)
    except Stop as exc:
        code, reason = exc.code, exc.reason
    except LinkError as exc:
        code, reason = EXIT_LINK, f"link error: {exc}"
    except KeyboardInterrupt as exc:  # Ctrl-C, SIGTERM, SIGHUP: the code says which
        code, reason = signals.exit_code(exc), signals.reason(exc)
    cpu = time.thread_time() - cpu0
    if live is not None:
        live.closed = True  # no sample takes a change after this one
    if learning is not None and code != EXIT_OK:  # a stop freezes the table
        learning.stop(k)
    ramp_error = ""
    if code != EXIT_OK:
        ramp_error = _ramp_to_zero(transport, k, u_last, ramp_steps, Ts, clock)
    return LoopOutcome(code, reason, k, stale, missed, {},
                       {"cpu_per_period_s": cpu / max(1, k)}, not ramp_error, ramp_error)


def _unwrap(seq16: int, near: int) -> int:
    """The sample index with low 16 bits ``seq16`` closest to ``near``."""
    base = near - (near & 0xFFFF)
    cand = base + seq16
    if cand < near - 0x8000:
        cand += 0x10000
    elif cand > near + 0x8000:
        cand -= 0x10000
    return cand


def _ramp_to_zero(transport: Transport, k: int, u: float, steps: int, Ts: float,
                  clock: str) -> str:
    """Bring the amplifier to 0 V in `steps` periods, then hold 0 V; never raises.
    Returns "" when the ramp was sent, else why not."""
    try:
        for i in range(1, steps + 1):
            transport.write_command(k + i - 1, u * (1 - i / steps))
            if clock == "lockstep":
                transport.read_measurement(0.2)
            else:
                time.sleep(Ts)
    except Exception as exc:  # noqa: BLE001 - the link may be gone; the watchdog takes over
        return str(exc) or type(exc).__name__
    return ""
