"""Mutational fuzz loop over the Python protocol decoders and the emulator's input path.

Targets (one per input, chosen by the generator):
  * framing: a byte stream into ``FrameDecoder.feed_byte``; every frame it returns goes
    through ``decode_message`` and, when known, back through ``encode_frame`` to the same
    bytes' frame;
  * ``decode_frame`` on one buffer, ``decode_message`` on arbitrary ``Frame`` objects;
  * CAN: ``CanCodec.decode`` and ``CanAssembler.feed`` on arbitrary ids and data;
  * the emulator: every decoded message into ``EmulatedBench.handle`` (lockstep), whose
    replies must be encodable and whose commanded voltage never exceeds 80 V.
Inputs are random bytes, valid frames from tests/protocol/vectors.json, and mutations of
both (bit flips, byte inserts/deletes, splices, hostile float fields: NaN, inf, 1e300).
A defect is any exception other than the documented ``ProtocolError``, or a broken
invariant. Deterministic for a given seed.

Usage: python tests/fuzz/fuzz_py.py [--runs N] [--seed S]
"""

from __future__ import annotations

import argparse
import json
import math
import random
import struct
import sys
import traceback
from pathlib import Path

from piezoctl_core.protocol import (
    Frame,
    FrameDecoder,
    ProtocolError,
    decode_frame,
    decode_message,
    encode_frame,
    load_protocol,
)

ROOT = Path(__file__).resolve().parents[2]
HOSTILE_F32 = [struct.pack("<f", v) for v in (math.nan, math.inf, -math.inf, 3.4e38, -0.0,
                                               1e-45, 81.0, -80.5)]


class Fuzzer:
    """The targets, the corpus and the counters."""

    def __init__(self, seed: int) -> None:
        self.rng = random.Random(seed)
        self.proto = load_protocol()
        vec = json.loads((ROOT / "tests" / "protocol" / "vectors.json").read_text())
        self.frames = [bytes.fromhex(v["frame_hex"]) for v in vec["messages"]]
        self.can = [(f["arbitration_id"], bytes.fromhex(f["data_hex"]))
                    for v in vec["messages"] for f in v.get("can", {}).get("frames", [])]
        self.inputs = 0
        self.defects: list[str] = []
        self._codec = None
        self._bench = None

    # ------------------------------------------------------------------ generation
    def _mutate(self, b: bytes) -> bytes:
        r = self.rng
        a = bytearray(b)
        for _ in range(r.randint(0, 4)):
            op = r.randrange(6)
            if op == 0 and a:
                i = r.randrange(len(a))
                a[i] ^= 1 << r.randrange(8)
            elif op == 1:
                a.insert(r.randint(0, len(a)), r.randrange(256))
            elif op == 2 and a:
                del a[r.randrange(len(a))]
            elif op == 3:
                a += r.choice(self.frames)
            elif op == 4 and len(a) > 4:
                i = r.randrange(len(a) - 4)
                a[i:i + 4] = r.choice(HOSTILE_F32)
            else:
                a += bytes(r.randrange(256) for _ in range(r.randint(1, 8)))
        return bytes(a)

    def _payload_frame(self) -> bytes:
        """A valid frame of a known message with hostile f32 fields (CRC correct)."""
        r = self.rng
        m = r.choice(self.proto.messages)
        payload = bytearray(r.randbytes(m.payload_size))
        for i in range(0, max(0, m.payload_size - 3), 4):
            if r.random() < 0.5:
                payload[i:i + 4] = r.choice(HOSTILE_F32)
        return encode_frame(m.id, r.randrange(65536), bytes(payload))

    def _stream(self) -> bytes:
        r = self.rng
        k = r.randrange(4)
        if k == 0:
            return r.randbytes(r.randint(0, 96))
        if k == 1:
            return self._payload_frame()
        return self._mutate(b"".join(r.choice(self.frames) for _ in range(r.randint(1, 3))))

    # ------------------------------------------------------------------ targets
    def _framing(self, data: bytes) -> None:
        d = FrameDecoder(self.proto)
        for b in data:
            f = d.feed_byte(b)
            if f is None:
                continue
            m, fields = decode_message(f, self.proto)
            again = encode_frame(f.msg_id, f.seq, f.payload)
            g = decode_frame(again[:-1], self.proto) if again.endswith(b"\0") else None
            if g is None or (g.msg_id, g.seq, bytes(g.payload)) != (f.msg_id, f.seq,
                                                                     bytes(f.payload)):
                raise AssertionError(f"re-encoded frame differs: {f} -> {g}")
            self._emulator(m.name, fields, f.seq)

    def _frame_objects(self) -> None:
        r = self.rng
        f = Frame(r.randrange(256), r.randrange(65536), r.randbytes(r.randint(0, 70)))
        try:
            decode_message(f, self.proto)
        except ProtocolError:
            pass

    def _can(self) -> None:
        from piezoctl_core.protocol import CanAssembler, CanCodec

        if self._codec is None:
            self._codec = CanCodec()
        r = self.rng
        if self.can and r.random() < 0.7:
            aid, data = r.choice(self.can)
            data = self._mutate(data)[:8]
            if r.random() < 0.3:
                aid ^= 1 << r.randrange(11)
        else:
            aid, data = r.randrange(2048), r.randbytes(r.randint(0, 8))
        try:
            dec = self._codec.decode(aid, data)
            for v in dec.fields.values():
                if isinstance(v, float) and not isinstance(v, bool):
                    pass  # NaN/inf may arrive; the receivers check them
        except ProtocolError:
            pass
        asm = CanAssembler(self._codec)
        try:
            asm.feed(aid, data)
        except ProtocolError:
            pass

    def _emulator(self, name: str, fields: dict, seq: int) -> None:
        if self._bench is None:
            from piezoctl_core.experiment import Experiment
            from piezoctl_emulator.bench import EmulatedBench

            self._bench = EmulatedBench(Experiment.load("paper_step_disturbance"))
        if name == "VoltageCommand" and self.rng.random() < 0.7:
            seq = self._bench.k  # lockstep takes the command of the current sample only
        replies = self._bench.handle(name, fields, seq, 0.0)
        for rep in replies:
            name_r, fields_r = rep[0], rep[1]
            m = self.proto.message(name_r)
            m.encode(fields_r)  # every reply is encodable
        v = self._bench._applied  # the amplifier output over the last period
        if not abs(v) <= 80.0:
            raise AssertionError(f"emulated amplifier at {v} V")

    # ------------------------------------------------------------------ loop
    def one(self) -> None:
        r = self.rng
        k = r.randrange(10)
        try:
            if k < 6:
                self._framing(self._stream())
            elif k < 7:
                data = self._mutate(r.choice(self.frames))
                try:
                    decode_frame(data[:-1] if data.endswith(b"\0") else data, self.proto)
                except ProtocolError:
                    pass
            elif k < 8:
                self._frame_objects()
            else:
                self._can()
        except ProtocolError:
            pass
        except Exception:  # noqa: BLE001 - every other exception is a defect
            if len(self.defects) < 20:
                self.defects.append(traceback.format_exc(limit=4))
            else:
                self.defects.append("(more)")
        self.inputs += 1


def run(runs: int, seed: int = 1) -> Fuzzer:
    """Run ``runs`` inputs; the fuzzer with its counters."""
    fz = Fuzzer(seed)
    for _ in range(runs):
        fz.one()
    return fz


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=100_000)
    ap.add_argument("--seed", type=int, default=1)
    a = ap.parse_args()
    fz = run(a.runs, a.seed)
    print(f"python fuzz: {fz.inputs} inputs, {len(fz.defects)} defects")
    for d in fz.defects[:5]:
        print(d)
    return 1 if fz.defects else 0


if __name__ == "__main__":
    sys.exit(main())
