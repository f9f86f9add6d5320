"""config/can/piezoctl.dbc: loads in cantools, scaled signals round-trip at their stated
resolution, saturation / NaN behaviour, arbitration ids, a recorded candump trace."""

from __future__ import annotations

import json
import math
from pathlib import Path

import cantools
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from piezoctl_core.protocol import CanAssembler, CanCodec, ProtocolError, load_protocol

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent.parent
P = load_protocol()
CODEC = CanCodec(ROOT / "config" / "can" / "piezoctl.dbc", P)
VECTORS = json.loads((HERE / "vectors.json").read_text())
CAN_MSGS = [m for m in P.messages if m.can_frames]


def test_dbc_loads_and_matches_definition():
    db = cantools.database.load_file(str(ROOT / "config" / "can" / "piezoctl.dbc"))
    expected = {(fr.can_id << 4) | P.nodes[s] for m in CAN_MSGS for s in m.senders
                for fr in m.can_frames}
    assert {m.frame_id for m in db.messages} == expected
    for msg in db.messages:
        assert not msg.is_extended_frame and msg.length <= 8
        m, k, node = CODEC.message_of(msg.frame_id)
        fr = m.can_frames[k]
        assert msg.length == fr.dlc
        assert msg.senders == [P.node_name(node).upper()]
        for s in fr.signals:
            ds = msg.get_signal_by_name(s.name)
            assert (ds.start, ds.length, ds.is_signed, ds.byte_order) == (
                s.start, s.bits, s.signed, "little_endian")
            if not s.is_float:
                assert math.isclose(ds.scale, s.scale) and ds.offset == s.offset
    # physics ranges fit the signals
    sig = {s.name: s for s in P.message("Measurement").can_signals()}
    assert sig["tip_displacement"].phys_max >= 1e-3 and sig["tip_displacement"].scale == 1e-9
    assert sig["charge"].phys_max >= 100e-6 and sig["charge"].scale == 1e-10
    assert sig["current"].phys_max >= 10e-3 and sig["current"].scale == 1e-6
    assert sig["amp_voltage"].phys_max >= 100 and sig["amp_voltage"].scale == 1e-3
    v = P.message("VoltageCommand").field("voltage").can
    assert v.phys_min <= -100 and v.phys_max >= 100


def test_arbitration_id_scheme():
    assert CODEC.arbitration_id(0x02, 0) == 0x020
    assert CODEC.split_arbitration_id(0x032) == (0x03, 2)
    with pytest.raises(ProtocolError):
        CODEC.message_of(0x7F0)
    with pytest.raises(ProtocolError):
        CODEC.message_of(0x021)  # VoltageCommand from the amplifier: not a sender


def _values_strategy(m):
    d = {}
    for f in m.fields:
        s = f.can
        if f.is_float and not s.is_float:
            d[f.name] = st.floats(s.phys_min, s.phys_max)
        elif f.is_float:
            d[f.name] = st.floats(width=32, allow_nan=False, allow_infinity=False)
        else:
            lo, hi = f.limits
            d[f.name] = st.integers(max(lo, s.raw_min), min(hi, s.raw_max))
    return st.fixed_dictionaries(d)


@pytest.mark.parametrize("name", [m.name for m in CAN_MSGS])
def test_round_trip_at_resolution(name):
    m = P.message(name)

    @settings(max_examples=150, deadline=None)
    @given(_values_strategy(m), st.integers(0, 0xFFFF),
           st.sampled_from([P.nodes[s] for s in m.senders]))
    def check(values, seq, node):
        frames = CODEC.encode(name, values, seq, node)
        assert len(frames) == len(m.can_frames)
        asm = CanAssembler(CODEC)
        res = [asm.feed(f.arbitration_id, f.data) for f in frames]
        assert res[:-1] == [None] * (len(frames) - 1)
        got_name, got_node, got_seq, got = res[-1]
        assert (got_name, got_node, got_seq) == (name, node, seq % 256)
        for f in m.fields:
            if f.is_float and not f.can.is_float:
                assert abs(got[f.name] - values[f.name]) <= f.can.scale * 0.5 * (1 + 1e-9)
            else:
                assert got[f.name] == values[f.name]

    check()


def test_saturation_and_nan():
    m = P.message("Measurement")
    vals = {"tip_displacement": 5e-3, "charge": -1.0, "current": math.inf,
            "amp_voltage": -1e9, "status": 0xFFFF}
    asm = CanAssembler(CODEC)
    for f in CODEC.encode("Measurement", vals, 7, "daq"):
        out = asm.feed(f.arbitration_id, f.data)
    got = out[3]
    sig = {s.name: s for s in m.can_signals()}
    assert got["tip_displacement"] == pytest.approx(sig["tip_displacement"].phys_max)
    assert got["charge"] == pytest.approx(sig["charge"].phys_min)
    assert got["current"] == pytest.approx(sig["current"].phys_max)
    assert got["amp_voltage"] == pytest.approx(sig["amp_voltage"].phys_min)
    with pytest.raises(ProtocolError, match="NaN"):
        CODEC.encode("VoltageCommand", {"voltage": math.nan}, 1, "host")
    with pytest.raises(ProtocolError, match="serial-only"):
        CODEC.encode("StateCommand", {"q": 0, "dq": 0, "charge": 0, "dcharge": 0,
                                      "reference": 0}, 1, "host")
    with pytest.raises(ProtocolError, match="BAD_LENGTH"):
        CODEC.decode(0x020, b"\x00\x00")


@pytest.mark.parametrize("v", [v for v in VECTORS["messages"] if "can" in v],
                         ids=lambda v: f"{v['message']}-{v['kind']}")
def test_can_vectors(v):
    frames = CODEC.encode(v["message"], v["fields"], v["seq"], v["can"]["node"])
    assert [(f.arbitration_id, f.data.hex()) for f in frames] == [
        (f["arbitration_id"], f["data_hex"]) for f in v["can"]["frames"]]


def test_recorded_trace_decodes_with_the_dbc():
    db = cantools.database.load_file(str(ROOT / "config" / "can" / "piezoctl.dbc"))
    parser = cantools.logreader.Parser(open(HERE / "trace.log"))
    decoded = []
    for frame in parser:
        msg = db.get_message_by_frame_id(frame.frame_id)
        decoded.append((msg.name, msg.decode(frame.data)))
    names = [n for n, _ in decoded]
    assert names[:4] == ["Heartbeat_HOST", "Heartbeat_AMPLIFIER", "ParamSet_HOST",
                         "ParamValue_AMPLIFIER"]
    assert names[4:7] == ["VoltageCommand_HOST", "Measurement0_DAQ", "Measurement1_DAQ"]
    assert names[-1] == "Fault_AMPLIFIER"
    d = dict(decoded[2][1])
    assert d["target"] == 1 and d["param"] == 1 and d["value"] == 20.0
    vc = [s for n, s in decoded if n == "VoltageCommand_HOST"]
    assert [round(s["voltage"], 4) for s in vc] == [10.0, 20.0, 30.0]
    m0 = [s for n, s in decoded if n == "Measurement0_DAQ"]
    assert m0[1]["tip_displacement"] == pytest.approx(3.0e-6, abs=1e-9)
    assert m0[1]["charge"] == pytest.approx(-5.0e-7, abs=1e-10)
    m1 = [s for n, s in decoded if n == "Measurement1_DAQ"]
    assert m1[2]["amp_voltage"] == pytest.approx(29.97, abs=1e-3)
    assert m1[0]["current"] == pytest.approx(1.2e-3, abs=1e-6)
    assert str(decoded[-1][1]["code"]) == "WATCHDOG" and decoded[-1][1]["status"] == 0x1000
    # and through the assembler: three complete Measurements
    asm = CanAssembler(CODEC)
    parser = cantools.logreader.Parser(open(HERE / "trace.log"))
    done = [r for fr in parser if (r := asm.feed(fr.frame_id, fr.data)) is not None]
    assert sum(1 for r in done if r[0] == "Measurement") == 3 and asm.errors == 0


def test_cantools_written_dbc_codes_like_the_hand_written_one():
    """The DBC written by cantools (tools/gen_protocol.py dbc_database) encodes and decodes
    every frame as the last hand-written one did (tests/protocol/piezoctl_handwritten.dbc,
    kept as the reference): same messages, ids, senders, choices; for 64 raw payloads per
    message the same decoded values, and re-encoding them gives the same bytes."""
    import random
    import sys

    sys.path.insert(0, str(ROOT / "tools"))
    try:
        import gen_protocol
    finally:
        sys.path.remove(str(ROOT / "tools"))
    assert (ROOT / "config" / "can" / "piezoctl.dbc").read_text() == gen_protocol.gen_dbc(P)
    new = cantools.database.load_string(gen_protocol.gen_dbc(P), database_format="dbc")
    old = cantools.database.load_file(str(HERE / "piezoctl_handwritten.dbc"))
    assert [(m.frame_id, m.name, m.length, m.senders) for m in new.messages] == [
        (m.frame_id, m.name, m.length, m.senders) for m in old.messages]
    rng = random.Random(19)
    n_checked = 0
    for om in old.messages:
        nm = new.get_message_by_frame_id(om.frame_id)
        assert [(s.name, s.start, s.length, s.is_signed, s.is_float, s.scale, s.offset,
                 s.minimum, s.maximum, s.unit or "", s.receivers, s.comment, s.choices)
                for s in nm.signals] == [
            (s.name, s.start, s.length, s.is_signed, s.is_float, s.scale, s.offset,
             s.minimum, s.maximum, s.unit or "", s.receivers, s.comment, s.choices)
            for s in om.signals]
        for _ in range(64):
            data = bytes(rng.randrange(256) for _ in range(om.length))
            dv_old = om.decode(data, decode_choices=False)
            dv_new = nm.decode(data, decode_choices=False)
            assert {k: repr(v) for k, v in dv_new.items()} == {
                k: repr(v) for k, v in dv_old.items()}  # repr: NaN == NaN, -0.0 != 0.0
            if any(isinstance(v, float) and math.isnan(v) for v in dv_old.values()):
                continue
            assert nm.encode(dv_new, strict=False) == om.encode(dv_old, strict=False)
            n_checked += 1
    assert n_checked > 64 * len(old.messages) // 2
