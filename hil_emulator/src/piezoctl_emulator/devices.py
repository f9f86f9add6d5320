"""Device models of the emulated bench: HV amplifier, charge amplifier, displacement
sensor and the amplifier's output-current monitor, each with its non-idealities.

Everything is configured by one :class:`DeviceConfig` and is deterministic: every noisy
device owns a ``numpy.random.Generator(PCG64)`` seeded from ``DeviceConfig.seed`` (one
independent stream per device, :class:`numpy.random.SeedSequence` children), and draws
exactly one sample per measured period, so the same commands give the same
measurements bit for bit.

Time is discrete: the amplifier model is evaluated once per control period ``Ts`` and its
output is held over the period (zero-order hold, which is what the plant integrates).

Amplifier, per period, from the commanded voltage ``u``::

    target = clip(gain * u, -limit, +limit)        limit = min(voltage_limit, 80 V rails)
    v      = a * v_prev + (1 - a) * target         a = exp(-2 pi f_bw Ts)   (first order)
    v      = v_prev + clip(v - v_prev, -slew*Ts, +slew*Ts)                  (slew rate)
    v      = clip(v, -rail, +rail)                                          (hard rails)

A non-finite ``u`` is treated as 0 V. The watchdog itself (no command for ``watchdog_ms``)
lives in :class:`piezoctl_emulator.bench.EmulatedBench`, which calls
:meth:`Amplifier.force_zero`.

Sensors, per sample: ``reading = quantise(gain * x + offset(t) + noise, resolution)``,
``quantise(v, r) = r * round(v / r)`` (no quantisation for ``r = 0``); the displacement
sensor clips to ``±range`` and reports out-of-range readings.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, fields, replace
from typing import Any

import numpy as np
from piezoctl_core.config import check_keys

__all__ = [
    "RAIL_V",
    "Amplifier",
    "ChargeAmplifier",
    "CurrentMonitor",
    "DeviceConfig",
    "DisplacementSensor",
    "quantise",
]

#: Hard output rails of the HV amplifier (PZ_U_ABS_MAX); no setting can exceed them.
RAIL_V = 80.0

_INF = math.inf


def quantise(value: float, resolution: float) -> float:
    """``resolution * round(value / resolution)`` (half to even); ``value`` if 0.

    Parameters
    ----------
    value : float
        The value to round.
    resolution : float
        The step, in the unit of ``value`` (0: no rounding).
    """
    if resolution <= 0.0 or not math.isfinite(value):
        return value
    return resolution * round(value / resolution)


# field name -> (rule, description). Rules: "pos_inf" > 0 (inf allowed), "pos" > 0 finite,
# "nonneg" >= 0 finite, "finite", "gain_error" > -1 finite, "rail" 0 < x <= 80, "seed".
_RULES: dict[str, tuple[str, str]] = {
    "seed": ("seed", "seed of the device noise generators (integer >= 0)"),
    "amp_gain": ("pos", "amplifier gain (V out per V commanded)"),
    "amp_rail_v": ("rail", "amplifier output rails ±V (never above 80 V)"),
    "amp_slew_v_per_s": ("pos_inf", "amplifier slew-rate limit [V/s] (inf: none)"),
    "amp_bandwidth_hz": ("pos_inf", "amplifier first-order bandwidth [Hz] (inf: none)"),
    "current_noise_a": ("nonneg", "current monitor noise rms [A]"),
    "current_resolution_a": ("nonneg", "current monitor resolution [A] (0: none)"),
    "charge_gain_error": ("gain_error", "charge amplifier relative gain error (0.01 = +1 %)"),
    "charge_offset_c": ("finite", "charge amplifier initial offset [C]"),
    "charge_drift_c_per_s": ("finite", "charge amplifier offset drift [C/s]"),
    "charge_noise_c": ("nonneg", "charge amplifier noise rms [C]"),
    "charge_resolution_c": ("nonneg", "charge amplifier resolution [C] (0: none)"),
    "sensor_noise_m": ("nonneg", "displacement sensor noise rms [m]"),
    "sensor_resolution_m": ("nonneg", "displacement sensor resolution [m] (0: none)"),
    "sensor_range_m": ("pos_inf", "displacement sensor range ±m (inf: unlimited)"),
}

_RULE_TEXT = {
    "pos_inf": "must be a number > 0 (inf allowed)",
    "pos": "must be a finite number > 0",
    "nonneg": "must be a finite number >= 0",
    "finite": "must be a finite number",
    "gain_error": "must be a finite number > -1",
    "rail": f"must be a number in (0, {RAIL_V:g}] V",
    "seed": "must be an integer >= 0",
}


def _check(name: str, value: Any) -> float | int:
    rule = _RULES[name][0]
    msg = f"bench.{name}: {_RULE_TEXT[rule]}, got {value!r}"
    if rule == "seed":
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0:
            raise ValueError(msg)
        return int(value)
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(msg)
    v = float(value)
    if math.isnan(v):
        raise ValueError(msg)
    ok = {
        "pos_inf": v > 0.0,
        "pos": math.isfinite(v) and v > 0.0,
        "nonneg": math.isfinite(v) and v >= 0.0,
        "finite": math.isfinite(v),
        "gain_error": math.isfinite(v) and v > -1.0,
        "rail": 0.0 < v <= RAIL_V,
    }[rule]
    if not ok:
        raise ValueError(msg)
    return v


@dataclass(frozen=True)
class DeviceConfig:
    """All device parameters of the bench (SI units). See the module docstring.

    Use :meth:`ideal` (no noise, no drift, infinite bandwidth and slew rate, unit
    gains; the ±80 V rails remain), :meth:`realistic`, or :meth:`from_dict` for a
    ``[bench]`` TOML table. Every value is validated; errors name the field.
    """

    seed: int = 0
    amp_gain: float = 1.0
    amp_rail_v: float = RAIL_V
    amp_slew_v_per_s: float = _INF
    amp_bandwidth_hz: float = _INF
    current_noise_a: float = 0.0
    current_resolution_a: float = 0.0
    charge_gain_error: float = 0.0
    charge_offset_c: float = 0.0
    charge_drift_c_per_s: float = 0.0
    charge_noise_c: float = 0.0
    charge_resolution_c: float = 0.0
    sensor_noise_m: float = 0.0
    sensor_resolution_m: float = 0.0
    sensor_range_m: float = _INF

    def __post_init__(self) -> None:
        for f in fields(self):
            object.__setattr__(self, f.name, _check(f.name, getattr(self, f.name)))

    @classmethod
    def ideal(cls, seed: int = 0) -> DeviceConfig:
        """Ideal devices: the bench then reproduces the bare plant exactly (±80 V rails)."""
        return cls(seed=seed)

    @classmethod
    def realistic(cls, seed: int = 0) -> DeviceConfig:
        """Plausible laboratory devices.

        Amplifier: 2 kHz bandwidth, 0.2 V/us slew rate, 0.2 % gain error. Charge
        amplifier: 0.5 % gain error, 0.1 nC/s drift, 0.2 nC rms noise, 0.1 nC resolution.
        Displacement sensor: 2 nm rms, 1 nm resolution, ±500 um range. Current monitor:
        2 uA rms, 1 uA resolution.
        """
        return cls(seed=seed, amp_gain=1.002, amp_slew_v_per_s=2e5, amp_bandwidth_hz=2000.0,
                   current_noise_a=2e-6, current_resolution_a=1e-6,
                   charge_gain_error=0.005, charge_offset_c=0.0, charge_drift_c_per_s=1e-10,
                   charge_noise_c=2e-10, charge_resolution_c=1e-10,
                   sensor_noise_m=2e-9, sensor_resolution_m=1e-9, sensor_range_m=5e-4)

    @classmethod
    def from_dict(cls, table: Mapping[str, Any], path: str = "--bench") -> DeviceConfig:
        """Build from a ``[bench]`` table.

        ``preset = "ideal" | "realistic"`` (default ``"ideal"``) gives the base values;
        every other key overrides one field (names as in this class).

        Parameters
        ----------
        table : mapping
        path : str
            The file it was read from, for an unknown key's message.

        Raises
        ------
        ValueError
            Not a table, unknown key, unknown preset or invalid value; the message names
            the field (``bench.<field>``) and, for unknown keys, the allowed ones.
        """
        if not isinstance(table, Mapping):
            raise ValueError(f"bench: must be a table, got {table!r}")  # noqa: TRY004
        data = dict(table)
        preset = data.pop("preset", "ideal")
        if preset not in ("ideal", "realistic"):
            raise ValueError(f"bench.preset: must be 'ideal' or 'realistic', got {preset!r}")
        check_keys(dict(table), path, dict.fromkeys(["preset", *(f.name for f in fields(cls))]),
                   "bench.")
        base = cls.ideal() if preset == "ideal" else cls.realistic()
        return replace(base, **data)

    def as_dict(self) -> dict[str, Any]:
        """The fields as a plain dict (``from_dict(as_dict())`` round-trips)."""
        return asdict(self)

    def _rng(self, index: int) -> np.random.Generator:
        """Independent generator ``index`` of this configuration's seed."""
        child = np.random.SeedSequence(self.seed).spawn(index + 1)[index]
        return np.random.Generator(np.random.PCG64(child))


class _Noise:
    """Gaussian noise source; draws nothing when ``rms == 0`` (ideal devices are free)."""

    __slots__ = ("_rng", "rms")

    def __init__(self, rms: float, rng: np.random.Generator) -> None:
        self.rms = rms
        self._rng = rng

    def __call__(self) -> float:
        return self.rms * float(self._rng.standard_normal()) if self.rms > 0.0 else 0.0


class Amplifier:
    """HV amplifier: gain, voltage limit, ±80 V hard rails, first-order bandwidth and slew
    rate discretised per control period ``Ts``.

    Parameters
    ----------
    cfg : DeviceConfig
        Device parameters.
    Ts : float
        Control period (s).

    Attributes
    ----------
    voltage_limit : float
        Output limit (V), settable (ParamSet VOLTAGE_LIMIT), never above the rails.
    output : float
        The voltage applied over the last period (V).
    nonfinite_commands : int
        Commands that were NaN/inf and were treated as 0 V.
    """

    def __init__(self, cfg: DeviceConfig, Ts: float) -> None:
        self.cfg = cfg
        self.Ts = float(Ts)
        self.rail = min(cfg.amp_rail_v, RAIL_V)
        self.voltage_limit = self.rail
        bw = cfg.amp_bandwidth_hz
        self._a = 0.0 if math.isinf(bw) else math.exp(-2.0 * math.pi * bw * self.Ts)
        sl = cfg.amp_slew_v_per_s
        self._dv_max = _INF if math.isinf(sl) else sl * self.Ts
        self.output = 0.0
        self.nonfinite_commands = 0
        self.saturated = False

    def reset(self) -> None:
        """Output back to 0 V (the limit and the counters are kept)."""
        self.output = 0.0
        self.saturated = False

    def set_voltage_limit(self, limit: float) -> bool:
        """Set the output limit; False (unchanged) unless ``0 <= limit <= rails``."""
        if not (isinstance(limit, (int, float)) and math.isfinite(limit)
                and 0.0 <= limit <= self.rail):
            return False
        self.voltage_limit = float(limit)
        return True

    def force_zero(self) -> float:
        """Output 0 V immediately (watchdog, fault); returns 0.0."""
        self.output = 0.0
        return 0.0

    def apply(self, command: float) -> float:
        """The voltage applied over the next period for the commanded ``command`` (V)."""
        u = float(command)
        if not math.isfinite(u):
            self.nonfinite_commands += 1
            u = 0.0
        lim = self.voltage_limit
        target = self.cfg.amp_gain * u
        self.saturated = abs(target) > lim
        target = min(max(target, -lim), lim)
        prev = self.output
        v = self._a * prev + (1.0 - self._a) * target if self._a else target
        dv = v - prev
        if dv > self._dv_max:
            v = prev + self._dv_max
        elif dv < -self._dv_max:
            v = prev - self._dv_max
        v = min(max(v, -self.rail), self.rail)
        self.output = v
        return v


class ChargeAmplifier:
    """Charge amplifier: gain error, offset with linear drift, noise, resolution.

    Parameters
    ----------
    cfg : DeviceConfig
        The bench's device parameters.
    rng : numpy.random.Generator
        Noise source (seeded by the bench).
    """

    def __init__(self, cfg: DeviceConfig, rng: np.random.Generator) -> None:
        self.cfg = cfg
        self._gain = 1.0 + cfg.charge_gain_error
        self._noise = _Noise(cfg.charge_noise_c, rng)

    def read(self, Q: float, t: float) -> float:
        """Reading for the true charge ``Q`` (C) at bench time ``t`` (s).

        Parameters
        ----------
        Q : float
            True charge [C].
        t : float
            Bench time [s] (the offset drifts with it).
        """
        c = self.cfg
        v = self._gain * Q + c.charge_offset_c + c.charge_drift_c_per_s * t + self._noise()
        return quantise(v, c.charge_resolution_c)


class DisplacementSensor:
    """Tip displacement sensor: noise, resolution, range ``±sensor_range_m``.

    Parameters
    ----------
    cfg : DeviceConfig
        The bench's device parameters.
    rng : numpy.random.Generator
        Noise source (seeded by the bench).
    """

    def __init__(self, cfg: DeviceConfig, rng: np.random.Generator) -> None:
        self.cfg = cfg
        self._noise = _Noise(cfg.sensor_noise_m, rng)
        self.range = cfg.sensor_range_m

    def read(self, y: float) -> tuple[float, bool]:
        """``(reading, in_range)`` for the true tip displacement ``y`` (m).

        Out of range (or non-finite), the reading is clipped to ``±range`` and
        ``in_range`` is False (the bench sets ``PZ_STATUS_SENSOR_RANGE``).
        """
        v = y + self._noise()
        r = self.range
        if not math.isfinite(v):
            return (math.copysign(r, v) if math.isfinite(r) else 0.0), False
        if abs(v) > r:
            return math.copysign(r, v), False
        return quantise(v, self.cfg.sensor_resolution_m), True


class CurrentMonitor:
    """Amplifier output-current monitor: noise and resolution.

    Parameters
    ----------
    cfg : DeviceConfig
        The bench's device parameters.
    rng : numpy.random.Generator
        Noise source (seeded by the bench).
    """

    def __init__(self, cfg: DeviceConfig, rng: np.random.Generator) -> None:
        self.cfg = cfg
        self._noise = _Noise(cfg.current_noise_a, rng)

    def read(self, current: float) -> float:
        """Reading for the true output current (A)."""
        return quantise(current + self._noise(), self.cfg.current_resolution_a)
