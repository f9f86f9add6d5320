"""Python serial codec vs the shared vectors; round trips; corrupted streams."""

from __future__ import annotations

import json
import math
import struct
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from piezoctl_core.protocol import (
    FrameDecoder,
    ProtocolError,
    cobs_decode,
    cobs_encode,
    crc16,
    decode_frame,
    encode_frame,
    encode_message,
    link_capacity,
    load_protocol,
)

VECTORS = json.loads((Path(__file__).with_name("vectors.json")).read_text())
P = load_protocol()


def test_crc_check_value_and_vectors():
    assert crc16(b"123456789") == 0x29B1  # the catalogue check value of CRC-16/CCITT-FALSE
    for v in VECTORS["crc16"]:
        assert crc16(bytes.fromhex(v["data_hex"])) == v["crc"]


def test_cobs_known_and_vectors():
    # Examples from Cheshire & Baker / Wikipedia.
    assert cobs_encode(b"\x00") == b"\x01\x01"
    assert cobs_encode(b"\x11\x22\x00\x33") == b"\x03\x11\x22\x02\x33"
    assert cobs_encode(b"\x11\x00\x00\x00") == b"\x02\x11\x01\x01\x01"
    assert cobs_encode(bytes(range(1, 255)))[:1] == b"\xff"
    for v in VECTORS["cobs"]:
        data = bytes.fromhex(v["data_hex"])
        assert cobs_encode(data).hex() == v["encoded_hex"]
        assert cobs_decode(bytes.fromhex(v["encoded_hex"])) == data


def test_frame_layout_by_hand():
    # VoltageCommand 1.5 V, seq 0x0102: 02 | 02 01 | 04 | 00 00 c0 3f | crc LE
    body = bytes([0x02, 0x02, 0x01, 0x04]) + struct.pack("<f", 1.5)
    c = crc16(body)
    raw = body + bytes([c & 0xFF, c >> 8])
    wire = encode_message("VoltageCommand", {"voltage": 1.5}, 0x0102)
    assert wire == cobs_encode(raw) + b"\x00"
    assert b"\x00" not in wire[:-1]


@pytest.mark.parametrize("v", VECTORS["messages"], ids=lambda v: f"{v['message']}-{v['kind']}")
def test_message_vectors(v):
    m = P.message(v["message"])
    assert m.id == v["msg_id"]
    payload = m.encode(v["fields"])
    assert payload.hex() == v["payload_hex"]
    assert encode_frame(m.id, v["seq"], payload).hex() == v["frame_hex"]
    f = decode_frame(bytes.fromhex(v["frame_hex"]))
    assert (f.msg_id, f.seq, f.payload.hex()) == (m.id, v["seq"], v["payload_hex"])
    assert m.decode(payload) == v["fields"]


def _field_strategy(f):
    if f.is_float:
        return st.floats(width=32, allow_nan=False)
    lo, hi = f.limits
    return st.integers(lo, hi)


@pytest.mark.parametrize("name", [m.name for m in P.messages])
def test_round_trip_hypothesis(name):
    m = P.message(name)

    @settings(max_examples=150, deadline=None)
    @given(st.fixed_dictionaries({f.name: _field_strategy(f) for f in m.fields}),
           st.integers(0, 0xFFFF))
    def check(values, seq):
        wire = encode_message(name, values, seq)
        assert wire.endswith(b"\x00") and b"\x00" not in wire[:-1]
        assert len(wire) == m.framed_size()
        d = FrameDecoder(P)
        frames = d.feed(wire)
        assert len(frames) == 1 and d.counters.frames_ok == 1 and d.counters.dropped == 0
        assert frames[0].seq == seq and frames[0].msg_id == m.id
        assert m.decode(frames[0].payload) == values

    check()


def test_nan_and_inf_pass_bit_exact_on_serial():
    m = P.message("Measurement")
    vals = {"tip_displacement": math.nan, "charge": math.inf, "current": -math.inf,
            "amp_voltage": 0.0, "status": 0x1000}
    out = m.decode(m.encode(vals))
    assert math.isnan(out["tip_displacement"]) and out["charge"] == math.inf
    assert out["current"] == -math.inf


@pytest.mark.parametrize("bad", [
    {"voltage": "x"}, {"voltage": 1e39}, {}, {"voltage": 1.0, "extra": 2},
])
def test_encode_errors_are_clear(bad):
    with pytest.raises(ProtocolError):
        P.message("VoltageCommand").encode(bad)


def test_integer_out_of_range():
    with pytest.raises(ProtocolError, match="outside u8"):
        P.message("ParamGet").encode({"target": 256, "param": 1})
    with pytest.raises(ProtocolError, match="payload is 3 bytes"):
        P.message("VoltageCommand").decode(b"\x00\x00\x00")


# ---------------------------------------------------------------- corrupted byte streams
GOOD = encode_message("VoltageCommand", {"voltage": 2.5}, 10)
GOOD2 = encode_message("Measurement", {"tip_displacement": 1e-5, "charge": 2e-6,
                                       "current": 1e-3, "amp_voltage": 12.0, "status": 0}, 11)


def _raw(msg_id, seq, payload, len_field=None, crc_xor=0):
    n = len(payload) if len_field is None else len_field
    body = bytes([msg_id, seq & 0xFF, seq >> 8, n]) + payload
    c = crc16(body) ^ crc_xor
    return cobs_encode(body + bytes([c & 0xFF, c >> 8])) + b"\x00"


CASES = {
    # name: (stream, expected counters excluding frames_ok, frames_ok)
    "bad_crc": (_raw(2, 1, struct.pack("<f", 1.0), crc_xor=0x0100) + GOOD, {"bad_crc": 1}, 1),
    "truncated": (GOOD2[:-5] + b"\x00" + GOOD, None, 1),
    "garbage": (bytes([0x13, 0x37, 0xFF, 0x20]) + b"\x00" + GOOD, {"garbage": 1}, 1),
    "too_short": (bytes([0x02, 0x01, 0x03]) + b"\x00" + GOOD, {"garbage": 1}, 1),
    "len_field_wrong": (_raw(2, 1, b"\0\0\0\0", len_field=3) + GOOD, {"bad_length": 1}, 1),
    "payload_size_wrong": (_raw(2, 1, b"\0\0\0") + GOOD, {"bad_length": 1}, 1),
    "unknown_msg": (_raw(0x7E, 1, b"\0") + GOOD, {"unknown_msg": 1}, 1),
    "zero_in_middle": (GOOD2[:8] + b"\x00" + GOOD2[8:] + GOOD, None, 1),
    "overlong": (b"\x07" * 500 + b"\x00" + GOOD, {"overlong": 1}, 1),
    "idle": (b"\x00" * 5 + GOOD + b"\x00" * 3 + GOOD, {}, 2),
}


@pytest.mark.parametrize("name", list(CASES))
def test_corrupted_stream_counted_and_dropped(name):
    stream, expected, ok = CASES[name]
    d = FrameDecoder(P)
    frames = d.feed(stream)  # never raises
    assert d.counters.frames_ok == ok
    assert frames[-1] == decode_frame(GOOD)  # resynchronised on the next delimiter
    c = d.counters
    if expected is None:
        assert c.dropped >= 1
    else:
        got = {k: getattr(c, k) for k in ("bad_crc", "bad_length", "overlong", "garbage",
                                          "unknown_msg") if getattr(c, k)}
        assert got == expected
    assert len(d._buf) == 0


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=400))
def test_random_bytes_never_raise_and_buffer_bounded(noise):
    d = FrameDecoder(P)
    for b in noise:
        d.feed_byte(b)
        assert len(d._buf) <= P.max_encoded_frame
    frames = d.feed(b"\x00" + GOOD)
    assert frames and frames[-1].seq == 10


@pytest.mark.parametrize("v", VECTORS["streams"], ids=lambda v: v["name"])
def test_stream_vectors(v):
    d = FrameDecoder(P)
    frames = d.feed(bytes.fromhex(v["stream_hex"]))
    assert [{"msg_id": f.msg_id, "seq": f.seq, "payload_hex": f.payload.hex()}
            for f in frames] == v["frames"]
    assert {k: getattr(d.counters, k) for k in v["counters"]} == v["counters"]


def test_definition_tables():
    assert P.watchdog_ms == 20
    assert P.error("BAD_CRC") == 1 and P.nodes["host"] == 0
    names = {b.name: b.value for b in P.status_bits}
    assert names["FAULT_INPUT"] == 0x1 and names["STATUS_WATCHDOG"] == 0x1000
    assert P.message("Measurement").payload_size == 18


def test_link_capacity_numbers():
    fits, text = link_capacity("can", 1e6, 10_000)
    assert not fits and "355 bit" in text
    assert link_capacity("can", 1e6, 2_500)[0]
    fits, text = link_capacity("serial", 921_600, 10_000)
    assert not fits and "38 B" in text
    assert link_capacity("serial", 921_600, 2_000)[0]
    # the formula 47 + 8n + floor((34 + 8n - 1) / 4): 8 bytes -> 135 bits
    from piezoctl_core.protocol import can_classic_frame_bits

    assert can_classic_frame_bits(8) == 135 and can_classic_frame_bits(0) == 55
    with pytest.raises(ValueError):
        link_capacity("ethernet", 1e9, 1e4)


def _crc16_bitwise(data: bytes) -> int:
    """Independent bit-by-bit CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF)."""
    crc = 0xFFFF
    for b in data:
        crc ^= b << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
    return crc


def test_crc16_equals_the_bitwise_definition_and_chains():
    import random

    rng = random.Random(7)
    for n in (0, 1, 2, 7, 64, 255, 1000):
        data = bytes(rng.randrange(256) for _ in range(n))
        assert crc16(data) == _crc16_bitwise(data)
        k = n // 3
        assert crc16(data[k:], crc16(data[:k])) == crc16(data)


def _cobs_bytewise(data: bytes) -> bytes:
    """COBS by its definition, one byte at a time (independent of both encoder paths)."""
    out, block = bytearray(), bytearray()
    for b in data:
        if b:
            block.append(b)
        if not b or len(block) == 254:
            out += bytes([len(block) + 1 if b == 0 else 0xFF]) + block
            block.clear()
    return bytes(out + bytes([len(block) + 1]) + block)


@settings(max_examples=400, deadline=None)
@given(st.lists(st.sampled_from([b"\x00", b"\x01", b"\xff", b"\x07" * 60, b"\x00\x00",
                                 b"\x05" * 253, b"\x05" * 254]),
                max_size=8).map(b"".join))
def test_cobs_encode_fast_path_equals_the_bytewise_definition(data):
    """Below 254 bytes cobs_encode splits at zeros; at and above, the byte loop. Both must
    give the definition's bytes (runs of 253 and 254 non-zero bytes; inputs on both sides
    of the 254-byte switch)."""
    assert cobs_encode(data) == _cobs_bytewise(data)
    assert cobs_decode(cobs_encode(data)) == data


@settings(max_examples=300, deadline=None)
@given(st.lists(st.one_of(st.just(GOOD), st.just(GOOD2), st.binary(max_size=40),
                          st.just(b"\x07" * 300)), max_size=8).map(b"".join),
       st.integers(1, 64))
def test_feed_delimited_equals_feeding_byte_by_byte(stream, chunk):
    """The chunked decoder gives, per delimiter, the frame feed_byte gives at that byte,
    with the same counters and the same partial frame left over, however the stream is
    cut into reads."""
    ref, fast = FrameDecoder(P), FrameDecoder(P)
    want = [ref.feed_byte(b) for b in stream]
    want = [f for b, f in zip(stream, want, strict=True) if b == 0]
    got = []
    for i in range(0, len(stream), chunk):
        got += fast.feed_delimited(stream[i:i + chunk])
    assert got == want
    assert fast.counters == ref.counters
    assert (bytes(fast._buf), fast._overflow) == (bytes(ref._buf), ref._overflow)
