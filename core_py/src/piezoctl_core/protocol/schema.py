"""The protocol definition as objects: messages, fields, CAN signals and frames, status
bits, error codes, parameter ids (:class:`Protocol`). Built by
:func:`piezoctl_core.protocol.parser.load_protocol` from
``config/protocol/piezoctl_protocol.toml``; the codec is :mod:`.codec`.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

from .codec import FIELD_TYPES, FRAME_OVERHEAD, MessageCodec, SignalCodec

__all__ = ["CanFrameLayout", "CanSignal", "ErrorCode", "Field", "Message", "Param", "Protocol",
           "StatusBit"]


@dataclass(frozen=True)
class CanSignal(SignalCodec):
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
class Message(MessageCodec):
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

    @cached_property
    def field_names(self) -> tuple[str, ...]:
        """Field names in wire order."""
        return tuple(f.name for f in self.fields)

    def field(self, name: str) -> Field:
        """The field called ``name``."""
        for f in self.fields:
            if f.name == name:
                return f
        raise KeyError(f"{self.name} has no field {name!r}")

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
        by_name, by_id = self._index
        m = by_name.get(key) if isinstance(key, str) else \
            by_id.get(key) if isinstance(key, int) else None
        if m is None:
            raise KeyError(f"no message {key!r} in protocol v{self.version}")
        return m

    @cached_property
    def _index(self) -> tuple[dict[str, Message], dict[int, Message]]:
        """Messages by name and by id (the first of each, as a scan of ``messages``)."""
        by_name: dict[str, Message] = {}
        by_id: dict[int, Message] = {}
        for m in self.messages:
            by_name.setdefault(m.name, m)
            by_id.setdefault(m.id, m)
        return by_name, by_id

    def has_message_id(self, msg_id: int) -> bool:
        """True if ``msg_id`` is a message of this protocol."""
        return any(m.id == msg_id for m in self.messages)

    def payload_size(self, msg_id: int) -> int | None:
        """Payload size of message ``msg_id``, None if unknown."""
        m = self._index[1].get(msg_id) if isinstance(msg_id, int) else None
        if m is None and not isinstance(msg_id, int):
            m = next((m for m in self.messages if m.id == msg_id), None)
        return None if m is None else m.payload_size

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
