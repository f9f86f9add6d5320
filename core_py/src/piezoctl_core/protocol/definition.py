"""Load and validate ``config/protocol/piezoctl_protocol.toml``; message payload codecs.

The TOML file is the single definition of the wire protocol. This module turns it into
:class:`Protocol`, :class:`Message`, :class:`Field` and :class:`CanSignal` objects that

* encode / decode the serial payload (fields packed little-endian, no padding),
* scale physical values to CAN raw integers (round half away from zero, saturate to the
  signal range, reject NaN) and back,
* size the link (:func:`link_capacity`).

``tools/gen_protocol.py`` uses the same objects to write the C header, the DBC and the
tables of ``docs/protocol.md``, so the host and the C side cannot disagree.
"""

from __future__ import annotations

import math
import struct
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any

__all__ = [
    "FIELD_TYPES",
    "FRAME_OVERHEAD",
    "CanFrameLayout",
    "CanSignal",
    "ErrorCode",
    "Field",
    "Message",
    "Param",
    "Protocol",
    "ProtocolError",
    "StatusBit",
    "can_classic_frame_bits",
    "default_protocol_path",
    "link_capacity",
    "load_protocol",
]


class ProtocolError(ValueError):
    """An invalid protocol definition, or a value / payload that cannot be coded."""


#: type name -> (struct format, size in bytes, minimum, maximum); None bounds for f32.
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


@dataclass(frozen=True)
class CanSignal:
    """One CAN signal: ``physical = raw * scale + offset``, packed Intel (little-endian).

    Attributes
    ----------
    name : str
        Signal name (the field name; ``seq`` for the sequence counter).
    frame : int
        Index of the CAN frame of the message that carries the signal.
    start : int
        Start bit (DBC Intel numbering: bit 0 is the LSB of byte 0).
    bits : int
        Bit length.
    scale, offset : float
        Linear conversion from raw to physical.
    signed : bool
        Two's complement raw value.
    is_float : bool
        A raw IEEE-754 float32 (``bits == 32``, no scaling, no saturation).
    unit : str
        Physical unit.
    """

    name: str
    frame: int
    start: int
    bits: int
    scale: float = 1.0
    offset: float = 0.0
    signed: bool = False
    is_float: bool = False
    unit: str = ""

    @property
    def raw_min(self) -> int:
        """Smallest raw value."""
        return -(1 << (self.bits - 1)) if self.signed else 0

    @property
    def raw_max(self) -> int:
        """Largest raw value."""
        return (1 << (self.bits - 1)) - 1 if self.signed else (1 << self.bits) - 1

    @property
    def phys_min(self) -> float:
        """Smallest physical value representable (the lower saturation limit)."""
        return self.raw_min * self.scale + self.offset

    @property
    def phys_max(self) -> float:
        """Largest physical value representable (the upper saturation limit)."""
        return self.raw_max * self.scale + self.offset

    @property
    def resolution(self) -> float:
        """Physical value of one LSB (``scale``)."""
        return self.scale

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


@dataclass(frozen=True)
class Field:
    """One message field.

    Attributes
    ----------
    name : str
        Field name (dict key in :meth:`Message.encode` / :meth:`Message.decode`).
    type : str
        One of :data:`FIELD_TYPES`.
    unit : str
        Physical unit.
    doc : str
        Description.
    offset : int
        Byte offset in the serial payload.
    can : CanSignal or None
        The CAN signal, None for serial-only messages.
    """

    name: str
    type: str
    unit: str
    doc: str
    offset: int
    can: CanSignal | None = None

    @property
    def size(self) -> int:
        """Size in bytes on the serial link."""
        return FIELD_TYPES[self.type][1]

    @property
    def is_float(self) -> bool:
        """True for ``f32`` fields."""
        return self.type == "f32"

    @property
    def limits(self) -> tuple[int, int] | None:
        """``(min, max)`` of an integer field, None for ``f32``."""
        _, _, lo, hi = FIELD_TYPES[self.type]
        return None if lo is None or hi is None else (lo, hi)


@dataclass(frozen=True)
class CanFrameLayout:
    """One classic CAN frame of a message.

    Attributes
    ----------
    index : int
        Frame index within the message.
    can_id : int
        7-bit CAN message id (the arbitration id is ``(can_id << 4) | node``).
    dlc : int
        Data length in bytes (``ceil(bits / 8)``).
    signals : tuple of CanSignal
        ``seq`` first, then the fields of this frame in order.
    """

    index: int
    can_id: int
    dlc: int
    signals: tuple[CanSignal, ...]

    @property
    def bits(self) -> int:
        """Used payload bits."""
        return sum(s.bits for s in self.signals)


@dataclass(frozen=True)
class Message:
    """A protocol message and its serial payload codec.

    Attributes
    ----------
    name : str
        Message name (CamelCase).
    id : int
        Message id (u8 on serial; 7-bit CAN message id of the first CAN frame).
    doc : str
        Description.
    senders, receivers : tuple of str
        Node names.
    links : tuple of str
        ``("serial", "can")`` or ``("serial",)``.
    fields : tuple of Field
        Fields in wire order.
    can_frames : tuple of CanFrameLayout
        Empty for serial-only messages.
    """

    name: str
    id: int
    doc: str
    senders: tuple[str, ...]
    receivers: tuple[str, ...]
    links: tuple[str, ...]
    fields: tuple[Field, ...]
    can_frames: tuple[CanFrameLayout, ...] = ()
    _struct: struct.Struct = field(default=struct.Struct("<"), repr=False, compare=False)

    @property
    def payload_size(self) -> int:
        """Serial payload size in bytes."""
        return self._struct.size

    @property
    def field_names(self) -> tuple[str, ...]:
        """Field names in wire order."""
        return tuple(f.name for f in self.fields)

    def field(self, name: str) -> Field:
        """The field called ``name``."""
        for f in self.fields:
            if f.name == name:
                return f
        raise KeyError(f"{self.name} has no field {name!r}")

    def _check(self, values: Mapping[str, Any]) -> list[int | float]:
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
        out: list[int | float] = []
        for f in self.fields:
            v = values[f.name]
            if f.is_float:
                try:
                    fv = float(v)
                except (TypeError, ValueError) as exc:
                    raise ProtocolError(f"{self.name}.{f.name}: not a number: {v!r}") from exc
                if math.isfinite(fv) and abs(fv) > 3.4028234663852886e38:
                    raise ProtocolError(f"{self.name}.{f.name}: {fv!r} overflows float32")
                out.append(fv)
            else:
                if isinstance(v, bool) or not isinstance(v, int):
                    if isinstance(v, float) and v.is_integer():
                        v = int(v)
                    else:
                        raise ProtocolError(f"{self.name}.{f.name}: expected an integer, got {v!r}")
                lo, hi = f.limits  # type: ignore[misc]
                if not lo <= v <= hi:
                    raise ProtocolError(f"{self.name}.{f.name}: {v} outside {f.type} [{lo}, {hi}]")
                out.append(int(v))
        return out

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

    def framed_size(self) -> int:
        """Bytes on the serial wire for one frame: COBS(header+payload+crc) + delimiter."""
        raw = FRAME_OVERHEAD + self.payload_size
        return raw + (raw // 254) + 1 + 1

    def can_signals(self) -> tuple[CanSignal, ...]:
        """All field signals (without ``seq``), in field order."""
        return tuple(f.can for f in self.fields if f.can is not None)


@dataclass(frozen=True)
class StatusBit:
    """A status-word bit (``in_pz_types``: defined by controller_c/include/pz/pz_types.h)."""

    name: str
    value: int
    doc: str
    in_pz_types: bool


@dataclass(frozen=True)
class ErrorCode:
    """A link / protocol error code (u8)."""

    name: str
    code: int
    doc: str


@dataclass(frozen=True)
class Param:
    """A parameter id for ParamGet / ParamSet / ParamValue."""

    name: str
    id: int
    unit: str
    doc: str
    read_only: bool


@dataclass(frozen=True)
class Protocol:
    """The validated protocol definition.

    Attributes
    ----------
    version : int
        Protocol version (announced in Heartbeat).
    nodes : dict
        Node name -> id (4 bits).
    status_bits, errors, params : tuple
        The tables of the TOML file.
    watchdog_ms : int
        Default watchdog time.
    max_payload : int
        Largest payload a frame may carry.
    can_bitrate : int
        Nominal CAN bitrate.
    messages : tuple of Message
        In id order.
    path : Path
        Where it was loaded from.
    """

    version: int
    name: str
    crc: str
    nodes: dict[str, int]
    status_bits: tuple[StatusBit, ...]
    errors: tuple[ErrorCode, ...]
    params: tuple[Param, ...]
    watchdog_ms: int
    max_payload: int
    can_bitrate: int
    can_node_bits: int
    can_seq_bits: int
    messages: tuple[Message, ...]
    path: Path

    def message(self, key: str | int) -> Message:
        """A message by name or by id.

        Raises
        ------
        KeyError
            Unknown name or id.
        """
        for m in self.messages:
            if m.name == key or (isinstance(key, int) and m.id == key):
                return m
        raise KeyError(f"no message {key!r} in protocol v{self.version}")

    def has_message_id(self, msg_id: int) -> bool:
        """True if ``msg_id`` is a message of this protocol."""
        return any(m.id == msg_id for m in self.messages)

    def payload_size(self, msg_id: int) -> int | None:
        """Payload size of message ``msg_id``, None if unknown."""
        for m in self.messages:
            if m.id == msg_id:
                return m.payload_size
        return None

    def error(self, name: str) -> int:
        """Error code value by name (``"BAD_CRC"``)."""
        for e in self.errors:
            if e.name == name:
                return e.code
        raise KeyError(name)

    def node_id(self, name: str) -> int:
        """Node id by name."""
        return self.nodes[name]

    def node_name(self, node_id: int) -> str:
        """Node name by id."""
        for k, v in self.nodes.items():
            if v == node_id:
                return k
        raise KeyError(node_id)

    @property
    def max_raw_frame(self) -> int:
        """Largest frame before COBS (header + max payload + CRC)."""
        return FRAME_OVERHEAD + self.max_payload

    @property
    def max_encoded_frame(self) -> int:
        """Largest COBS-encoded frame without its delimiter."""
        return self.max_raw_frame + self.max_raw_frame // 254 + 1


def default_protocol_path() -> Path:
    """``config/protocol/piezoctl_protocol.toml`` of the repository (``PIEZOCTL_CONFIG``
    overrides the config directory)."""
    from piezoctl_core.config import config_dir

    return config_dir() / "protocol" / "piezoctl_protocol.toml"


def _req(d: Mapping[str, Any], key: str, where: str) -> Any:
    if key not in d:
        raise ProtocolError(f"{where}: missing key {key!r}")
    return d[key]


def _ident(name: Any, where: str) -> str:
    if not isinstance(name, str) or not name.isidentifier():
        raise ProtocolError(f"{where}: {name!r} is not an identifier")
    return name


def _parse(data: Mapping[str, Any], path: Path) -> Protocol:
    where = str(path)
    proto = _req(data, "protocol", where)
    version = int(_req(proto, "version", "[protocol]"))
    if not 0 <= version <= 255:
        raise ProtocolError("[protocol].version must fit u8")
    framing = _req(data, "framing", where)
    crc = str(_req(framing, "crc", "[framing]"))
    if crc != "CRC-16/CCITT-FALSE":
        raise ProtocolError(f"[framing].crc: only CRC-16/CCITT-FALSE is implemented, not {crc}")
    if int(framing.get("delimiter", 0)) != 0:
        raise ProtocolError("[framing].delimiter must be 0x00 (COBS)")
    max_payload = int(_req(framing, "max_payload", "[framing]"))
    if not 1 <= max_payload <= 253:
        raise ProtocolError("[framing].max_payload must be 1..253 (len is u8, one COBS block)")
    watchdog_ms = int(_req(_req(data, "watchdog", where), "default_ms", "[watchdog]"))
    if not 1 <= watchdog_ms <= 1000:
        raise ProtocolError("[watchdog].default_ms must be 1..1000")
    can = _req(data, "can", where)
    node_bits = int(_req(can, "node_bits", "[can]"))
    id_bits = int(_req(can, "can_id_bits", "[can]"))
    seq_bits = int(_req(can, "seq_bits", "[can]"))
    if node_bits + id_bits != 11:
        raise ProtocolError("[can]: node_bits + can_id_bits must be 11 (standard identifier)")
    if not 1 <= seq_bits <= 16:
        raise ProtocolError("[can].seq_bits must be 1..16")

    nodes = {_ident(k, "[nodes]"): int(v) for k, v in _req(data, "nodes", where).items()}
    for k, v in nodes.items():
        if not 0 <= v < (1 << node_bits):
            raise ProtocolError(f"[nodes].{k} = {v} does not fit {node_bits} bits")
    if len(set(nodes.values())) != len(nodes):
        raise ProtocolError("[nodes]: duplicate node ids")

    bits = []
    for i, b in enumerate(_req(data, "status_bits", where)):
        w = f"status_bits[{i}]"
        v = int(_req(b, "value", w))
        if v <= 0 or v & (v - 1) or v > 0xFFFF:
            raise ProtocolError(f"{w}: {v:#x} is not a single bit of a u16")
        bits.append(StatusBit(_ident(_req(b, "name", w), w), v, str(b.get("doc", "")),
                              bool(b.get("in_pz_types", False))))
    _unique([b.name for b in bits], "status_bits names")
    _unique([b.value for b in bits], "status_bits values")

    errors = []
    for i, e in enumerate(_req(data, "errors", where)):
        w = f"errors[{i}]"
        c = int(_req(e, "code", w))
        if not 0 <= c <= 255:
            raise ProtocolError(f"{w}: code must fit u8")
        errors.append(ErrorCode(_ident(_req(e, "name", w), w), c, str(e.get("doc", ""))))
    _unique([e.name for e in errors], "error names")
    _unique([e.code for e in errors], "error codes")
    for need in ("OK", "BAD_CRC", "BAD_LENGTH", "UNKNOWN_MSG", "OVERLONG", "GARBAGE"):
        if need not in {e.name for e in errors}:
            raise ProtocolError(f"errors: {need} is required by the frame decoder")

    params = []
    for i, p in enumerate(data.get("params", [])):
        w = f"params[{i}]"
        pid = int(_req(p, "id", w))
        if not 0 <= pid <= 0xFFFF:
            raise ProtocolError(f"{w}: id must fit u16")
        params.append(Param(_ident(_req(p, "name", w), w), pid, str(p.get("unit", "")),
                            str(p.get("doc", "")), bool(p.get("read_only", False))))
    _unique([p.name for p in params], "param names")
    _unique([p.id for p in params], "param ids")

    messages = []
    can_ids_seen: dict[int, str] = {}
    for i, m in enumerate(_req(data, "messages", where)):
        messages.append(_parse_message(m, i, nodes, id_bits, seq_bits, max_payload, can_ids_seen))
    _unique([m.name for m in messages], "message names")
    _unique([m.id for m in messages], "message ids")
    messages.sort(key=lambda m: m.id)
    return Protocol(
        version=version, name=str(proto.get("name", "piezoctl")), crc=crc, nodes=nodes,
        status_bits=tuple(bits), errors=tuple(errors), params=tuple(params),
        watchdog_ms=watchdog_ms, max_payload=max_payload,
        can_bitrate=int(can.get("bitrate", 1_000_000)), can_node_bits=node_bits,
        can_seq_bits=seq_bits, messages=tuple(messages), path=path,
    )


def _unique(items: list[Any], what: str) -> None:
    seen = set()
    for x in items:
        if x in seen:
            raise ProtocolError(f"duplicate {what}: {x!r}")
        seen.add(x)


def _parse_message(m: Mapping[str, Any], i: int, nodes: dict[str, int], id_bits: int,
                   seq_bits: int, max_payload: int, can_ids_seen: dict[int, str]) -> Message:
    w = f"messages[{i}]"
    name = _ident(_req(m, "name", w), w)
    w = f"message {name}"
    mid = int(_req(m, "id", w))
    if not 0 < mid <= 0xFF:
        raise ProtocolError(f"{w}: id must be 1..255")
    links = tuple(m.get("links", ["serial", "can"]))
    if not set(links) <= {"serial", "can"} or "serial" not in links:
        raise ProtocolError(f"{w}: links must be ['serial'] or ['serial', 'can']")
    senders = tuple(m.get("senders", []))
    receivers = tuple(m.get("receivers", []))
    for n in senders + receivers:
        if n not in nodes or n == "broadcast" and n in senders:
            raise ProtocolError(f"{w}: unknown node {n!r}")
    if not senders:
        raise ProtocolError(f"{w}: no senders")
    has_can = "can" in links
    can_ids = tuple(int(c) for c in m.get("can_ids", [])) if has_can else ()
    if has_can and not can_ids:
        raise ProtocolError(f"{w}: a CAN message needs can_ids")
    if not has_can and "can_ids" in m:
        raise ProtocolError(f"{w}: serial-only message with can_ids")
    for c in can_ids:
        if not 0 < c < (1 << id_bits):
            raise ProtocolError(f"{w}: CAN id {c:#x} does not fit {id_bits} bits (0 reserved)")
        if c in can_ids_seen:
            raise ProtocolError(f"{w}: CAN id {c:#x} already used by {can_ids_seen[c]}")
        can_ids_seen[c] = name
    if has_can and can_ids[0] != mid:
        raise ProtocolError(f"{w}: the first CAN id must equal the message id")

    fields: list[Field] = []
    fmt = "<"
    offset = 0
    next_bit = [seq_bits] * len(can_ids)
    frame_signals: list[list[CanSignal]] = [
        [CanSignal("seq", k, 0, seq_bits)] for k in range(len(can_ids))
    ]
    for j, f in enumerate(_req(m, "fields", w)):
        fw = f"{w}.fields[{j}]"
        fname = _ident(_req(f, "name", fw), fw)
        if fname == "seq":
            raise ProtocolError(f"{fw}: 'seq' is reserved (frame header / CAN seq signal)")
        ftype = str(_req(f, "type", fw))
        if ftype not in FIELD_TYPES:
            raise ProtocolError(f"{fw}: type {ftype!r} not in {sorted(FIELD_TYPES)}")
        unit = str(f.get("unit", ""))
        sig = None
        if has_can:
            c = f.get("can")
            if not isinstance(c, Mapping):
                raise ProtocolError(f"{fw}: a CAN message needs a can = {{...}} signal per field")
            k = int(c.get("frame", 0))
            if not 0 <= k < len(can_ids):
                raise ProtocolError(f"{fw}: can.frame {k} not in can_ids")
            is_float = bool(c.get("float", False))
            if is_float:
                if ftype != "f32":
                    raise ProtocolError(f"{fw}: can.float needs an f32 field")
                nbits, scale, off, signed = 32, 1.0, 0.0, True
            else:
                nbits = int(_req(c, "bits", fw + ".can"))
                scale = float(c.get("scale", 1.0))
                off = float(c.get("offset", 0.0))
                tlim = FIELD_TYPES[ftype][2]
                signed = bool(c.get("signed", tlim is not None and tlim < 0))
                if not 1 <= nbits <= 32:
                    raise ProtocolError(f"{fw}: can.bits must be 1..32")
                if not (scale > 0 and math.isfinite(scale) and math.isfinite(off)):
                    raise ProtocolError(f"{fw}: can.scale must be > 0 and finite")
                if ftype != "f32" and (scale != 1.0 or off != 0.0):
                    raise ProtocolError(f"{fw}: integer fields are unscaled on CAN")
            sig = CanSignal(fname, k, next_bit[k], nbits, scale, off, signed, is_float, unit)
            next_bit[k] += nbits
            if next_bit[k] > 64:
                raise ProtocolError(f"{w}: CAN frame {k} needs {next_bit[k]} bits (> 64)")
            frame_signals[k].append(sig)
        elif "can" in f:
            raise ProtocolError(f"{fw}: serial-only message with a can signal")
        fields.append(Field(fname, ftype, unit, str(f.get("doc", "")), offset, sig))
        fmt += FIELD_TYPES[ftype][0]
        offset += FIELD_TYPES[ftype][1]
    _unique([f.name for f in fields], f"{w} field names")
    if offset > max_payload:
        raise ProtocolError(f"{w}: payload {offset} B exceeds max_payload {max_payload}")
    frames = tuple(
        CanFrameLayout(k, can_ids[k], (next_bit[k] + 7) // 8, tuple(frame_signals[k]))
        for k in range(len(can_ids))
    )
    for fr in frames:
        if len(fr.signals) == 1:
            raise ProtocolError(f"{w}: CAN frame {fr.index} carries no field")
    return Message(name, mid, str(m.get("doc", "")), senders, receivers, links, tuple(fields),
                   frames, struct.Struct(fmt))


@lru_cache(maxsize=8)
def _load_cached(path: Path, mtime_ns: int) -> Protocol:
    with open(path, "rb") as fh:
        try:
            data = tomllib.load(fh)
        except tomllib.TOMLDecodeError as exc:
            raise ProtocolError(f"{path}: {exc}") from exc
    return _parse(data, path)


def load_protocol(path: str | Path | None = None) -> Protocol:
    """Load and validate the protocol definition.

    Parameters
    ----------
    path : str or Path, optional
        The TOML file; default :func:`default_protocol_path`.

    Returns
    -------
    Protocol
        Cached per file and modification time.

    Raises
    ------
    ProtocolError
        An invalid definition (the message names the offending table / key).
    """
    global _DEFAULT
    if path is None:
        # the hot path (every encode/decode): resolve the default file once per process
        if _DEFAULT is None:
            p = default_protocol_path().resolve()
            _DEFAULT = _load_cached(p, p.stat().st_mtime_ns)
        return _DEFAULT
    p = Path(path).resolve()
    return _load_cached(p, p.stat().st_mtime_ns)


_DEFAULT: Protocol | None = None


def can_classic_frame_bits(n_bytes: int) -> int:
    """Worst-case bits of a classic CAN base frame (11-bit id) with bit stuffing.

    ``47 + 8n + floor((34 + 8n - 1) / 4)``: 47 fixed bits (incl. 3 bits interframe space),
    and at most one stuff bit per 4 bits of the 34 + 8n stuffed bits.
    """
    return 47 + 8 * n_bytes + (34 + 8 * n_bytes - 1) // 4


_FD_SIZES = (0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64)


def _canfd_frame_time(n_bytes: int, nominal: float, data: float) -> float:
    """Worst-case duration (s) of a CAN FD base frame with bit-rate switching (estimate)."""
    n = next(s for s in _FD_SIZES if s >= n_bytes)
    # nominal phase: SOF, 11 id, RRS, IDE, FDF, res, BRS = 17 bits (+ stuffing), then
    # CRC delimiter, ACK, ACK delimiter, EOF 7, IFS 3 = 13 bits.
    arb = 17 + (17 - 1) // 4 + 13
    crc = 17 if n <= 16 else 21
    dyn = 1 + 4 + 8 * n  # ESI, DLC, data (dynamically stuffed)
    fixed = 4 + crc  # stuff count + CRC (fixed stuff bit every 4 bits)
    data_bits = dyn + (dyn - 1) // 4 + fixed + (fixed + 3) // 4
    return arb / nominal + data_bits / data


def link_capacity(link: str, bitrate: float, rate_hz: float, *,
                  messages: tuple[str, ...] = ("VoltageCommand", "Measurement"),
                  nominal_bitrate: float = 1e6,
                  protocol: Protocol | None = None) -> tuple[bool, str]:
    """Does one period's traffic (by default one VoltageCommand + one Measurement) fit?

    Parameters
    ----------
    link : {"serial", "can", "canfd"}
        ``serial``: UART 8N1, 10 bit-times per framed byte; command and measurement are
        counted together because in a closed loop the measurement must arrive, and then
        the command leave, within one period. ``can``: classic CAN, worst-case stuffed
        bits per frame (:func:`can_classic_frame_bits`) of every CAN frame of the messages.
        ``canfd``: CAN FD with bit-rate switching, one frame per message holding all its
        signals (an estimate; the DBC describes classic CAN only).
    bitrate : float
        Baud rate (serial), bitrate (classic CAN) or data-phase bitrate (CAN FD), bit/s.
    rate_hz : float
        Control / sample rate.
    messages : tuple of str, optional
        The messages sent once per period.
    nominal_bitrate : float, optional
        CAN FD arbitration-phase bitrate.
    protocol : Protocol, optional
        Default :func:`load_protocol`.

    Returns
    -------
    fits : bool
        True if the traffic needs at most the whole period (no margin is added; keep
        the bus below ~70 % in practice).
    explanation : str
        The numbers: bytes or bits per period, bus load and the maximum rate.
    """
    if bitrate <= 0 or rate_hz <= 0:
        raise ValueError("bitrate and rate_hz must be > 0")
    proto = protocol or load_protocol()
    msgs = [proto.message(n) for n in messages]
    period = 1.0 / rate_hz
    if link == "serial":
        sizes = [m.framed_size() for m in msgs]
        nbytes = sum(sizes)
        t = nbytes * 10 / bitrate
        parts = " + ".join(f"{m.name} {s} B" for m, s in zip(msgs, sizes))
        what = f"serial {bitrate:.0f} baud 8N1: {parts} = {nbytes} B = {nbytes * 10} bit-times"
    elif link == "can":
        frames = [(m.name, fr.dlc) for m in msgs for fr in m.can_frames]
        if any(not m.can_frames for m in msgs):
            raise ValueError("a message of `messages` is serial-only")
        bits = [can_classic_frame_bits(n) for _, n in frames]
        t = sum(bits) / bitrate
        parts = " + ".join(f"{name}[{n} B] {b}" for (name, n), b in zip(frames, bits))
        what = (f"classic CAN {bitrate:.0f} bit/s: {len(frames)} frames/period, worst-case "
                f"stuffed bits {parts} = {sum(bits)} bit")
    elif link == "canfd":
        nb = [(m.name, (proto.can_seq_bits + sum(s.bits for s in m.can_signals()) + 7) // 8)
              for m in msgs]
        t = sum(_canfd_frame_time(n, nominal_bitrate, bitrate) for _, n in nb)
        parts = " + ".join(f"{name}[{n} B]" for name, n in nb)
        what = (f"CAN FD {nominal_bitrate:.0f}/{bitrate:.0f} bit/s: {parts}, "
                f"{t * 1e6:.1f} us worst case")
    else:
        raise ValueError(f"link must be 'serial', 'can' or 'canfd', not {link!r}")
    fits = t <= period
    expl = (f"{what}; needs {t * 1e6:.1f} us of a {period * 1e6:.1f} us period at "
            f"{rate_hz:g} Hz (load {100 * t / period:.0f} %): "
            f"{'fits' if fits else 'does NOT fit'}; max rate {1 / t:.0f} Hz")
    return fits, expl
