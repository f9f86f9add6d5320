"""The emulated bench: HV amplifier + charge amplifier + displacement sensor around the
plant, speaking protocol messages (``config/protocol/piezoctl_protocol.toml``).

Transport-agnostic and free of I/O: a server (:mod:`.servers`) or the host's in-process
transport feeds it decoded messages with :meth:`EmulatedBench.handle` and calls
:meth:`EmulatedBench.tick` regularly; both return the replies as
``(message name, fields, seq)`` tuples.

Clocks
------
``lockstep`` (deterministic, for CI)
    The bench holds sample index ``k`` (``t_k = k*Ts``). A host ``Heartbeat`` is
    answered with a ``Heartbeat`` and the ``Measurement`` of sample ``k`` (seq ``k``)
    without advancing. A ``VoltageCommand`` with seq ``k`` is applied through the
    amplifier over ``[t_k, t_k+1)`` with the disturbance ``F_m(t_k)``, the plant advances
    one period, ``k += 1`` and the reply is the ``Measurement`` with seq ``k`` (the state
    at ``t_k+1``). A command with any other seq is answered with ``Fault STALE_SEQ``
    (detail = ``expected << 16 | received``, both mod 2^16) and ignored. With the
    experiment's ``[emulator] command_delay = d`` the amplifier gets the command of
    sample ``k - d`` instead (0 V before the first): what the realtime bench does with
    d = 1, deterministically.
``realtime``
    The plant runs on the wall clock ``now`` (seconds, from the first message the bench
    receives other than a ``ParamGet`` / ``ParamSet``: the bench "powers up" when the host
    first talks to it; the parameter check a host makes at connect does not start the
    stream) with the last
    commanded voltage; one ``Measurement`` per period (seq ``k`` after the step).
    A command must be newer than the last accepted one (modular, half range), else
    ``STALE_SEQ``; it takes effect from the next period boundary.

Measurement of sample k
-----------------------
``tip_displacement`` = sensor(phi_l * q), ``charge`` = charge amplifier(Q),
``current`` = current monitor(dQ/dt), ``amp_voltage`` = the amplifier output actually
applied over the period that ended at ``t_k``, ``status`` = device bits. The values of a
sample are computed (and the noise drawn) once, so asking twice gives the same numbers.

Watchdog and link loss
----------------------
Armed by the first valid ``VoltageCommand``; the next valid command clears a trip. A
trip sets the amplifier to 0 V, sets ``PZ_STATUS_WATCHDOG`` and emits one ``Fault``.
Frames that fail decoding never reach the bench, so they do not feed it; neither does a
stale or a non-finite command.

``realtime``
    The watchdog counts the wall clock ``now``: no valid command for ``watchdog_ms``
    (checked in ``handle`` and ``tick``) → ``Fault WATCHDOG`` (detail = ms since the last
    command).
``lockstep``
    Nothing depends on the wall clock except a dead-peer check. The watchdog counts
    bench time: when a period is about to start ``watchdog_ms`` or more of bench time
    after the last valid command (only non-finite commands advance the bench without
    feeding it) → ``Fault WATCHDOG`` (detail = ms of bench time). Link loss, checked in
    ``tick`` only (a message arriving proves the peer alive): no valid command for
    ``link_timeout_s`` of the wall clock (default 10 s, twice the host's 5 s lockstep read
    timeout, so a host paused by a loaded machine is not taken for a dead one) →
    ``Fault LINK_LOST`` (detail = ms). A loaded machine therefore changes nothing
    in a lockstep run unless the host stalls for longer than ``link_timeout_s``.

Other messages
--------------
* A non-finite ``voltage`` is applied as 0 V and answered with ``Fault BAD_PARAM``
  (detail = 0x02, the VoltageCommand id). In lockstep it still advances ``k`` (the reply
  Measurement follows), so the host's loop does not stall; it does not feed the watchdog.
* A ``Heartbeat`` with another ``protocol_version`` → ``Fault VERSION_MISMATCH``
  (detail = the peer's version); the amplifier stays at 0 V until a Heartbeat with the
  right version arrives.
* ``ParamGet`` / ``ParamSet`` addressed to the amplifier, the DAQ or broadcast →
  ``ParamValue`` with the request's seq: WATCHDOG_MS (rw, 1..1000), VOLTAGE_LIMIT (rw,
  0..80 V, above → BAD_PARAM, unchanged), SAMPLE_RATE (read-only here: the rate is the
  experiment's → READ_ONLY), CLOCK_MODE (ro: 0 lockstep, 1 realtime), PROTOCOL_VERSION,
  NODE_ID (ro). Unknown param → BAD_PARAM,
  value 0. Requests addressed to another node are ignored (counted).
* Messages a bench does not take (StateCommand, Measurement, ...) → ``Fault UNKNOWN_MSG``
  (detail = msg id). A Fault from the host is counted, not answered.

Reply seqs: Measurement = ``k mod 2^seq_bits``; ParamValue = the request's; Heartbeat and
Fault = the bench's own per-stream counters.
"""

from __future__ import annotations

import math
from typing import Any

from piezoctl_core.protocol import load_protocol

from .bench_params import Reply, answer_param, valid_link_timeout, valid_watchdog
from .cplant import make_plant
from .devices import (
    Amplifier,
    ChargeAmplifier,
    CurrentMonitor,
    DeviceConfig,
    DisplacementSensor,
)
from .disturbance import make_disturbance
from .presets import load_plant

__all__ = ["CLOCKS", "LINK_TIMEOUT_S", "EmulatedBench"]

CLOCKS = ("lockstep", "realtime")
#: Lockstep dead-peer timeout (wall clock): twice the host's 5 s lockstep read timeout.
LINK_TIMEOUT_S = 10.0

#: CAN node that sends each reply (the bench emulates the amplifier and the DAQ).
_SENDER = {"Measurement": "daq", "Heartbeat": "amplifier", "ParamValue": "amplifier",
           "Fault": "amplifier"}


class EmulatedBench:
    """Amplifier + sensors + plant behind the protocol (see the module docstring).

    Parameters
    ----------
    experiment : piezoctl_core.experiment.Experiment
        Plant preset, rate, x0, substeps and disturbance are taken from it.
    devices : DeviceConfig, optional
        Device non-idealities; default :meth:`DeviceConfig.ideal`.
    clock : {"lockstep", "realtime"}
        See the module docstring.
    watchdog_ms : float
        Watchdog time, 1..1000 ms (default 20, the protocol's): wall clock in realtime,
        bench time in lockstep.
    seq_bits : int, keyword-only
        Width of the seq the transport delivers: 16 on serial (default), 8 on CAN.
    max_catchup : int, keyword-only
        Realtime: at most this many periods per ``tick``/``handle`` call; a bench more
        than 1 s behind the wall clock skips ahead (``counters["skipped_periods"]``).
    plant_engine : {"c", "python"}, keyword-only
        The plant in C (default, ≈ 1 µs per period) or the Python reference (≈ 25 µs).
    link_timeout_s : float, keyword-only
        Lockstep: wall-clock time without a valid command after which the peer is taken
        for dead (``Fault LINK_LOST``, 0 V); 0.05..3600 s, default 2.
    """

    def __init__(self, experiment: Any, devices: DeviceConfig | None = None,
                 clock: str = "lockstep", watchdog_ms: float = 20.0, *,
                 seq_bits: int = 16, max_catchup: int = 256,
                 plant_engine: str = "c", link_timeout_s: float = LINK_TIMEOUT_S) -> None:
        self._args = (experiment, devices, clock, watchdog_ms)
        self._kwargs = {"seq_bits": seq_bits, "max_catchup": max_catchup,
                        "plant_engine": plant_engine, "link_timeout_s": link_timeout_s}
        if clock not in CLOCKS:
            raise ValueError(f"clock: must be one of {', '.join(CLOCKS)}, got {clock!r}")
        if not valid_watchdog(watchdog_ms):
            raise ValueError(f"watchdog_ms: must be a number in 1..1000, got {watchdog_ms!r}")
        if not valid_link_timeout(link_timeout_s):
            raise ValueError("link_timeout_s: must be a number in 0.05..3600, got "
                             f"{link_timeout_s!r}")
        if seq_bits not in (8, 16):
            raise ValueError(f"seq_bits: must be 8 or 16, got {seq_bits!r}")
        self._proto = load_protocol()
        p = self._proto
        self._status_bit = {b.name: b.value for b in p.status_bits}
        self._err = {e.name: e.code for e in p.errors}
        self.clock = clock
        self.experiment = experiment
        self._devices = devices if devices is not None else DeviceConfig.ideal()
        self.rate_hz = float(experiment.rate_hz)
        self.Ts = 1.0 / self.rate_hz
        params, hyst = load_plant(experiment.plant)
        self.plant = make_plant(params, hyst, self.Ts, experiment.substeps, plant_engine)
        self.plant.reset(experiment.x0)
        self._phi_l = params.phi_l
        self.disturbance = make_disturbance(experiment.disturbance, self.Ts)
        d = self._devices
        self.amplifier = Amplifier(d, self.Ts)
        self.charge_amp = ChargeAmplifier(d, d._rng(0))
        self.sensor = DisplacementSensor(d, d._rng(1))
        self.current_monitor = CurrentMonitor(d, d._rng(2))
        self.seq_bits = seq_bits
        self.max_catchup = int(max_catchup)
        self.watchdog_ms = float(watchdog_ms)
        self.link_timeout_s = float(link_timeout_s)
        self._k = 0
        self._applied = 0.0           # amplifier output over the last period
        # lockstep: the commands in flight of [emulator] command_delay (slot k % delay)
        self._cmd_queue = [0.0] * int(getattr(experiment, "command_delay", 0))
        self._voltage_cmd = 0.0       # realtime: last commanded voltage
        self._t0: float | None = None  # realtime: wall time of sample 0
        self._last_cmd_seq: int | None = None
        self._armed = False
        self._last_cmd_t = 0.0        # wall clock of the last valid command
        self._last_cmd_k = 0          # sample index of the last valid command
        self._tripped = False
        self._version_mismatch = False
        self._link_err = False
        self._sensor_was_ok = True
        self._hb_seq = 0
        self._fault_seq = 0
        self._counters: dict[str, int] = dict.fromkeys(
            ("messages", "commands", "stale", "nonfinite", "measurements", "heartbeats",
             "version_mismatch", "param_requests", "param_errors", "other_target",
             "unexpected", "faults_rx", "faults_tx", "watchdog_trips", "watchdog_recoveries",
             "sensor_range", "link_errors", "skipped_periods", "link_lost"), 0)
        self._sample = self._measure()

    def reset(self) -> None:
        """Back to the state of a new bench (sample 0, devices and parameters as built,
        watchdog disarmed); the counters keep counting. A server calls it when a new
        client session starts."""
        counters = self._counters
        self.__init__(*self._args, **self._kwargs)  # type: ignore[misc]
        self._counters = counters

    # ------------------------------------------------------------------ properties
    @property
    def k(self) -> int:
        """Current sample index."""
        return self._k

    @property
    def t(self) -> float:
        """Bench time of the current sample, ``k * Ts`` (s)."""
        return self._k * self.Ts

    @property
    def true_state(self) -> Any:
        """Copy of the plant state ``[q, dq, Q, dQ]`` (numpy array)."""
        return self.plant.x

    @property
    def counters(self) -> dict[str, int]:
        """Copy of the counters."""
        return dict(self._counters)

    @property
    def devices(self) -> DeviceConfig:
        """The device configuration."""
        return self._devices

    @property
    def tripped(self) -> bool:
        """True while the watchdog holds the amplifier at 0 V."""
        return self._tripped

    @property
    def status(self) -> int:
        """The device status word now (without consuming the LINK_ERR report)."""
        return self._status(consume=False)

    @staticmethod
    def sender(msg_name: str) -> str:
        """The node name a reply is sent from on CAN (Measurement: daq; else amplifier)."""
        return _SENDER.get(msg_name, "amplifier")

    def time_to_next_period(self, now: float) -> float | None:
        """Realtime, once started: seconds until the next period boundary; else None."""
        if self.clock != "realtime" or self._t0 is None:
            return None
        return max(0.0, self._t0 + (self._k + 1) * self.Ts - now)

    def link_error(self) -> None:
        """Report bad frames / TX overflow: ``PZ_STATUS_LINK_ERR`` in the next Measurement."""
        self._link_err = True
        self._counters["link_errors"] += 1

    def measurement(self) -> dict[str, Any]:
        """Fields of the Measurement of the current sample (LINK_ERR not consumed)."""
        f = dict(self._sample[0])
        f["status"] = self._status(consume=False)
        return f

    # ------------------------------------------------------------------ internals
    def _status(self, consume: bool = True) -> int:
        b = self._status_bit
        s = 0
        if self._tripped:
            s |= b["STATUS_WATCHDOG"]
        if not self._sample[1]:
            s |= b["STATUS_SENSOR_RANGE"]
        if self._link_err:
            s |= b["STATUS_LINK_ERR"]
            if consume:
                self._link_err = False
        return s

    def _measure(self, x: tuple[float, float, float, float] | None = None
                 ) -> tuple[dict[str, float], bool]:
        """The sample of the plant state ``x`` (default: read it from the plant)."""
        q, _v, Q, I = self.plant.x.tolist() if x is None else x
        tip, ok = self.sensor.read(self._phi_l * q)
        return ({"tip_displacement": tip,
                 "charge": self.charge_amp.read(Q, self._k * self.Ts),
                 "current": self.current_monitor.read(I),
                 "amp_voltage": self._applied}, ok)

    def _measurement_reply(self) -> Reply:
        f = dict(self._sample[0])
        f["status"] = self._status()
        self._counters["measurements"] += 1
        return ("Measurement", f, self._k & ((1 << self.seq_bits) - 1))

    def _fault(self, code: str, detail: int = 0) -> Reply:
        self._fault_seq = (self._fault_seq + 1) & 0xFFFF
        self._counters["faults_tx"] += 1
        return ("Fault", {"code": self._err[code], "status": self._status(consume=False),
                          "detail": int(detail) & 0xFFFFFFFF}, self._fault_seq)

    def _advance(self, command: float) -> list[Reply]:
        """One period with ``command`` through the amplifier; the new sample's replies."""
        out: list[Reply] = self._check_watchdog_bench_time() if self.clock == "lockstep" \
            else []
        if self._cmd_queue and self.clock == "lockstep":
            i = self._k % len(self._cmd_queue)
            command, self._cmd_queue[i] = self._cmd_queue[i], command
        if self._tripped or self._version_mismatch:
            v = self.amplifier.force_zero()
        else:
            v = self.amplifier.apply(command)
        f_m = self.disturbance.value(self._k * self.Ts)
        x = self.plant.step(v, f_m)
        self._applied = v
        self._k += 1
        self._sample = self._measure(x)
        ok = self._sample[1]
        if not ok:
            self._counters["sensor_range"] += 1
            if self._sensor_was_ok:
                out.append(self._fault("SENSOR_RANGE"))
        self._sensor_was_ok = ok
        out.append(self._measurement_reply())
        return out

    def _trip(self, code: str, ms: float) -> list[Reply]:
        self._tripped = True
        self.amplifier.force_zero()
        self._counters["watchdog_trips" if code == "WATCHDOG" else "link_lost"] += 1
        return [self._fault(code, round(ms))]

    def _check_watchdog(self, now: float) -> list[Reply]:
        """Wall-clock checks: the watchdog in realtime, the dead-peer check in lockstep."""
        if not self._armed or self._tripped:
            return []
        ms = (now - self._last_cmd_t) * 1000.0
        if self.clock == "realtime":
            return self._trip("WATCHDOG", ms) if ms >= self.watchdog_ms else []
        return self._trip("LINK_LOST", ms) if ms >= self.link_timeout_s * 1000.0 else []

    def _check_watchdog_bench_time(self) -> list[Reply]:
        """Lockstep: the watchdog in bench time, at the start of a period."""
        if not self._armed or self._tripped:
            return []
        ms = (self._k - self._last_cmd_k) * self.Ts * 1000.0
        return self._trip("WATCHDOG", ms) if ms >= self.watchdog_ms * (1.0 - 1e-12) else []

    def _run_realtime(self, now: float) -> list[Reply]:
        if self.clock != "realtime" or self._t0 is None:
            return []
        target = math.floor((now - self._t0) / self.Ts + 1e-9)
        behind = target - self._k
        if behind * self.Ts > 1.0:  # hopelessly late: skip ahead, keep the time base
            skip = behind - self.max_catchup
            self._t0 += skip * self.Ts
            self._counters["skipped_periods"] += skip
            behind = self.max_catchup
        out: list[Reply] = []
        for _ in range(max(0, min(behind, self.max_catchup))):
            # the watchdog is checked at each period start, so a trip inside a catch-up
            # burst zeroes exactly the periods after it
            out += self._check_watchdog(self._t0 + self._k * self.Ts)
            out += self._advance(self._voltage_cmd)
        return out

    def _seq_newer(self, seq: int) -> bool:
        if self._last_cmd_seq is None:
            return True
        mod = 1 << self.seq_bits
        d = (seq - self._last_cmd_seq) % mod
        return 0 < d < mod // 2

    # ------------------------------------------------------------------ API
    def tick(self, now: float) -> list[Reply]:
        """Realtime: advance to the wall clock ``now`` and check the watchdog; lockstep:
        the dead-peer check (call it when no input from the peer is waiting)."""
        out = self._run_realtime(now)
        return self._check_watchdog(now) + out

    def handle(self, msg_name: str, fields: dict[str, Any], seq: int,
               now: float) -> list[Reply]:
        """One decoded message from the host -> the replies. Never raises on bad input.

        Parameters
        ----------
        msg_name : str
            Message name (``"VoltageCommand"``, ``"Heartbeat"``, ``"ParamSet"``, ...).
        fields : dict
            Its decoded fields (SI units).
        seq : int
            Its sequence number.
        now : float
            Wall time [s] since the session started (the real-time clock's and the
            watchdog's time base).
        """
        self._counters["messages"] += 1
        if self.clock == "realtime" and self._t0 is None and \
                msg_name not in ("ParamGet", "ParamSet"):
            self._t0 = now  # a host's parameter check at connect does not start the stream
        out = self._run_realtime(now)
        if self.clock == "realtime":
            # lockstep: a message arriving proves the peer alive; the dead-peer check is
            # tick()'s alone (a server ticks when no input is waiting, so a bench process
            # that was itself starved does not take its queued input for silence)
            out = self._check_watchdog(now) + out
        try:
            if msg_name == "VoltageCommand":
                out += self._on_command(float(fields["voltage"]), int(seq), now)
            elif msg_name == "Heartbeat":
                out += self._on_heartbeat(fields, now)
            elif msg_name in ("ParamGet", "ParamSet"):
                out += self._on_param(msg_name, fields, int(seq))
            elif msg_name == "Fault":
                self._counters["faults_rx"] += 1
            else:
                self._counters["unexpected"] += 1
                mid = self._proto.message(msg_name).id if _known(self._proto, msg_name) else 0
                out.append(self._fault("UNKNOWN_MSG", mid))
        except (KeyError, TypeError, ValueError, OverflowError):
            self._counters["unexpected"] += 1
            out.append(self._fault("BAD_PARAM", _msg_id(self._proto, msg_name)))
        return out

    # ------------------------------------------------------------------ handlers
    def _on_command(self, voltage: float, seq: int, now: float) -> list[Reply]:
        mod = 1 << self.seq_bits
        if self.clock == "lockstep":
            fresh = seq % mod == self._k % mod
        else:
            fresh = self._seq_newer(seq % mod)
        if not fresh:
            self._counters["stale"] += 1
            expected = self._k if self.clock == "lockstep" else (self._last_cmd_seq or 0) + 1
            return [self._fault("STALE_SEQ", ((expected & 0xFFFF) << 16) | (seq & 0xFFFF))]
        self._counters["commands"] += 1
        out: list[Reply] = []
        if math.isfinite(voltage):
            self._armed = True
            self._last_cmd_t = now
            self._last_cmd_k = self._k
            if self._tripped:
                self._tripped = False
                self._counters["watchdog_recoveries"] += 1
        else:
            self._counters["nonfinite"] += 1
            self.amplifier.nonfinite_commands += 1
            voltage = 0.0
            out.append(self._fault("BAD_PARAM", self._proto.message("VoltageCommand").id))
        self._last_cmd_seq = seq % mod
        if self.clock == "lockstep":
            out += self._advance(voltage)
        else:
            self._voltage_cmd = voltage
        return out

    def _on_heartbeat(self, fields: dict[str, Any], now: float) -> list[Reply]:
        self._counters["heartbeats"] += 1
        version = int(fields["protocol_version"])
        if version != self._proto.version:
            self._counters["version_mismatch"] += 1
            self._version_mismatch = True
            self.amplifier.force_zero()
            return [self._fault("VERSION_MISMATCH", version)]
        self._version_mismatch = False
        if self._tripped:
            state = 3
        elif self._armed:
            state = 2
        else:
            state = 1
        self._hb_seq = (self._hb_seq + 1) & 0xFFFF
        # lockstep: the bench's uptime is its own time (nothing there reads the wall clock)
        up = self._k * self.Ts if self.clock == "lockstep" else max(now, 0.0)
        out: list[Reply] = [("Heartbeat", {"uptime": int(up * 1000.0) & 0xFFFFFFFF,
                                           "protocol_version": self._proto.version,
                                           "state": state}, self._hb_seq)]
        if self.clock == "lockstep":
            out.append(self._measurement_reply())
        return out

    def _on_param(self, msg_name: str, fields: dict[str, Any], seq: int) -> list[Reply]:
        return answer_param(self, self._proto, self._counters, msg_name, fields, seq)

    def __repr__(self) -> str:
        return (f"EmulatedBench(plant={self.experiment.plant!r}, rate_hz={self.rate_hz!r}, "
                f"clock={self.clock!r}, k={self._k}, watchdog_ms={self.watchdog_ms!r})")


def _known(proto: Any, name: str) -> bool:
    try:
        proto.message(name)
    except KeyError:
        return False
    return True


def _msg_id(proto: Any, name: str) -> int:
    return proto.message(name).id if _known(proto, name) else 0
