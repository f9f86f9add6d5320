"""The target over its serial link: :class:`Target` speaks protocol v1 to the firmware's
servo (parameters read back, the wave table, servo commands, the recorder stream) and
:func:`open_target` connects one from ``URL[@BAUD]``."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

from piezoctl_core.protocol import decode_message

from piezoctl.engines.remote import FirmwareStepper, RemoteError
from piezoctl.engines.target_config import _STATUS, CMD_STOP, FLAG_FAULT, FLAG_RAMP, SERVO_STATES, _f32
from piezoctl.engines.target_faults import TargetError

__all__ = ["Target", "open_target"]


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

    def upload_table(self, values: list[float], vmax: int | None = None) -> None:
        """Write the wave table (or the one WAVE_TABLE_SEL selects, of ``vmax`` values) and
        read it back (12 points per frame).

        Parameters
        ----------
        values : list of float
            The points, from index 0.
        vmax : int, optional
            The table's capacity (default the target's ``WAVE_TABLE_MAX``).
        """
        vmax = int(self.get("WAVE_TABLE_MAX")) if vmax is None else vmax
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
