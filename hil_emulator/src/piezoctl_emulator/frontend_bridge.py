"""The analog front end of the firmware's servo, emulated: the bridge to QEMU's UART1.

On QEMU ``mps2-an386`` the firmware's sampling hardware is this module
(``controller_c/firmware/board/frontend_mps2.c``, docs/firmware.md "Front end in QEMU").
The bridge is the sample clock: it sends one ``FrontendSample`` per period ``k`` (seq =
``k mod 2^16``) with the ADC codes of the plant's outputs, waits for the firmware's
``FrontendCommand`` with the same seq (the DAC code), applies it through the DAC and the
amplifier model over ``[t_k, t_k+1)`` and advances the plant. Sample completion on the
target is the arrival of a sample frame, so a run depends on nothing but the message
stream: the same experiment twice gives bit-identical logs, whatever the machine's load.

Signal chain per sample, all deterministic (seeded noise)::

    plant x -> displacement sensor / charge amplifier / current monitor (DeviceConfig:
    noise, gain error, drift) -> ADC (FrontEndConfig: LSB, mid-scale 0, rails) -> codes
    DAC code -> volts (code - mid) * dac_lsb -> Amplifier (DeviceConfig) -> plant

:class:`ServoWorld` is that chain without I/O (the host's in-process reference simulation
uses it too); :class:`FrontendBridge` puts it on the wire. Faults for the safety tests are
injected with :class:`Injection` (an invalid conversion = NaN channel, a rail code = out
of range, ticks without conversion = a silent front end).

Run as ``python -m piezoctl_emulator.frontend_bridge EXPERIMENT --connect HOST:PORT``.
"""

from __future__ import annotations

import argparse
import json
import math
import socket
import sys
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from piezoctl_core.errors import PiezoctlError
from piezoctl_core.protocol import FrameDecoder, decode_message, encode_message, load_protocol

from .devices import Amplifier, ChargeAmplifier, CurrentMonitor, DeviceConfig, DisplacementSensor
from .disturbance import make_disturbance
from .plant import Plant
from .presets import load_plant

__all__ = ["BridgeError", "FrontEndConfig", "FrontendBridge", "Injection", "ServoWorld",
           "adc_code"]


class BridgeError(PiezoctlError, RuntimeError):
    """The target did not answer a sample in time, or the link broke."""


@dataclass(frozen=True)
class FrontEndConfig:
    """ADC / DAC of the front end; the same numbers as ``board/frontend.h`` (a test
    checks them against the firmware's FE_* parameters). ``bits`` is the build's
    ``FE_BITS`` (16 on mps2-an386, 12 on the STM32F407); LSB = full scale / mid-scale."""

    bits: int = 16
    tip_fs: float = 25.6e-6       # m, +- full scale
    charge_fs: float = 10.24e-6   # C
    current_fs: float = 102.4e-6  # A
    dac_bits: int = 12
    dac_lsb: float = 0.0390625    # V per DAC code (80 V / 2048)

    @property
    def mid(self) -> int:
        """Mid-scale ADC code (0 in SI)."""
        return 1 << (self.bits - 1)

    @property
    def max_code(self) -> int:
        """Largest ADC code."""
        return (1 << self.bits) - 1

    def _lsb(self, fs: float) -> float:
        return float(np.float32(fs)) / self.mid  # float32(fs) / 2^(bits-1): exact, as in C

    @property
    def tip_lsb(self) -> float:
        """m per code."""
        return self._lsb(self.tip_fs)

    @property
    def charge_lsb(self) -> float:
        """C per code."""
        return self._lsb(self.charge_fs)

    @property
    def current_lsb(self) -> float:
        """A per code."""
        return self._lsb(self.current_fs)

    @property
    def dac_mid(self) -> int:
        """DAC code of 0 V."""
        return 1 << (self.dac_bits - 1)

    @property
    def dac_max(self) -> int:
        """Largest DAC code."""
        return (1 << self.dac_bits) - 1


def adc_code(value: float, lsb: float, cfg: FrontEndConfig) -> int:
    """The ADC code of ``value``: ``round(value / lsb) + mid`` clipped to the rails
    (0 and ``max_code``); a non-finite input gives the rail of its sign (0 for NaN).

    Parameters
    ----------
    value : float
        The analog value, in the channel's SI unit.
    lsb : float
        One code step, in the same unit.
    cfg : FrontEndConfig
        The front end (its ``max_code``).
    """
    if not math.isfinite(value):
        return cfg.max_code if value > 0 else 0
    c = round(value / lsb) + cfg.mid
    return min(max(c, 0), cfg.max_code)


@dataclass
class Injection:
    """Faults the bridge injects (for the safety tests); sample indices are the bridge's k.

    ``invalid``: ``{k: channel}`` flags channel 0 tip, 1 charge or 2 current of sample k
    as an invalid conversion (flags bit 1 + channel: NaN on the target). ``rail``: ``{k: channel}`` sends the
    top rail code (out of range). ``missing``: ``(k_first, count)`` ticks without a
    completed conversion (the front end falls silent).
    """

    invalid: dict[int, int] = field(default_factory=dict)
    rail: dict[int, int] = field(default_factory=dict)
    missing: tuple[int, int] | None = None

    def apply(self, k: int, codes: list[int], max_code: int) -> tuple[int, list[int]]:
        """``(flags, codes)`` of sample ``k`` after the injected faults.

        Parameters
        ----------
        k : int
            Sample index.
        codes : list of int
            The ADC codes of the sample's channels.
        max_code : int
            The ADC's full-scale code.
        """
        codes = list(codes)
        flags = 1
        if k in self.invalid:
            flags |= 2 << self.invalid[k]
        if k in self.rail:
            codes[self.rail[k]] = max_code
        if self.missing is not None and self.missing[0] <= k < self.missing[0] + self.missing[1]:
            flags &= ~1
        return flags, codes


class ServoWorld:
    """Plant + disturbance + analog devices + ADC/DAC: everything outside the target.

    Parameters
    ----------
    experiment : piezoctl.experiment.Experiment
        Plant preset, rate, x0, substeps and disturbance.
    devices : DeviceConfig, optional
        Sensor / amplifier non-idealities (default ideal; the ADC still quantises).
    frontend : FrontEndConfig, optional
        ADC / DAC (default: the firmware's).
    """

    def __init__(self, experiment: Any, devices: DeviceConfig | None = None,
                 frontend: FrontEndConfig | None = None) -> None:
        self.exp = experiment
        self.fe = frontend or FrontEndConfig()
        d = devices if devices is not None else DeviceConfig.ideal()
        self.devices = d
        self.Ts = 1.0 / float(experiment.rate_hz)
        params, hyst = load_plant(experiment.plant)
        self.phi_l = params.phi_l
        self.plant = Plant(params, hyst, self.Ts, experiment.substeps)
        self.plant.reset(experiment.x0)
        self.disturbance = make_disturbance(experiment.disturbance, self.Ts)
        self.amplifier = Amplifier(d, self.Ts)
        self.charge_amp = ChargeAmplifier(d, d._rng(0))
        self.sensor = DisplacementSensor(d, d._rng(1))
        self.current_monitor = CurrentMonitor(d, d._rng(2))
        self.k = 0
        self.applied = 0.0

    def codes(self) -> list[int]:
        """ADC codes (tip, charge, current) of the current sample ``k`` (draws its noise)."""
        q, _v, Q, current = self.plant.x.tolist()
        tip, _ok = self.sensor.read(self.phi_l * q)
        fe = self.fe
        return [adc_code(tip, fe.tip_lsb, fe),
                adc_code(self.charge_amp.read(Q, self.k * self.Ts), fe.charge_lsb, fe),
                adc_code(self.current_monitor.read(current), fe.current_lsb, fe)]

    def dac_volts(self, code: int) -> float:
        """The amplifier input for a DAC code, in output volts."""
        code = min(max(int(code), 0), self.fe.dac_max)
        return (code - self.fe.dac_mid) * self.fe.dac_lsb

    def advance(self, dac: int) -> tuple[float, float]:
        """Apply DAC code ``dac`` over ``[t_k, t_k+1)``; returns ``(volts applied, F_m)``."""
        v = self.amplifier.apply(self.dac_volts(dac))
        f_m = self.disturbance.value(self.k * self.Ts)
        self.plant.step(v, f_m)
        self.applied = v
        self.k += 1
        return v, f_m

    def true_tip(self) -> float:
        """phi_l * q of the current sample (m)."""
        return self.phi_l * float(self.plant.x[0])


class FrontendBridge:
    """:class:`ServoWorld` on the firmware's front-end UART (a TCP socket of QEMU).

    Parameters
    ----------
    world : ServoWorld
        The plant side.
    sock : socket.socket
        Connected to QEMU's UART1 chardev.
    timeout : float
        Seconds to wait for the command of one sample (wall clock: only a liveness bound,
        it never changes what is computed); a late answer is a :class:`BridgeError`.
    injection : Injection, optional
        Faults to inject.
    """

    def __init__(self, world: ServoWorld, sock: socket.socket, timeout: float = 5.0,
                 injection: Injection | None = None) -> None:
        self.world = world
        self.sock = sock
        self.timeout = float(timeout)
        self.inj = injection or Injection()
        self.proto = load_protocol()
        self.dec = FrameDecoder(self.proto)
        self.pending: list[tuple[str, dict[str, Any], int]] = []
        self.trace: list[tuple[int, int, int, float, float, float]] = []  # k, dac, status, v, F_m, y

    def _messages(self, deadline: float):
        while not self.pending:
            left = deadline - time.monotonic()
            if left <= 0:
                raise BridgeError("front-end bridge: timeout waiting for the firmware")
            self.sock.settimeout(min(left, 1.0))
            try:
                data = self.sock.recv(4096)
            except TimeoutError:
                continue
            if not data:
                raise BridgeError("front-end bridge: QEMU closed the front-end UART")
            for fr in self.dec.feed(data):
                msg, fields = decode_message(fr, self.proto)
                self.pending.append((msg.name, fields, fr.seq))
        return self.pending.pop(0)

    def wait_start(self, timeout: float) -> int:
        """Block until the firmware starts the sample clock; returns its rate [Hz]."""
        deadline = time.monotonic() + timeout
        while True:
            name, fields, _seq = self._messages(deadline)
            if name == "FrontendControl" and fields["command"] == 1:
                return int(fields["rate_hz"])

    def run(self, max_samples: int) -> str:
        """Sample until the firmware stops the clock or ``max_samples``; returns why.

        Raises
        ------
        BridgeError
            The firmware did not answer sample ``k`` within ``timeout`` (a missed sample).
        """
        w = self.world
        for _ in range(max_samples):
            k = w.k
            flags, codes = self.inj.apply(k, w.codes(), w.fe.max_code)
            y = w.true_tip()
            self.sock.sendall(encode_message(
                "FrontendSample", {"flags": flags, "tip": codes[0], "charge": codes[1],
                                   "current": codes[2]}, k & 0xFFFF, self.proto))
            deadline = time.monotonic() + self.timeout
            while True:
                try:
                    name, fields, seq = self._messages(deadline)
                except BridgeError as exc:
                    raise BridgeError(f"front-end bridge: the firmware missed sample {k}: "
                                      f"{exc}") from exc
                if name == "FrontendControl" and fields["command"] == 0:
                    return f"stopped by the firmware at sample {k}"
                if name == "FrontendCommand":
                    if seq != (k & 0xFFFF):
                        raise BridgeError(f"front-end bridge: command seq {seq} for sample {k}")
                    break
            v, f_m = w.advance(int(fields["dac"]))
            self.trace.append((k, int(fields["dac"]), int(fields["status"]), v, f_m, y))
        return f"{max_samples} samples"


def connect(host: str, port: int, timeout: float = 30.0) -> socket.socket:
    """Connect to QEMU's front-end UART, retrying while QEMU starts.

    Parameters
    ----------
    host : str
        Host of QEMU's front-end UART socket.
    port : int
        Its TCP port.
    timeout : float, optional
        Seconds to keep retrying.
    """
    deadline = time.monotonic() + timeout
    while True:
        try:
            s = socket.create_connection((host, port), timeout=2.0)
            s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            return s
        except OSError as exc:
            if time.monotonic() >= deadline:
                raise BridgeError(f"front-end bridge: cannot connect to {host}:{port}: "
                                  f"{exc}") from exc
            time.sleep(0.05)


def _injection_from_json(text: str | None) -> Injection:
    if not text:
        return Injection()
    d = json.loads(text)
    return Injection(invalid={int(k): int(v) for k, v in d.get("invalid", {}).items()},
                     rail={int(k): int(v) for k, v in d.get("rail", {}).items()},
                     missing=tuple(d["missing"]) if d.get("missing") else None)


def main(argv: list[str] | None = None) -> int:
    """``python -m piezoctl_emulator.frontend_bridge EXP --connect HOST:PORT``."""
    from piezoctl_core.experiment import Experiment

    ap = argparse.ArgumentParser(prog="piezoctl-frontend-bridge",
                                 description="the emulated analog front end of the firmware")
    ap.add_argument("experiment")
    ap.add_argument("--connect", required=True, help="HOST:PORT of QEMU's UART1 (tcp server)")
    ap.add_argument("--max-samples", type=int, default=None,
                    help="stop after this many samples (default: the experiment's + 10 %%)")
    ap.add_argument("--bench", default=None, help="JSON of a [bench] table (DeviceConfig)")
    ap.add_argument("--inject", default=None, help="JSON: {invalid: {k: ch}, rail: {k: ch}, "
                                                   "missing: [k, n]}")
    ap.add_argument("--trace", default=None, help="write the bridge trace (k, dac, status, "
                                                  "volts, F_m, true tip) as CSV")
    ap.add_argument("--timeout", type=float, default=5.0)
    ap.add_argument("--adc-bits", type=int, default=16, help="the firmware's FE_BITS")
    ap.add_argument("--dac-bits", type=int, default=12,
                    help="the firmware's FE_DAC_BITS (12; the DAQ image: 16), +-80 V full "
                    "scale: LSB 80 V / 2^(bits-1)")
    ap.add_argument("--serve", action="store_true",
                    help="after the firmware stops the clock, wait for its next start (each "
                    "run from the experiment's x0 and the same seeded noise) until QEMU "
                    "closes the UART: the front end of `make qemu-servo`")
    a = ap.parse_args(argv)
    try:
        exp = Experiment.load(a.experiment)
        devices = DeviceConfig.from_dict(json.loads(a.bench)) if a.bench else None
        host, _, port = a.connect.rpartition(":")
        if not 8 <= a.dac_bits <= 16:
            raise ValueError(f"--dac-bits: {a.dac_bits} is not in 8..16 (the FrontendCommand "
                             "code is 16 bits)")
        fe_cfg = FrontEndConfig(bits=a.adc_bits, dac_bits=a.dac_bits,
                                dac_lsb=80.0 / (1 << (a.dac_bits - 1)))
        world = ServoWorld(exp, devices, fe_cfg)
        sock = connect(host or "127.0.0.1", int(port))
        br = FrontendBridge(world, sock, a.timeout, _injection_from_json(a.inject))
        print("PIEZOCTL-FRONTEND connected", flush=True)
        while True:
            try:
                rate = br.wait_start(timeout=math.inf if a.serve else 600.0)
            except BridgeError:
                if a.serve:  # QEMU ended: the end of serving
                    break
                raise
            if abs(rate - exp.rate_hz) > 1e-6 * exp.rate_hz:
                raise BridgeError(f"firmware samples at {rate} Hz, experiment at "
                                  f"{exp.rate_hz:g}")
            n = a.max_samples if a.max_samples is not None else 20 * exp.n_steps + 100000
            t0 = time.monotonic()
            why = br.run(n)
            wall = time.monotonic() - t0
            print(f"PIEZOCTL-FRONTEND done {world.k} samples ({why}) in {wall:.1f} s wall, "
                  f"{wall / max(world.k, 1) * 1e6:.0f} us per sample", flush=True)
            if not a.serve:
                break
            world = br.world = ServoWorld(exp, devices, fe_cfg)
        if a.trace:
            with open(a.trace, "w") as f:
                f.write("k,dac,status,volts,F_m,tip_true\n")
                for row in br.trace:
                    f.write(",".join(repr(v) for v in row) + "\n")
    except (BridgeError, ValueError, OSError) as exc:
        print(f"piezoctl-frontend-bridge: error: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
