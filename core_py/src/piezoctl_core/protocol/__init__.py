"""piezoctl wire protocol, driven by ``config/protocol/piezoctl_protocol.toml``.

* :mod:`.schema` — the definition as objects (:class:`Protocol`, :class:`Message`, ...).
* :mod:`.parser` — load / validate the TOML (:func:`load_protocol`).
* :mod:`.codec` — field types, serial payload codec, CAN signal scaling.
* :mod:`.link` — the link budget (:func:`link_capacity`).
* :mod:`.framing` — CRC-16/CCITT-FALSE, COBS, frames, the streaming :class:`FrameDecoder`.
* :mod:`.can_codec` — classic CAN via ``config/can/piezoctl.dbc`` (cantools); imported
  lazily so the serial path does not need cantools.

Spec: docs/protocol.md.
"""

from __future__ import annotations

from typing import Any

from .codec import FIELD_TYPES, ProtocolError
from .framing import (
    DecoderCounters,
    Frame,
    FrameDecoder,
    cobs_decode,
    cobs_encode,
    crc16,
    decode_frame,
    encode_frame,
)
from .link import can_classic_frame_bits, link_capacity
from .parser import default_protocol_path, load_protocol
from .schema import (
    CanFrameLayout,
    CanSignal,
    ErrorCode,
    Field,
    Message,
    Param,
    Protocol,
    StatusBit,
)


def encode_message(message: str | int, values: dict[str, Any], seq: int,
                   protocol: Protocol | None = None) -> bytes:
    """Payload-encode and frame one message: the serial wire bytes incl. the delimiter.

    Parameters
    ----------
    message : str or int
        Message name or id.
    values : dict
        Field name -> value (SI units).
    seq : int
        Sequence number (16 bits).
    protocol : Protocol, optional
        The protocol definition (default: the shipped one).
    """
    proto = protocol or load_protocol()
    m = proto.message(message)
    return encode_frame(m.id, seq, m.encode(values), proto.max_payload)


def decode_message(frame: Frame, protocol: Protocol | None = None) -> tuple[Message, dict]:
    """A validated :class:`Frame` -> ``(message, field values)``.

    Parameters
    ----------
    frame : Frame
        A validated frame (:func:`decode_frame`).
    protocol : Protocol, optional
        The protocol definition (default: the shipped one).
    """
    proto = protocol or load_protocol()
    try:
        m = proto.message(frame.msg_id)
    except KeyError:
        raise ProtocolError(f"unknown message id 0x{frame.msg_id:02x} (UNKNOWN_MSG)") from None
    return m, m.decode(frame.payload)


def __getattr__(name: str) -> Any:
    if name in ("CanCodec", "CanAssembler", "CanDecoded", "CanFrame", "default_dbc_path"):
        from . import can_codec

        return getattr(can_codec, name)
    raise AttributeError(name)


__all__ = [
    "FIELD_TYPES", "CanAssembler", "CanCodec", "CanDecoded", "CanFrame", "CanFrameLayout",
    "CanSignal", "DecoderCounters", "ErrorCode", "Field", "Frame", "FrameDecoder", "Message",
    "Param", "Protocol", "ProtocolError", "StatusBit", "can_classic_frame_bits",
    "cobs_decode", "cobs_encode", "crc16", "decode_frame", "decode_message",
    "default_dbc_path", "default_protocol_path", "encode_frame", "encode_message",
    "link_capacity", "load_protocol",
]
