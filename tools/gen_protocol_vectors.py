#!/usr/bin/env python3
# ruff: noqa: E501, UP031  (C / DBC template lines are kept whole for readability)
"""tests/protocol/vectors.json (tools/gen_protocol.py --vectors): the test vectors shared by
the Python and the C codec, written from the Python codec."""

from __future__ import annotations

import json
import struct
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "core_py" / "src"))

from gen_protocol_c import C_TYPES, snake  # noqa: E402,F401
from piezoctl_core.protocol import (  # noqa: E402
    Message,
    Protocol,
)
from piezoctl_core.protocol.framing import (  # noqa: E402
    FrameDecoder,
    cobs_encode,
    crc16,
    encode_frame,
)


# ------------------------------------------------------------------------------------ vectors
def _f32(x: float) -> float:
    return struct.unpack("<f", struct.pack("<f", x))[0]


def sample_values(m: Message, kind: str) -> dict[str, int | float]:
    """Deterministic field values: 'zero', 'typical' (inside the CAN range), 'extreme'."""
    out: dict[str, int | float] = {}
    for i, f in enumerate(m.fields):
        sign = -1 if i % 2 else 1
        if f.is_float:
            if kind == "zero":
                v = 0.0
            elif f.can is not None and not f.can.is_float:
                frac = 0.3141592 if kind == "typical" else 1.5
                v = sign * frac * f.can.phys_max
            else:
                v = sign * (12.375 + i) if kind == "typical" else sign * 3.0e38
            out[f.name] = _f32(v)
        else:
            lo, hi = f.limits  # type: ignore[misc]
            if f.can is not None:
                hi = min(hi, f.can.raw_max)
            out[f.name] = {"zero": 0, "typical": (hi // 3) | 1, "extreme": hi}[kind]
    return out


def words(m: Message, values: dict[str, int | float]) -> list[str]:
    w = []
    for f in m.fields:
        v = values[f.name]
        if f.is_float:
            w.append(f"{struct.unpack('<I', struct.pack('<f', v))[0]:08x}")
        else:
            w.append(f"{int(v) & ((1 << (8 * f.size)) - 1):08x}")
    return w


def corrupted_streams(p: Protocol) -> list[dict]:
    vc = p.message("VoltageCommand")
    ms = p.message("Measurement")
    good1 = encode_frame(vc.id, 1, vc.encode({"voltage": 1.5}))
    good2 = encode_frame(ms.id, 2, ms.encode(sample_values(ms, "typical")))
    good3 = encode_frame(vc.id, 3, vc.encode({"voltage": -2.0}))

    def raw_frame(msg_id: int, seq: int, payload: bytes, len_field: int | None = None,
                  crc_xor: int = 0) -> bytes:
        n = len(payload) if len_field is None else len_field
        body = bytes([msg_id, seq & 0xFF, seq >> 8, n]) + payload
        c = crc16(body) ^ crc_xor
        return cobs_encode(body + bytes([c & 0xFF, c >> 8])) + b"\x00"

    cases = {
        "good": good1 + good2 + good3,
        "idle_delimiters": b"\x00\x00" + good1 + b"\x00\x00\x00" + good3,
        "bad_crc": raw_frame(vc.id, 4, vc.encode({"voltage": 3.0}), crc_xor=0x0001) + good3,
        "truncated": good2[:-4] + b"\x00" + good1,
        "garbage": bytes([0x13, 0x37, 0xFF, 0x05, 0x01, 0x02]) + b"\x00" + good1,
        "too_short": bytes([0x03, 0x01, 0x02]) + b"\x00" + good1,
        "len_mismatch": raw_frame(vc.id, 5, vc.encode({"voltage": 0.25}), len_field=5) + good1,
        "wrong_payload_size": raw_frame(vc.id, 6, b"\x01\x02\x03") + good1,
        "unknown_msg": raw_frame(0x7F, 7, b"\x00\x01") + good1,
        "zero_in_middle": good2[:9] + b"\x00" + good2[9:] + good3,
        "overlong": bytes([0x41] * 200) + b"\x00" + good1,
        "leading_noise_no_delimiter": bytes([0x55, 0xAA]) + good1 + good3,
        "everything": (b"\xAA" + good1 + raw_frame(vc.id, 4, b"\0\0\0\0", crc_xor=0x8000)
                       + bytes([0x42] * 300) + b"\x00" + good2[:5] + b"\x00" + good2
                       + raw_frame(0x55, 1, b"") + raw_frame(vc.id, 9, b"\x01") + good3),
    }
    out = []
    for name, stream in cases.items():
        d = FrameDecoder(p)
        frames = d.feed(stream)
        out.append({
            "name": name,
            "stream_hex": stream.hex(),
            "frames": [{"msg_id": f.msg_id, "seq": f.seq, "payload_hex": f.payload.hex()}
                       for f in frames],
            "counters": {k: getattr(d.counters, k) for k in
                         ("frames_ok", "bad_crc", "bad_length", "overlong", "garbage",
                          "unknown_msg")},
        })
    return out


def gen_vectors(p: Protocol) -> str:
    from piezoctl_core.protocol.can_codec import CanCodec

    codec = CanCodec(ROOT / "config" / "can" / "piezoctl.dbc", p)
    msgs = []
    seq = 0x0100
    for m in p.messages:
        for kind in ("zero", "typical", "extreme"):
            vals = sample_values(m, kind)
            payload = m.encode(vals)
            seq = (seq * 7 + 0x1234) & 0xFFFF
            entry = {"message": m.name, "msg_id": m.id, "kind": kind, "seq": seq,
                     "fields": vals, "words": words(m, vals), "payload_hex": payload.hex(),
                     "frame_hex": encode_frame(m.id, seq, payload).hex()}
            if m.can_frames:
                node = m.senders[0]
                frames = codec.encode(m.name, vals, seq, node)
                entry["can"] = {"node": p.nodes[node], "frames": [
                    {"arbitration_id": f.arbitration_id, "data_hex": f.data.hex()} for f in frames]}
            msgs.append(entry)
    crc_cases = [b"123456789", b"", b"\x00", b"\xff" * 8, bytes(range(64))]
    cobs_cases = [b"", b"\x00", b"\x00\x00", b"\x11\x22\x00\x33", b"\x11\x00\x00\x00",
                  bytes(range(1, 255)), bytes(range(0, 256))]
    doc = {
        "_comment": "GENERATED by tools/gen_protocol.py --vectors from the Python codec; "
                    "checked by tests/protocol/test_codec.py and test_c_codec.py.",
        "protocol_version": p.version,
        "crc16": [{"data_hex": c.hex(), "crc": crc16(c)} for c in crc_cases],
        "cobs": [{"data_hex": c.hex(), "encoded_hex": cobs_encode(c).hex()} for c in cobs_cases],
        "messages": msgs,
        "streams": corrupted_streams(p),
    }
    return json.dumps(doc, indent=1, sort_keys=False) + "\n"

