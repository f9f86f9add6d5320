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
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from piezoctl_core.protocol import decode_message

from piezoctl.errors import PiezoctlError
from piezoctl.remote import FirmwareStepper, RemoteError

__all__ = ["CHANNELS", "SERVO_STATES", "Target", "TargetError", "TargetFault", "TargetRun",
           "describe_fault", "fault_exit_code", "open_target", "recorder_config",
           "refuse_feedforward", "run_on_target", "wave_config"]

#: Recorder channels, bit i of REC_CHANNELS (controller_c/firmware/recorder.h).
CHANNELS = ("r", "y", "u", "u_unsat", "q", "qdot", "Q", "Qdot", "s", "z", "fhat", "status",
            "Q_meas", "Qdot_meas")
#: SERVO_STATE values.
SERVO_STATES = ("idle", "armed", "running", "ramp", "fault")
WAVE_KINDS = {"zero": 0, "step": 1, "square": 2, "sine": 3, "chirp": 4, "table": 5}
#: Reference kinds the wave generator computes itself; the others go through the table.
GENERATED_KINDS = ("zero", "step", "square", "sine")
#: Points of the firmware's wave table (``WAVE_TABLE_MAX`` in firmware/wave.h).
WAVE_TABLE_POINTS = 4096
CMD_ARM, CMD_STOP, CMD_TRIGGER, CMD_CLEAR = 1.0, 2.0, 3.0, 4.0
#: Default channels: everything log.csv has (r .. status).
DEFAULT_CHANNELS = CHANNELS[:12]


#: Servo flags in the recorder's status channel (status | flags << 16, recorder.h).
FLAG_FAULT, FLAG_RAMP = 0x01 << 16, 0x02 << 16
_STATUS = CHANNELS.index("status")
#: SENSOR_RANGE detail: bit i channel i out of range, bit 3 + i the same channel NaN.
_FE_CHANNELS = (("tip", "limit_tip", "m"), ("charge", "limit_charge", "C"),
                ("current", "limit_current", "A"))


class TargetError(PiezoctlError, RuntimeError):
    """The target refused a configuration, faulted, or lost records."""


class TargetFault(TargetError):
    """The target latched a fault during a run (the message says which, in words).

    Parameters
    ----------
    message : str
        The fault in words (:func:`describe_fault`).
    exit_code : int
        The exit code of the command (:func:`fault_exit_code`).
    run : TargetRun, optional
        What was recorded up to the fault.

    Attributes
    ----------
    exit_code : int
        :func:`fault_exit_code` of the fault.
    run : TargetRun or None
        What was recorded up to the fault (log, metrics; the files are written).
    """

    def __init__(self, message: str, exit_code: int, run: TargetRun | None = None) -> None:
        super().__init__(message)
        self.exit_code = exit_code
        self.run = run


def _error_names() -> dict[int, tuple[str, str]]:
    from piezoctl_core.protocol import load_protocol

    return {e.code: (e.name, e.doc) for e in load_protocol().errors}


def fault_exit_code(code: int) -> int:
    """The exit code of a target fault: a sensor channel out of range or NaN and a silent
    front end (no measurement) are sensor faults (4), the host link lost is a link error
    (3), every other fault code a device fault (5)."""
    from piezoctl.exitcodes import EXIT_DEVICE, EXIT_LINK, EXIT_SENSOR

    name = _error_names().get(int(code), ("", ""))[0]
    return {"SENSOR_RANGE": EXIT_SENSOR, "WATCHDOG": EXIT_SENSOR,
            "LINK_LOST": EXIT_LINK}.get(name, EXIT_DEVICE)


def _micro(v: float, unit: str) -> str:
    return f"{v * 1e6:.4g} \N{MICRO SIGN}{unit}"


def describe_fault(fault: dict[str, Any], info: dict[str, Any] | None = None,
                   sample: int | None = None) -> str:
    """One line in words for a target Fault (``{"code", "status", "detail"}``).

    Every code of the protocol's errors table (config/protocol/piezoctl_protocol.toml)
    has words: its ``doc``, and for the servo's own faults what happened with the
    numbers of ``info`` (:meth:`Target.info`: the channel's range, the watchdog periods,
    the host timeout). E.g. ``current channel out of range (±102.4 µA) at sample 1002``.

    Parameters
    ----------
    fault : dict
        The Fault's fields (``detail`` may be None when only SERVO_FAULT is known).
    info : dict, optional
        :meth:`Target.info` of the run (the limits in force).
    sample : int, optional
        The sample (record index) the fault latched at.
    """
    info = info or {}
    code, detail = int(fault["code"]), fault.get("detail")
    name, doc = _error_names().get(code, (f"code {code}", "unknown fault code"))
    if name == "SENSOR_RANGE" and detail:
        parts = []
        for i, (ch, lim, unit) in enumerate(_FE_CHANNELS):
            if detail & (8 << i):
                parts.append(f"{ch} channel invalid (NaN: a failed conversion)")
            elif detail & (1 << i):
                rng = f" (\N{PLUS-MINUS SIGN}{_micro(info[lim], unit)})" if lim in info else ""
                parts.append(f"{ch} channel out of range{rng}")
        words = " and ".join(parts)
    elif name == "SENSOR_RANGE":
        words = "a sensor channel out of range or invalid"
    elif name == "WATCHDOG":
        n = f"{detail:g} " if detail is not None else ""
        cfg = info.get("fe_watchdog_periods")
        words = (f"front end silent: no completed conversion for {n}sample periods"
                 + (f" (FE_WATCHDOG_PERIODS {cfg:g})" if cfg is not None else "")
                 + ", output at 0 V")
    elif name == "LINK_LOST":
        ms = info.get("host_timeout_ms")
        words = ("host link silent" + (f" for {ms:g} ms" if ms is not None else "")
                 + " (HOST_POLICY 1): the target ramped to 0 V")
    elif name == "CONTROLLER_FAULT" and detail is not None:
        from piezoctl_core.protocol import load_protocol

        bits = [b.name for b in load_protocol().status_bits if int(detail) & b.value]
        words = f"controller fault, status 0x{int(detail):04x} ({', '.join(bits) or 'none'})"
    else:
        words = f"{doc} ({name}" + (f", detail {detail}" if detail is not None else "") + ")"
    return words + (f" at sample {sample}" if sample is not None else "")


def refuse_feedforward(exp: Any, what: str) -> None:
    """Refuse, before any port is opened, an experiment whose controller is the
    feedforward ICSMC (kind ``icsmc_ff``): the firmware servo runs the feedback law alone
    (it has no table of r_f and its derivatives per sample); or an ``open_loop`` (a
    ``[controller.drive]`` the target would not play).

    Parameters
    ----------
    exp : piezoctl_core.experiment.Experiment
        The experiment to run or upload.
    what : str
        The command, for the message (e.g. ``"target run"``).

    Raises
    ------
    ConfigError
        One line naming the controller, its kind and what to use instead (exit 2).
    """
    from piezoctl_core.config import ConfigError

    from piezoctl.controller import controller_kind

    path, kind = controller_kind(exp.controller)
    if kind == "icsmc_ff":
        raise ConfigError(path, "controller.kind",
                          f"{what}: controller {exp.controller!r} is kind icsmc_ff (reference "
                          "feedforward), which the firmware servo does not run (feedback "
                          "only): use a kind icsmc design on the target (e.g. "
                          "icsmc_auto_strong, the same feedback), or the host loop "
                          "`piezoctl run` / `piezoctl sim` for icsmc_ff")
    if kind == "open_loop":  # a drive would not be played: refuse, never 0 V instead
        raise ConfigError(path, "controller.kind",
                          f"{what}: controller {exp.controller!r} is kind open_loop (an "
                          "open-loop drive or 0 V), which the firmware servo does not play "
                          "(it runs the ICSMC): run the drive with the host loop "
                          "`piezoctl run` (serial, TCP, inproc) or `piezoctl sim`")


def _f32(x: float) -> float:
    return float(np.float32(x))


def wave_config(exp: Any) -> tuple[dict[str, float], list[float] | None]:
    """The wave-generator parameters (``WAVE_*`` names) that play ``exp.reference``.

    Step: a delay of ``k0`` samples (the first ``k`` with ``k Ts >= t0``, as ``sim``).
    Square: period ``rate / frequency`` samples (must be an integer, even). Sine: period
    ``rate / frequency`` samples and the phase. Zero: kind 0. The excitation kinds
    (chirp, multisine, PRBS, triangle, CSV) are sampled at the control rate into the wave
    table, played once from the first sample. Returns ``(params, table)``: ``table`` is
    None for the kinds generated on the target, else the points to upload.

    Raises
    ------
    ValueError
        A square wave of a non-integer or odd number of samples, or an excitation longer
        than the wave table (:data:`WAVE_TABLE_POINTS` samples).
    """
    ref = exp.reference
    Ts = exp.Ts
    if ref.kind not in GENERATED_KINDS:
        return _sampled_wave(exp)
    p: dict[str, float] = {"WAVE_KIND": WAVE_KINDS[ref.kind], "WAVE_AMPLITUDE":
                           ref.amplitude, "WAVE_OFFSET": ref.offset, "WAVE_RATE_DIV": 1,
                           "WAVE_REPEAT": 0, "WAVE_TRIGGER": 0, "WAVE_PHASE": ref.phase}
    if ref.kind == "zero":
        p.update(WAVE_AMPLITUDE=0.0, WAVE_OFFSET=0.0, WAVE_PHASE=0.0)
        return p, None
    k0 = 0
    while k0 * Ts < ref.t0:
        k0 += 1
    p["WAVE_DELAY"] = k0
    if ref.kind in ("square", "sine"):
        period = exp.rate_hz / ref.frequency
        if ref.kind == "square" and (abs(period - round(period)) > 1e-9 or round(period) % 2):
            raise ValueError(f"{exp.name}: reference.frequency {ref.frequency:g} Hz: the "
                             "target plays a square wave of an even whole number of samples")
        p["WAVE_PERIOD"] = round(period) if ref.kind == "square" else period
    return p, None


def _sampled_wave(exp: Any) -> tuple[dict[str, float], list[float]]:
    n = exp.n_steps
    if n > WAVE_TABLE_POINTS:
        raise ValueError(
            f"{exp.name}: a {exp.reference.kind} reference is played from the target's wave "
            f"table, which holds {WAVE_TABLE_POINTS} samples; this run needs {n} "
            f"({exp.duration:g} s at {exp.rate_hz:g} Hz): shorten it to "
            f"{WAVE_TABLE_POINTS / exp.rate_hz:g} s (--duration) or run it with sim / run")
    values = [float(exp.reference(k * exp.Ts)) for k in range(n)]
    return table_wave(values)


def table_wave(values: list[float], rate_div: int = 1, repeat: int = 1,
               delay: int = 0) -> tuple[dict[str, float], list[float]]:
    """Wave parameters for an uploaded table played ``repeat`` times (amplitude 1).

    Parameters
    ----------
    values : list of float
        The table, one point per played sample [m].
    rate_div : int, optional
        Samples per table point.
    repeat : int, optional
        Times the table is played (0: forever).
    delay : int, optional
        Samples before the table starts.
    """
    return ({"WAVE_KIND": WAVE_KINDS["table"], "WAVE_AMPLITUDE": 1.0, "WAVE_OFFSET": 0.0,
             "WAVE_RATE_DIV": rate_div, "WAVE_REPEAT": repeat, "WAVE_TRIGGER": 0,
             "WAVE_DELAY": delay, "WAVE_TABLE_LEN": len(values)}, list(values))


def recorder_config(channels: tuple[str, ...] = DEFAULT_CHANNELS, rate_div: int = 1,
                    trigger: str = "wave", length: int = 0, thresh_channel: str = "y",
                    threshold: float = 0.0) -> dict[str, float]:
    """Recorder parameters (``REC_*`` names).

    Parameters
    ----------
    channels : tuple of str, optional
        Recorded channels, names of :data:`CHANNELS` (default: every column of log.csv).
    rate_div : int, optional
        Record every ``rate_div``-th sample.
    trigger : {"wave", "threshold", "host"}, optional
        Start at the wave's start, when ``thresh_channel`` crosses ``threshold``, or on the
        host's trigger command.
    length : int, optional
        Records to take, then the stream ends; 0: until stopped.
    thresh_channel : str, optional
        Channel of the threshold trigger.
    threshold : float, optional
        Level of the threshold trigger, in the channel's SI unit.
    """
    bad = [c for c in channels if c not in CHANNELS]
    if bad or not channels:
        raise ValueError(f"recorder channels {bad or channels!r}: choose from {', '.join(CHANNELS)}")
    mask = sum(1 << CHANNELS.index(c) for c in set(channels))
    return {"REC_CHANNELS": mask, "REC_RATE_DIV": rate_div,
            "REC_TRIGGER": {"wave": 0, "threshold": 1, "host": 2}[trigger],
            "REC_THRESH_CHANNEL": CHANNELS.index(thresh_channel), "REC_THRESHOLD": threshold,
            "REC_LENGTH": length}


class Target(FirmwareStepper):
    """The firmware's servo over a serial URL (see the module docstring).

    Records (``RecorderRecord``) and Faults arriving while waiting for an answer are kept
    in :attr:`records` / :attr:`faults`; nothing is dropped.

    Parameters
    ----------
    url : str
        pyserial URL of the firmware's UART: ``socket://127.0.0.1:PORT`` (QEMU),
        ``/dev/ttyACM0`` (a board).
    baudrate : int, optional
        UART rate [bit/s].
    timeout : float, optional
        Answer timeout [s] of every request.
    connect_timeout : float, optional
        How long [s] to retry opening ``url`` (a QEMU still booting); 0: once.
    """

    _role = "the target"
    _scheme = "target"
    _config_error = TargetError

    def __init__(self, url: str, baudrate: int = 2_625_000, timeout: float = 2.0,
                 connect_timeout: float = 0.0) -> None:
        super().__init__(url, baudrate, timeout, connect_timeout)
        self.records: list[tuple[int, tuple[float, ...]]] = []
        self._pids = {p.name: p.id for p in self._proto.params}
        self._seq_wave = 0
        self._fault_record: int | None = None  # index in records of the record flagged fault

    def pid(self, name: str) -> int:
        """Parameter id of a protocol parameter name."""
        return self._pids[name]

    def _keep(self, msg: str, fields: dict[str, Any], frame: Any) -> bool:
        """Store a record or a fault; True if the frame was one."""
        if msg == "RecorderRecord":
            self.records.append((int(fields["index"]), tuple(fields[f"v{i}"] for i in range(14))))
            return True
        if msg == "Fault":
            self.faults.append({"seq": frame.seq, **fields})
            return True
        return False

    def poll(self, seconds: float) -> None:
        """Receive (records, faults) for ``seconds`` of wall time.

        Reads whatever has arrived every 5 ms instead of waking per byte: the stream is
        throughput, not latency, and a reader woken per byte competes with the target
        (QEMU) for the CPU.
        """
        from piezoctl.signals import deferred

        deadline = time.monotonic() + seconds
        while True:
            with deferred():  # a stop signal never drops frames already read
                fresh = self._frames(deadline, wait=0.0)
                frames, self._pending = self._pending + fresh, []
                for frame in frames:
                    msg, fields = decode_message(frame, self._proto)
                    self._keep(msg.name, fields, frame)
            if time.monotonic() >= deadline:
                return
            if not fresh:
                time.sleep(0.005)

    # ------------------------------------------------------------------ parameters
    def get(self, name: str) -> float:
        """ParamGet by protocol name."""
        return self.get_param(self.pid(name))

    def set(self, name: str, value: float) -> float:
        """ParamSet by name; the value read back must be the float32 of ``value``.

        Parameters
        ----------
        name : str
            Parameter name (``PARAM_*`` of the firmware without the prefix, e.g. ``"WAVE_KIND"``).
        value : float
            The value, in the parameter's SI unit.
        """
        got = self.set_param(self.pid(name), float(value))
        if got != _f32(value):
            raise TargetError(f"{name}: wrote {value!r}, target holds {got!r}")
        return got

    def configure(self, params: dict[str, float]) -> None:
        """Set every parameter (read back and verified)."""
        for name, value in params.items():
            self.set(name, value)

    def upload_table(self, values: list[float]) -> None:
        """Write the wave table and read it back (12 points per frame)."""
        vmax = int(self.get("WAVE_TABLE_MAX"))
        if not 1 <= len(values) <= vmax:
            raise TargetError(f"wave table of {len(values)} points: the target holds 1..{vmax}")
        for i in range(0, len(values), 12):
            chunk = [_f32(v) for v in values[i:i + 12]]
            fields = {"index": i, "count": len(chunk)}
            fields.update({f"v{j}": (chunk[j] if j < len(chunk) else 0.0) for j in range(12)})
            self._seq_wave = (self._seq_wave + 1) & 0xFFFF
            self._send("WaveTable", fields, self._seq_wave)
            back = self._recv("WaveTable", self._seq_wave, f"WaveTable read-back at {i}")
            got = [float(back[f"v{j}"]) for j in range(len(chunk))]
            if got != chunk:
                raise TargetError(f"wave table point {i}..: wrote {chunk}, read back {got}")

    def read_table(self, n: int) -> list[float]:
        """Read ``n`` points of the wave table."""
        out: list[float] = []
        for i in range(0, n, 12):
            cnt = min(12, n - i)
            self._seq_wave = (self._seq_wave + 1) & 0xFFFF
            self._send("WaveTableRead", {"index": i, "count": cnt}, self._seq_wave)
            back = self._recv("WaveTable", self._seq_wave, f"WaveTable at {i}")
            out += [float(back[f"v{j}"]) for j in range(cnt)]
        return out

    # ------------------------------------------------------------------ servo
    def command(self, cmd: float) -> None:
        """SERVO_COMMAND (1 arm, 2 stop, 3 trigger, 4 clear fault)."""
        try:
            self.set_param(self.pid("SERVO_COMMAND"), cmd)
        except RemoteError as exc:
            raise TargetError(f"the target refused SERVO_COMMAND {cmd:g} (state "
                              f"{self.state()}, fault {self.get('SERVO_FAULT'):g})") from exc

    def state(self) -> str:
        """SERVO_STATE as a name."""
        return SERVO_STATES[int(self.get("SERVO_STATE"))]

    def stop(self, timeout: float = 5.0) -> str:
        """Stop with the ramp to 0 V; wait (records keep arriving) until idle or faulted."""
        self.command(CMD_STOP)
        deadline = time.monotonic() + timeout
        st = self.state()
        while st in ("running", "ramp", "armed") and time.monotonic() < deadline:
            self.poll(0.05)
            st = self.state()
        return st

    def info(self) -> dict[str, Any]:
        """Version, rate, limits, state, front end, wave table and recorder capacity."""
        hb = self.heartbeat()
        names = ("SAMPLE_RATE", "VOLTAGE_LIMIT", "LIMIT_TIP", "LIMIT_CHARGE", "LIMIT_CURRENT",
                 "FE_ADC_BITS", "FE_TIP_LSB", "FE_CHARGE_LSB", "FE_CURRENT_LSB", "FE_DAC_LSB",
                 "FE_WATCHDOG_PERIODS", "HOST_POLICY", "HOST_TIMEOUT_MS", "WAVE_TABLE_MAX",
                 "REC_CAPACITY", "SERVO_FAULT", "SERVO_SAMPLES")
        d: dict[str, Any] = {"protocol_version": hb["protocol_version"], "uptime_ms": hb["uptime"],
                             "node_state": hb["state"], "state": self.state()}
        d.update({n.lower(): self.get(n) for n in names})
        return d

    def collect(self, n: int, timeout: float, on_progress: Callable[[int], None] | None = None
                ) -> list[tuple[int, tuple[float, ...]]]:
        """Receive records until ``n`` have arrived, or until the run ends at a fault.

        ``timeout`` bounds the wall time without a new record (a liveness check only). A
        fault ends the wait at once: a Fault frame (nonzero code) or a record flagged
        fault. The records up to the fault still come (the recorder streams behind the
        loop): the wait ends with the record flagged fault, or when no record has come
        for :attr:`timeout` (the answer timeout) after the Fault frame (e.g. the ramp of a
        ``LINK_LOST``, a recorder past its length). Check :meth:`fault_seen` after.

        Parameters
        ----------
        n : int
            Records expected (the recorder's length).
        timeout : float
            Longest wall time [s] without a new record.
        on_progress : callable, optional
            ``on_progress(records_so_far)`` after each batch of records.

        Raises
        ------
        TargetError
            No record for ``timeout`` s without a fault: the target missed samples.
        """
        last_n, last_t = len(self.records), time.monotonic()
        scanned = 0
        while len(self.records) < n:
            self.poll(0.2)
            for i in range(scanned, len(self.records)):
                if int(self.records[i][1][_STATUS]) & FLAG_FAULT:
                    del self.records[i + 1:]  # the recorder stops at the fault sample
                    self._fault_record = i
                    break
            scanned = len(self.records)
            if len(self.records) != last_n:
                last_n, last_t = len(self.records), time.monotonic()
                if on_progress:
                    on_progress(last_n)
            if self._fault_record is not None:
                break
            idle = time.monotonic() - last_t
            if self.fault_frame() is not None and idle > self.timeout:
                break  # the fault's records are all in (none for `timeout` s after it)
            if idle > timeout:
                if self.state() == "fault":  # a fault whose frame did not arrive
                    break
                raise TargetError(f"no record for {timeout:g} s after {last_n} of {n} "
                                  f"(state {self.state()}): the target missed samples")
        return self.records[:n]

    def fault_frame(self) -> dict[str, Any] | None:
        """The first Fault frame with a nonzero code received since :meth:`collect`
        began (``records``/``faults`` cleared), else None."""
        return next((f for f in self.faults if f["code"]), None)

    def fault_seen(self) -> tuple[dict[str, Any], int | None] | None:
        """After :meth:`collect`: ``(fault, sample)`` if the run ended at a fault, else
        None. ``fault`` is the Fault frame's fields, or ``{"code": SERVO_FAULT, "detail":
        None}`` when only the record or the state said so; ``sample`` is the index of the
        record flagged fault (for LINK_LOST: the first of the ramp), None if unknown."""
        f = self.fault_frame()
        k = self._fault_record
        if f is None and k is None and self.state() != "fault":
            return None
        if f is None:
            f = {"code": int(self.get("SERVO_FAULT")), "status": 0, "detail": None}
        if k is None:
            k = next((i for i, r in enumerate(self.records)
                      if int(r[1][_STATUS]) & (FLAG_FAULT | FLAG_RAMP)), None)
        return f, (int(self.records[k][0]) if k is not None else None)


def open_target(spec: str, timeout: float = 2.0, connect_timeout: float = 0.0) -> Target:
    """``URL[@BAUD]`` (or ``firmware:URL[@BAUD]``) -> a :class:`Target` (Heartbeat checked).

    Parameters
    ----------
    spec : str
        ``URL[@BAUD]`` or ``firmware:URL[@BAUD]``: ``socket://127.0.0.1:4321`` (``make
        qemu-servo``), ``/dev/ttyACM0@2625000``.
    timeout : float, optional
        Answer timeout [s] of every request.
    connect_timeout : float, optional
        How long [s] to retry the connection (a QEMU still booting); 0: once.
    """
    rest = spec.split(":", 1)[1] if spec.startswith("firmware:") else spec
    url, _, baud = rest.rpartition("@") if "@" in rest else (rest, "", "")
    t = Target(url, int(float(baud)) if baud else 2_625_000, timeout, connect_timeout)
    try:
        t.heartbeat()
    except BaseException:
        t.close()
        raise
    return t


def check_gap_free(records: list[tuple[int, tuple[float, ...]]]) -> None:
    """Raise :class:`TargetError` unless the indices are 0, 1, 2, ... without a gap."""
    idx = np.array([r[0] for r in records], dtype=np.int64)
    bad = np.nonzero(idx != np.arange(len(idx)))[0]
    if len(bad):
        i = int(bad[0])
        raise TargetError(f"recorder: record {i} has index {int(idx[i])}: "
                          f"{int(idx[i]) - i} sample(s) lost")


@dataclass
class TargetRun:
    """What :func:`run_on_target` produced."""

    log: dict[str, np.ndarray]
    metrics: dict[str, float]
    out_dir: Path | None
    info: dict[str, Any]
    faults: list[dict[str, Any]]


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
    from piezoctl.recorder import COLUMNS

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


def run_on_target(exp: Any, target: Target, out_dir: str | Path | None, *,
                  observer: str = "paper_kalman", extra: dict[str, float] | None = None,
                  table: list[float] | None = None, record_timeout: float = 30.0,
                  progress: bool = False, log_options: Any = None) -> TargetRun:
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
    (:class:`piezoctl.logfiles.LogOptions`): the log's formats, channels, decimation.

    Parameters
    ----------
    exp : Experiment
        The experiment; its rate must be the firmware's ``SAMPLE_RATE`` [Hz].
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
    log_options : piezoctl.logfiles.LogOptions, optional
        Formats, channels, decimation of the log.
    """
    from piezoctl.metrics import compute_metrics
    from piezoctl.recorder import COLUMNS

    rate = target.get("SAMPLE_RATE")
    if abs(rate - exp.rate_hz) > 1e-6 * exp.rate_hz:
        raise TargetError(f"the target samples at {rate:g} Hz, {exp.name} needs "
                          f"{exp.rate_hz:g} Hz: rebuild the firmware with RATE_HZ={exp.rate_hz:g}")
    if target.state() == "fault":
        target.command(CMD_CLEAR)
    params = target.upload_experiment(exp, observer)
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
        stopped = signals.exit_code(stop)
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
        why = f"{signals.reason(stopped)} at sample {len(records)} of {n}"
        metrics.update({"exit_code": stopped, "reason": signals.reason(stopped),
                        "samples_planned": n, "verdict": "interrupted",
                        "verdict_reason": why, "verdict_exit_code": stopped})
    else:
        metrics.update({"exit_code": 0, "reason": "completed"})
    out_path = Path(out_dir) if out_dir is not None else None
    if out_path is not None:
        from piezoctl.logfiles import open_recorder
        from piezoctl.plots import plot_run, run_title

        out_path.mkdir(parents=True, exist_ok=True)
        if log_options is not None and log_options.live is not None:
            from dataclasses import replace

            log_options = replace(log_options, live=None)  # fed as the records came
        with open_recorder(out_path, exp, log_options) as r:
            for i in range(len(records)):
                r.append(tuple(int(log[c][i]) if c == "status" else float(log[c][i])
                               for c in COLUMNS))
        meta = {"experiment": exp.name, "source": exp.source, "plant": exp.plant,
                "controller": exp.controller, "observer": observer, "precision": "f32",
                "rate_hz": exp.rate_hz, "duration_s": exp.duration, "mode": "target",
                "target": {k: v for k, v in info.items()}}
        (out_path / "metrics.json").write_text(json.dumps({**meta, **metrics}, indent=2) + "\n")
        if records:
            plot_run(log, out_path / "plot.png", run_title(exp), float(params.u_limit),
                     exp=exp, metrics=metrics,
                     subtitle=f"on the target via {getattr(target, 'name', '')} · observer "
                     f"{observer} (f32, loop paced by the front end)"
                     + (f" · {metrics['reason']}" if fault_exc is not None else "")
                     + (f" · {metrics['verdict_reason']}" if stop is not None else ""))
    res = TargetRun(log, metrics, out_path, info, list(target.faults))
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
