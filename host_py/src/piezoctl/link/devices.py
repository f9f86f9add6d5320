"""The bench's instruments as objects over a transport: the HV amplifier, the charge
amplifier and the displacement sensor (and the amplifier's current monitor).

The amplifier is commanded (VoltageCommand) and configured through the protocol's
parameter service (ParamGet / ParamSet → ParamValue); the sensors are read from the
DAQ's Measurement frames. Whether the far end is a real bench, the emulator process or
the in-process bench is the transport's business.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

from piezoctl_core.protocol import load_protocol

from piezoctl.errors import PiezoctlError
from piezoctl.link.transport import LinkError, Measurement, Transport


class DeviceError(PiezoctlError, RuntimeError):
    """A device refused a request (the protocol's result code is in the message)."""


class _ParamClient:
    """Request/response on the parameter service of one node."""

    def __init__(self, transport: Transport, node: str, timeout: float = 1.0) -> None:
        self.transport, self.timeout = transport, timeout
        proto = load_protocol()
        self.node_id = proto.node_id(node)
        self._ids = {p.name: p.id for p in proto.params}
        self._results = {e.code: e.name for e in proto.errors}
        self._seq = 0

    def _request(self, msg: str, name: str, value: float | None = None) -> float:
        if name not in self._ids:
            raise ValueError(f"unknown parameter {name!r} (known: {', '.join(self._ids)})")
        self._seq = (self._seq + 1) & 0xFFFF
        fields: dict[str, Any] = {"target": self.node_id, "param": self._ids[name]}
        if value is not None:
            fields["value"] = float(value)
        self.transport.replies.clear()
        self.transport.send(msg, fields, self._seq)
        deadline = time.monotonic() + self.timeout
        while time.monotonic() < deadline:
            for rname, _seq, f in list(self.transport.replies):
                if rname == "ParamValue" and int(f["param"]) == self._ids[name]:
                    result = int(f["result"])
                    if result != 0:
                        raise DeviceError(f"{msg} {name}={value!r} refused by node {self.node_id}: "
                                          f"{self._results.get(result, result)}")
                    return float(f["value"])
            self.transport.read_measurement(0.01)  # pumps the receive path
        raise LinkError(f"no ParamValue for {name} within {self.timeout} s on {self.transport.name}")

    def get(self, name: str) -> float:
        return self._request("ParamGet", name)

    def set(self, name: str, value: float) -> float:
        return self._request("ParamSet", name, value)


class _NodeParam:
    """An attribute that is a parameter of the device's node: reading it is a ParamGet,
    assigning it a ParamSet (through the owner's ``params`` client)."""

    def __init__(self, name: str, doc: str) -> None:
        self.name = name
        self.__doc__ = doc

    def __get__(self, obj: Any, owner: type | None = None) -> Any:
        return self if obj is None else obj.params.get(self.name)

    def __set__(self, obj: Any, value: float) -> None:
        obj.params.set(self.name, value)


class HvAmplifier:
    """The HV amplifier: output voltage (±80 V rails), its watchdog and voltage limit."""

    def __init__(self, transport: Transport) -> None:
        self.transport = transport
        self.params = _ParamClient(transport, "amplifier")

    def command(self, seq: int, voltage: float) -> None:
        """Output ``voltage`` [V] for sample ``seq`` (feeds the watchdog).

        Parameters
        ----------
        seq : int
            Sample the command is for.
        voltage : float
            Commanded output [V].
        """
        self.transport.write_command(seq, voltage)

    watchdog_ms = _NodeParam(
        "WATCHDOG_MS", "The amplifier's watchdog time [ms] (0 V when no command arrives in time).")
    voltage_limit = _NodeParam(
        "VOLTAGE_LIMIT", "The amplifier's output limit [V]; above 80 V it refuses (DeviceError).")

    @staticmethod
    def monitor(m: Measurement) -> float:
        """The output voltage the amplifier reports it applied [V]."""
        return m.amp_voltage

    @staticmethod
    def current(m: Measurement) -> float:
        """The output-current monitor [A] (= dQ/dt of the patch)."""
        return m.current


@dataclass
class ChargeAmplifier:
    """The charge amplifier: patch charge Q [C], with an optional host-side calibration."""

    gain: float = 1.0
    offset_C: float = 0.0

    def charge(self, m: Measurement) -> float:
        """The measured patch charge Q [C] of a measurement."""
        return (m.charge - self.offset_C) / self.gain


@dataclass
class DisplacementSensor:
    """The tip displacement sensor [m] and its plausible range."""

    range_m: float = 1e-3

    def tip(self, m: Measurement) -> float:
        """The measured tip displacement [m] of a measurement."""
        if not abs(m.tip) <= self.range_m:  # also catches NaN
            raise DeviceError(f"displacement {m.tip!r} m outside ±{self.range_m} m")
        return m.tip


class Bench:
    """The three instruments on one transport."""

    def __init__(self, transport: Transport) -> None:
        self.transport = transport
        self.amplifier = HvAmplifier(transport)
        self.charge_amp = ChargeAmplifier()
        self.sensor = DisplacementSensor()
