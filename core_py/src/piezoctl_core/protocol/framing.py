"""Serial framing: CRC-16/CCITT-FALSE, COBS, frames and a streaming decoder.

Wire format (docs/protocol.md)::

    COBS( msg_id u8 | seq u16 LE | len u8 | payload[len] | crc16 LE ) 0x00

The CRC covers msg_id .. payload. The decoder is the byte-for-byte twin of
``pz_frame_decoder_feed`` in controller_c/src/pz_frame.c: same checks in the same order,
same counters, so tests/protocol compares both on the same corrupted stream.
"""

from __future__ import annotations

import binascii
import struct
from dataclasses import dataclass, field, fields

from .codec import FRAME_OVERHEAD, ProtocolError
from .parser import load_protocol
from .schema import Protocol

__all__ = [
    "DecoderCounters",
    "Frame",
    "FrameDecoder",
    "cobs_decode",
    "cobs_encode",
    "crc16",
    "decode_frame",
    "encode_frame",
]


def crc16(data: bytes, crc: int = 0xFFFF) -> int:
    """CRC-16/CCITT-FALSE: poly 0x1021, init 0xFFFF, no reflection, xorout 0
    (the standard library's table-driven ``binascii.crc_hqx``).

    Parameters
    ----------
    data : bytes
        Input.
    crc : int, optional
        Running CRC (to continue over several chunks).

    Returns
    -------
    int
        The CRC; ``crc16(b"123456789") == 0x29B1``.
    """
    return binascii.crc_hqx(data, crc)


def cobs_encode(data: bytes) -> bytes:
    """Consistent Overhead Byte Stuffing: the result contains no 0x00 (no delimiter added).

    Parameters
    ----------
    data : bytes
        Any bytes.

    Returns
    -------
    bytes
        ``len(data) + len(data) // 254 + 1`` bytes at most.
    """
    if len(data) < 254:
        # no block can reach 254 bytes: each zero-delimited run is one (length + 1, run)
        # block, which is what the byte loop below produces
        return b"".join(_COBS_CODE[len(run)] + run for run in bytes(data).split(b"\x00"))
    return _cobs_encode_loop(data)


_COBS_CODE = [bytes([n + 1]) for n in range(254)]


def _cobs_encode_loop(data: bytes) -> bytes:
    """The byte-by-byte COBS encoder (any length; the reference of :func:`cobs_encode`)."""
    out = bytearray()
    block = bytearray()
    for b in data:
        if b == 0:
            out.append(len(block) + 1)
            out += block
            block.clear()
        else:
            block.append(b)
            if len(block) == 254:
                out.append(0xFF)
                out += block
                block.clear()
    out.append(len(block) + 1)
    out += block
    return bytes(out)


def cobs_decode(data: bytes) -> bytes:
    """Inverse of :func:`cobs_encode` (input without the delimiter).

    Raises
    ------
    ProtocolError
        A 0x00 byte, or a code byte pointing past the end.
    """
    out = bytearray()
    i, n = 0, len(data)
    while i < n:
        code = data[i]
        i += 1
        if code == 0 or i + code - 1 > n:
            raise ProtocolError("invalid COBS")
        block = data[i:i + code - 1]
        if 0 in block:
            raise ProtocolError("invalid COBS")
        out += block
        i += code - 1
        if code != 0xFF and i < n:
            out.append(0)
    return bytes(out)


@dataclass(frozen=True)
class Frame:
    """A decoded serial frame.

    Attributes
    ----------
    msg_id : int
        Message id (u8).
    seq : int
        Sequence number (u16).
    payload : bytes
        The payload.
    """

    msg_id: int
    seq: int
    payload: bytes

    def encode(self) -> bytes:
        """The wire bytes including the trailing 0x00 delimiter."""
        return encode_frame(self.msg_id, self.seq, self.payload)


def encode_frame(msg_id: int, seq: int, payload: bytes, max_payload: int = 253) -> bytes:
    """Frame a payload: COBS(msg_id | seq LE | len | payload | crc16 LE) + 0x00.

    Parameters
    ----------
    msg_id : int
        u8.
    seq : int
        Taken modulo 65536.
    payload : bytes
        At most ``max_payload`` bytes.
    max_payload : int, optional
        Limit (the protocol's ``[framing].max_payload`` for a stream the decoder accepts).

    Returns
    -------
    bytes
        The frame with its delimiter.
    """
    if not 0 <= msg_id <= 0xFF:
        raise ProtocolError(f"msg_id {msg_id} does not fit u8")
    if len(payload) > max_payload:
        raise ProtocolError(f"payload of {len(payload)} B exceeds {max_payload} B")
    raw = _HEADER.pack(msg_id, seq & 0xFFFF, len(payload)) + bytes(payload)
    return cobs_encode(raw + _CRC.pack(binascii.crc_hqx(raw, 0xFFFF))) + b"\x00"


_HEADER = struct.Struct("<BHB")
_CRC = struct.Struct("<H")


@dataclass
class DecoderCounters:
    """Counters of :class:`FrameDecoder` (same names and order as ``pz_frame_counters_t``).

    Attributes
    ----------
    frames_ok : int
        Valid frames returned.
    bad_crc : int
        CRC mismatch.
    bad_length : int
        ``len`` disagrees with the frame, or wrong payload size for the message id.
    overlong : int
        More than the largest encoded frame before a delimiter.
    garbage : int
        Invalid COBS or shorter than header + CRC.
    unknown_msg : int
        Valid frame of an unknown message id.
    """

    frames_ok: int = 0
    bad_crc: int = 0
    bad_length: int = 0
    overlong: int = 0
    garbage: int = 0
    unknown_msg: int = 0

    def as_tuple(self) -> tuple[int, ...]:
        """The counters in declaration order."""
        return tuple(getattr(self, f.name) for f in fields(self))

    @property
    def dropped(self) -> int:
        """All rejected frames (every counter but ``frames_ok``)."""
        return self.bad_crc + self.bad_length + self.overlong + self.garbage + self.unknown_msg


@dataclass
class FrameDecoder:
    """Streaming frame decoder: feed bytes, get validated frames; never raises on input.

    Bytes accumulate until a 0x00 delimiter (at most ``protocol.max_encoded_frame``; beyond
    that the frame is marked overlong and discarded at the next delimiter, so the buffer
    never grows). At a delimiter, in this order: empty -> ignored (idle fill); overlong ->
    ``overlong``; invalid COBS or < 6 bytes -> ``garbage``; CRC -> ``bad_crc``; ``len`` !=
    actual -> ``bad_length``; unknown id -> ``unknown_msg``; size != the message's payload
    size -> ``bad_length``; else ``frames_ok``. Decoding always restarts after a
    delimiter, which is how it resynchronises.

    Parameters
    ----------
    protocol : Protocol, optional
        Default :func:`load_protocol`.
    """

    protocol: Protocol | None = None
    counters: DecoderCounters = field(default_factory=DecoderCounters)
    last_error: str = "OK"

    def __post_init__(self) -> None:
        if self.protocol is None:
            self.protocol = load_protocol()
        self._max = self.protocol.max_encoded_frame
        self._buf = bytearray()
        self._overflow = False

    def reset(self) -> None:
        """Drop a partial frame (counters are kept)."""
        self._buf.clear()
        self._overflow = False

    def feed_byte(self, byte: int) -> Frame | None:
        """Feed one byte; a :class:`Frame` when it completed a valid frame, else None."""
        if byte != 0:
            if len(self._buf) < self._max:
                self._buf.append(byte)
            else:
                self._overflow = True
            return None
        return self._delimiter()

    def _extend(self, run: bytes) -> None:
        room = self._max - len(self._buf)
        if len(run) <= room:
            self._buf += run
        else:
            self._buf += run[:room]
            self._overflow = True

    def _delimiter(self) -> Frame | None:
        buf, overflow = bytes(self._buf), self._overflow
        self.reset()
        if not buf and not overflow:
            return None
        return self._finish(buf, overflow)

    def feed_delimited(self, data: bytes) -> list[Frame | None]:
        """Feed many bytes; one entry per 0x00 delimiter in ``data``, in order: the
        :class:`Frame` it completed, or None (an empty or rejected frame: the counters
        tell which). Byte for byte the same as :meth:`feed_byte` on each byte."""
        runs = bytes(data).split(b"\x00")
        out: list[Frame | None] = []
        for run in runs[:-1]:
            if run:
                self._extend(run)
            out.append(self._delimiter())
        if runs[-1]:
            self._extend(runs[-1])
        return out

    def feed(self, data: bytes) -> list[Frame]:
        """Feed many bytes; the valid frames they completed, in order."""
        return [f for f in self.feed_delimited(data) if f is not None]

    def _drop(self, name: str) -> None:
        setattr(self.counters, name, getattr(self.counters, name) + 1)
        self.last_error = name.upper()

    def _finish(self, buf: bytes, overflow: bool) -> Frame | None:
        assert self.protocol is not None
        if overflow:
            self._drop("overlong")
            return None
        try:
            raw = cobs_decode(buf)
        except ProtocolError:
            self._drop("garbage")
            return None
        if len(raw) < FRAME_OVERHEAD:
            self._drop("garbage")
            return None
        body, crc = raw[:-2], raw[-2] | (raw[-1] << 8)
        if crc16(body) != crc:
            self._drop("bad_crc")
            return None
        msg_id, seq, n = body[0], body[1] | (body[2] << 8), body[3]
        if n != len(body) - 4:
            self._drop("bad_length")
            return None
        expected = self.protocol.payload_size(msg_id)
        if expected is None:
            self._drop("unknown_msg")
            return None
        if expected != n:
            self._drop("bad_length")
            return None
        self.counters.frames_ok += 1
        self.last_error = "OK"
        return Frame(msg_id, seq, bytes(body[4:]))


def decode_frame(wire: bytes, protocol: Protocol | None = None) -> Frame:
    """Decode exactly one frame (with or without its trailing delimiter).

    Parameters
    ----------
    wire : bytes
        One COBS frame.
    protocol : Protocol, optional
        The protocol definition (default: the shipped one).

    Raises
    ------
    ProtocolError
        Naming the decoder's error (``BAD_CRC``, ``GARBAGE``, ...).
    """
    d = FrameDecoder(protocol)
    data = bytes(wire)
    if not data.endswith(b"\x00"):
        data += b"\x00"
    frames = d.feed(data)
    if len(frames) != 1 or d.counters.dropped:
        raise ProtocolError(f"not one valid frame: {d.last_error}")
    return frames[0]
