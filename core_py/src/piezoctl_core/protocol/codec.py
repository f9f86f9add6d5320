"""The wire encoding of the protocol: field types, the serial payload codec (little-endian,
no padding) and the CAN signal scaling (round half away from zero, saturate, reject NaN).

:class:`SignalCodec` and :class:`MessageCodec` are the behaviour of
:class:`~piezoctl_core.protocol.schema.CanSignal` and
:class:`~piezoctl_core.protocol.schema.Message`; the schema classes carry the data.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from functools import cached_property
from typing import Any

from ..errors import PiezoctlError

__all__ = ["FIELD_TYPES", "FRAME_OVERHEAD", "MessageCodec", "ProtocolError", "SignalCodec"]


class ProtocolError(PiezoctlError, ValueError):
    """An invalid protocol definition, or a value / payload that cannot be coded."""


FIELD_TYPES: dict[str, tuple[str, int, int | None, int | None]] = {
    "u8": ("B", 1, 0, 0xFF),
    "u16": ("H", 2, 0, 0xFFFF),
    "u32": ("I", 4, 0, 0xFFFFFFFF),
    "i16": ("h", 2, -0x8000, 0x7FFF),
    "i32": ("i", 4, -0x80000000, 0x7FFFFFFF),
    "f32": ("f", 4, None, None),
}

#: bytes a frame adds to its payload before COBS: msg_id u8, seq u16, len u8, crc16.
FRAME_OVERHEAD = 6


def _round_half_away(x: float) -> int:
    """Round to the nearest integer, halves away from zero (what the C side does too)."""
    return int(math.copysign(math.floor(abs(x) + 0.5), x))


class SignalCodec:
    """Physical value <-> raw CAN integer of one signal (``raw * scale + offset``)."""

    def to_raw(self, value: float) -> int | float:
        """Physical value -> raw integer, rounded half away from zero and saturated.

        Parameters
        ----------
        value : float
            Physical value. ``+-inf`` saturates.

        Returns
        -------
        int or float
            The raw value (a float for ``is_float`` signals).

        Raises
        ------
        ProtocolError
            If ``value`` is NaN (a NaN has no meaningful saturated value), or not a number.
        """
        try:
            v = float(value)
        except (TypeError, ValueError) as exc:
            raise ProtocolError(f"CAN signal {self.name!r}: not a number: {value!r}") from exc
        if math.isnan(v):
            raise ProtocolError(f"CAN signal {self.name!r}: NaN cannot be encoded")
        if self.is_float:
            return v
        r = (v - self.offset) / self.scale
        if r >= self.raw_max:
            return self.raw_max
        if r <= self.raw_min:
            return self.raw_min
        return min(max(_round_half_away(r), self.raw_min), self.raw_max)

    def to_physical(self, raw: int | float) -> float:
        """Raw value -> physical value."""
        if self.is_float:
            return float(raw)
        return raw * self.scale + self.offset

    def saturate(self, value: float) -> float:
        """The physical value after a round trip through the signal (quantised, clipped)."""
        return self.to_physical(self.to_raw(value))


class MessageCodec:
    """Field values <-> serial payload of one message."""

    def _check(self, values: Mapping[str, Any]) -> list[int | float]:
        names = self.field_names
        if len(values) != len(names) or any(n not in values for n in names):
            self._check_names(values)
        out: list[int | float] = []
        for name, typ, limits in self._field_spec:
            v = values[name]
            if limits is None:
                try:
                    fv = float(v)
                except (TypeError, ValueError) as exc:
                    raise ProtocolError(f"{self.name}.{name}: not a number: {v!r}") from exc
                if math.isfinite(fv) and abs(fv) > 3.4028234663852886e38:
                    raise ProtocolError(f"{self.name}.{name}: {fv!r} overflows float32")
                out.append(fv)
            else:
                if isinstance(v, bool) or not isinstance(v, int):
                    if isinstance(v, float) and v.is_integer():
                        v = int(v)
                    else:
                        raise ProtocolError(f"{self.name}.{name}: expected an integer, got {v!r}")
                lo, hi = limits
                if not lo <= v <= hi:
                    raise ProtocolError(f"{self.name}.{name}: {v} outside {typ} [{lo}, {hi}]")
                out.append(int(v))
        return out

    @cached_property
    def _field_spec(self) -> tuple[tuple[str, str, tuple[int, int] | None], ...]:
        """``(name, type, limits)`` per field, in wire order (limits None for ``f32``)."""
        return tuple((f.name, f.type, None if f.is_float else f.limits) for f in self.fields)

    def _check_names(self, values: Mapping[str, Any]) -> None:
        missing = [n for n in self.field_names if n not in values]
        extra = [n for n in values if n not in self.field_names]
        if missing or extra:
            raise ProtocolError(
                f"{self.name}: missing fields {missing}, unknown fields {extra}"
                if missing and extra
                else f"{self.name}: missing fields {missing}"
                if missing
                else f"{self.name}: unknown fields {extra}"
            )

    def encode(self, values: Mapping[str, Any]) -> bytes:
        """Field values -> serial payload.

        Parameters
        ----------
        values : mapping
            One value per field. ``f32`` values are rounded to float32 (NaN and inf pass
            through bit-exactly; finite values beyond float32 range are an error);
            integers must be within their type.

        Returns
        -------
        bytes
            ``payload_size`` bytes, little-endian, no padding.

        Raises
        ------
        ProtocolError
            Missing / unknown fields, out-of-range integers, float32 overflow.
        """
        return self._struct.pack(*self._check(values))

    def decode(self, payload: bytes) -> dict[str, int | float]:
        """Serial payload -> field values.

        Parameters
        ----------
        payload : bytes
            Exactly ``payload_size`` bytes.

        Returns
        -------
        dict
            Field name -> int (integer types) or float (``f32``).

        Raises
        ------
        ProtocolError
            Wrong payload length (``BAD_LENGTH``).
        """
        if len(payload) != self.payload_size:
            raise ProtocolError(
                f"{self.name}: payload is {len(payload)} bytes, expected {self.payload_size}"
            )
        return dict(zip(self.field_names, self._struct.unpack(bytes(payload))))
