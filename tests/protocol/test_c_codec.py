"""The C codec (pz_frame.c + generated pz_protocol.c) against the shared vectors and the
Python decoder: identical bytes, identical counters and return codes on corrupted streams."""

from __future__ import annotations

import json
import os
import random
import shutil
import subprocess
from pathlib import Path

import pytest
from piezoctl_core.protocol import FrameDecoder, encode_message, load_protocol

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent.parent
VECTORS = json.loads((HERE / "vectors.json").read_text())
P = load_protocol()
CC = os.environ.get("CC", "gcc")
FLAGS = ["-std=c11", "-Wall", "-Wextra", "-Werror", "-Wshadow", "-Wconversion",
         "-Wno-sign-conversion", "-O2"]


@pytest.fixture(scope="module")
def driver(tmp_path_factory):
    if shutil.which(CC) is None:
        pytest.skip(f"{CC} not installed")
    out = tmp_path_factory.mktemp("cvec") / "c_vectors"
    cmd = [CC, *FLAGS, "-fsanitize=address,undefined", "-fno-sanitize-recover=all",
           f"-I{ROOT / 'controller_c' / 'include'}", str(HERE / "c_vectors_main.c"),
           str(ROOT / "controller_c" / "src" / "pz_frame.c"),
           str(ROOT / "controller_c" / "src" / "pz_protocol.c"), "-o", str(out)]
    res = subprocess.run(cmd, capture_output=True, text=True)
    if res.returncode != 0 and "sanitize" in res.stderr:
        cmd = [c for c in cmd if "sanitize" not in c]
        res = subprocess.run(cmd, capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    return out


def run(driver, tmp_path, lines: list[str]) -> list[str]:
    f = tmp_path / "cmds.txt"
    f.write_text("\n".join(lines) + "\n")
    res = subprocess.run([str(driver), str(f)], capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    return res.stdout.splitlines()


def test_crc_and_cobs(driver, tmp_path):
    lines = [f"CRC {v['data_hex'] or '-'}" for v in VECTORS["crc16"]]
    lines += [f"COBS {v['data_hex'] or '-'}" for v in VECTORS["cobs"]]
    got = run(driver, tmp_path, lines)
    exp = [f"CRC {v['crc']:04x}" for v in VECTORS["crc16"]]
    exp += [f"COBS {v['encoded_hex']} {v['data_hex'] or '-'}" for v in VECTORS["cobs"]]
    assert got == exp


def test_message_vectors_identical_bytes(driver, tmp_path):
    msgs = VECTORS["messages"]
    lines = []
    for v in msgs:
        lines.append(f"ENC {v['msg_id']} {v['seq']} {','.join(v['words']) or '-'}")
        lines.append(f"DEC {v['msg_id']} {v['payload_hex']}")
    got = run(driver, tmp_path, lines)
    for i, v in enumerate(msgs):
        assert got[2 * i] == f"ENC {v['payload_hex']} {v['frame_hex']}", v["message"]
        assert got[2 * i + 1] == f"DEC 0 {','.join(v['words'])}", v["message"]


def test_decode_errors(driver, tmp_path):
    got = run(driver, tmp_path, ["DEC 2 000000", "DEC 127 00"])
    assert got == [f"DEC {-P.error('BAD_LENGTH')} -", f"DEC {-P.error('UNKNOWN_MSG')} -"]


def _python_stream(stream: bytes) -> list[str]:
    d = FrameDecoder(P)
    out, rcs = [], []
    for b in stream:
        before = d.counters.dropped
        f = d.feed_byte(b)
        if f is not None:
            out.append(f"FRAME {f.msg_id} {f.seq} {f.payload.hex() or '-'}")
            rcs.append("1")
        elif d.counters.dropped != before:
            rcs.append(str(-P.error(d.last_error)))
    out.append("RCS " + (",".join(rcs) or "-"))
    out.append("COUNTERS " + " ".join(str(x) for x in d.counters.as_tuple()))
    return out


def _c_stream(driver, tmp_path, stream: bytes) -> list[str]:
    return run(driver, tmp_path, [f"STREAM {stream.hex() or '-'}"])


@pytest.mark.parametrize("v", VECTORS["streams"], ids=lambda v: v["name"])
def test_stream_vectors_same_frames_and_counters(driver, tmp_path, v):
    stream = bytes.fromhex(v["stream_hex"])
    got = _c_stream(driver, tmp_path, stream)
    c = v["counters"]
    assert got[-1] == "COUNTERS " + " ".join(str(c[k]) for k in (
        "frames_ok", "bad_crc", "bad_length", "overlong", "garbage", "unknown_msg"))
    assert got[:-2] == [f"FRAME {f['msg_id']} {f['seq']} {f['payload_hex'] or '-'}"
                        for f in v["frames"]]
    assert got == _python_stream(stream)


def test_random_corruption_same_as_python(driver, tmp_path):
    rng = random.Random(1234)
    good = [encode_message("VoltageCommand", {"voltage": 0.5 * i}, i) for i in range(20)]
    good += [encode_message("Heartbeat", {"uptime": i, "protocol_version": 1, "state": 2}, i)
             for i in range(20)]
    streams = []
    for _ in range(40):
        s = bytearray()
        for _ in range(30):
            f = bytearray(rng.choice(good))
            r = rng.random()
            if r < 0.15:
                f[rng.randrange(len(f))] ^= 1 << rng.randrange(8)  # bit flip (maybe a 0x00)
            elif r < 0.25:
                del f[rng.randrange(len(f)): rng.randrange(len(f)) + 3]  # lost bytes
            elif r < 0.3:
                f = bytearray(rng.randbytes(rng.randrange(1, 120)))  # line noise
            elif r < 0.33:
                f = bytearray(b"\x11" * rng.randrange(60, 200))  # no delimiter for long
            s += f
        streams.append(bytes(s))
    for s in streams:
        assert _c_stream(driver, tmp_path, s) == _python_stream(s)
