"""EmulatedBench and the device models: lockstep semantics, determinism, exactness
against the bare plant, device non-idealities, watchdog, faults, parameters."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from piezoctl_core.experiment import Experiment
from piezoctl_core.protocol import load_protocol
from piezoctl_emulator.bench import EmulatedBench
from piezoctl_emulator.devices import Amplifier, DeviceConfig, quantise
from piezoctl_emulator.disturbance import make_disturbance
from piezoctl_emulator.plant import Plant
from piezoctl_emulator.presets import load_plant

PROTO = load_protocol()
BIT = {b.name: b.value for b in PROTO.status_bits}
ERR = {e.name: e.code for e in PROTO.errors}
PARAM = {p.name: p.id for p in PROTO.params}
HB = {"uptime": 0, "protocol_version": PROTO.version, "state": 0}


@pytest.fixture(scope="module")
def exp() -> Experiment:
    return Experiment.load("paper_step_disturbance")


@pytest.fixture(scope="module")
def quiet(exp) -> Experiment:
    """No disturbance: the plant at rest stays exactly at 0."""
    return dataclasses.replace(exp, disturbance={"kind": "none"})


def voltages(n: int) -> list[float]:
    return [60.0 * math.sin(2 * math.pi * 50.0 * k * 1e-4) + (500.0 if k % 97 == 0 else 0.0)
            for k in range(n)]


def run(bench: EmulatedBench, volts, t0: float = 0.0) -> list[tuple]:
    out = []
    for k, v in enumerate(volts):
        replies = bench.handle("VoltageCommand", {"voltage": v}, bench.k, t0 + k * 1e-4)
        (meas,) = [r for r in replies if r[0] == "Measurement"]
        assert meas[2] == k + 1
        out.append(tuple(meas[1][f] for f in ("tip_displacement", "charge", "current",
                                               "amp_voltage", "status")))
    return out


def only(replies, name):
    got = [r for r in replies if r[0] == name]
    assert len(got) == 1, replies
    return got[0]


# ----------------------------------------------------------------------- lockstep
def test_lockstep_deterministic_bit_for_bit(exp):
    volts = voltages(600)
    a = run(EmulatedBench(exp, DeviceConfig.realistic(seed=7)), volts)
    b = run(EmulatedBench(exp, DeviceConfig.realistic(seed=7)), volts)
    assert [tuple(map(float.hex, map(float, r))) for r in a] == \
        [tuple(map(float.hex, map(float, r))) for r in b]
    c = run(EmulatedBench(exp, DeviceConfig.realistic(seed=8)), volts)
    assert a != c  # the seed matters


def test_ideal_bench_reproduces_plant_exactly(exp):
    e = dataclasses.replace(exp, disturbance={"kind": "gaussian", "std": 1e-5, "seed": 3,
                                              "t0": 0.0}, x0=(1e-7, 0.0, 2e-8, 0.0))
    bench = EmulatedBench(e, DeviceConfig.ideal())
    params, hyst = load_plant(e.plant)
    plant = Plant(params, hyst, e.Ts, e.substeps)
    plant.reset(e.x0)
    dist = make_disturbance(e.disturbance, e.Ts)
    volts = [70.0 * math.sin(k / 40.0) for k in range(1500)]
    meas = run(bench, volts)
    for k, (v, m) in enumerate(zip(volts, meas, strict=True)):
        q, _, Q, dQ = plant.step(v, dist.value(k * e.Ts))
        assert m[0] == params.phi_l * q and m[1] == Q and m[2] == dQ and m[3] == v
        assert m[4] == 0
    assert np.array_equal(bench.true_state, plant.x)
    assert bench.k == 1500 and bench.t == pytest.approx(1500 * e.Ts)


def test_heartbeat_answers_current_sample_without_advancing(exp):
    bench = EmulatedBench(exp, DeviceConfig.realistic(seed=1))
    run(bench, [20.0] * 5)
    r1 = bench.handle("Heartbeat", HB, 9, 0.001)
    r2 = bench.handle("Heartbeat", HB, 10, 0.001)
    hb = only(r1, "Heartbeat")
    assert hb[1]["protocol_version"] == PROTO.version and hb[1]["state"] == 2
    m1, m2 = only(r1, "Measurement"), only(r2, "Measurement")
    assert m1[2] == m2[2] == 5 and bench.k == 5
    assert m1[1] == m2[1]  # same sample: noise drawn once


def test_stale_seq_is_rejected_and_ignored(exp):
    bench = EmulatedBench(exp)
    run(bench, [1.0, 2.0])
    state = bench.true_state
    for seq in (0, 1, 3, 1000):
        f = only(bench.handle("VoltageCommand", {"voltage": 5.0}, seq, 0.0), "Fault")
        assert f[1]["code"] == ERR["STALE_SEQ"]
        assert f[1]["detail"] == (2 << 16) | seq
    assert bench.k == 2 and np.array_equal(bench.true_state, state)
    assert bench.counters["stale"] == 4 and bench.counters["commands"] == 2


def test_can_seq_wraps_mod_256(exp):
    bench = EmulatedBench(exp, seq_bits=8)
    for k in range(300):
        m = only(bench.handle("VoltageCommand", {"voltage": 0.0}, k % 256, 0.0), "Measurement")
        assert m[2] == (k + 1) % 256
    assert bench.k == 300


def test_nonfinite_command_is_zero_volts_and_a_fault(exp):
    bench = EmulatedBench(exp)
    run(bench, [30.0])
    r = bench.handle("VoltageCommand", {"voltage": math.nan}, 1, 0.0)
    f = only(r, "Fault")
    assert f[1]["code"] == ERR["BAD_PARAM"] and f[1]["detail"] == 0x02
    assert only(r, "Measurement")[1]["amp_voltage"] == 0.0 and bench.k == 2
    r = bench.handle("VoltageCommand", {"voltage": math.inf}, 2, 0.0)
    assert only(r, "Fault")[1]["code"] == ERR["BAD_PARAM"]
    assert bench.counters["nonfinite"] == 2


def test_bad_input_never_raises(exp):
    bench = EmulatedBench(exp)
    assert only(bench.handle("VoltageCommand", {}, 0, 0.0), "Fault")[1]["code"] == \
        ERR["BAD_PARAM"]
    assert only(bench.handle("StateCommand", {"q": 0.0}, 0, 0.0), "Fault")[1] == \
        {"code": ERR["UNKNOWN_MSG"], "status": 0, "detail": 0x08}
    assert only(bench.handle("NoSuchThing", {}, 0, 0.0), "Fault")[1]["code"] == \
        ERR["UNKNOWN_MSG"]
    assert bench.handle("Fault", {"code": 1, "status": 0, "detail": 0}, 0, 0.0) == []
    assert bench.k == 0


def test_version_mismatch_holds_zero_volts(exp):
    bench = EmulatedBench(exp)
    f = only(bench.handle("Heartbeat", dict(HB, protocol_version=99), 1, 0.0), "Fault")
    assert f[1]["code"] == ERR["VERSION_MISMATCH"] and f[1]["detail"] == 99
    m = only(bench.handle("VoltageCommand", {"voltage": 40.0}, 0, 0.0), "Measurement")
    assert m[1]["amp_voltage"] == 0.0
    bench.handle("Heartbeat", HB, 2, 0.0)
    m = only(bench.handle("VoltageCommand", {"voltage": 40.0}, 1, 0.0), "Measurement")
    assert m[1]["amp_voltage"] == 40.0


# ----------------------------------------------------------------------- amplifier
def test_rails_clip_to_80_volts(exp):
    bench = EmulatedBench(exp, DeviceConfig.ideal())
    meas = run(bench, [500.0, -500.0, 79.5, 1e30])
    assert [m[3] for m in meas] == [80.0, -80.0, 79.5, 80.0]


def test_voltage_limit_param(exp):
    bench = EmulatedBench(exp)
    pv = only(bench.handle("ParamSet", {"target": 1, "param": PARAM["VOLTAGE_LIMIT"],
                                        "value": 50.0}, 7, 0.0), "ParamValue")
    assert pv == ("ParamValue", {"param": PARAM["VOLTAGE_LIMIT"], "value": 50.0,
                                 "result": ERR["OK"]}, 7)
    pv = only(bench.handle("ParamSet", {"target": 1, "param": PARAM["VOLTAGE_LIMIT"],
                                        "value": 90.0}, 8, 0.0), "ParamValue")
    assert pv[1]["result"] == ERR["BAD_PARAM"] and pv[1]["value"] == 50.0
    assert run(bench, [70.0, -70.0])[1][3] == -50.0


def test_params(exp):
    bench = EmulatedBench(exp, watchdog_ms=20.0)

    def get(pid, target=1):
        return only(bench.handle("ParamGet", {"target": target, "param": pid}, 1, 0.0),
                    "ParamValue")[1]

    def put(pid, value):
        return only(bench.handle("ParamSet", {"target": 1, "param": pid, "value": value},
                                 1, 0.0), "ParamValue")[1]

    assert get(PARAM["WATCHDOG_MS"])["value"] == 20.0
    assert put(PARAM["WATCHDOG_MS"], 100.0) == {"param": 1, "value": 100.0, "result": 0}
    assert put(PARAM["WATCHDOG_MS"], 0.0)["result"] == ERR["BAD_PARAM"]
    assert get(PARAM["SAMPLE_RATE"])["value"] == exp.rate_hz
    assert put(PARAM["SAMPLE_RATE"], 1000.0)["result"] == ERR["READ_ONLY"]
    assert get(PARAM["PROTOCOL_VERSION"])["value"] == PROTO.version
    assert put(PARAM["PROTOCOL_VERSION"], 2.0)["result"] == ERR["READ_ONLY"]
    assert get(PARAM["NODE_ID"], target=2)["value"] == 2.0
    assert get(PARAM["NODE_ID"], target=15)["value"] == 1.0
    assert get(0x7777) == {"param": 0x7777, "value": 0.0, "result": ERR["BAD_PARAM"]}
    assert bench.handle("ParamGet", {"target": 3, "param": 1}, 1, 0.0) == []  # firmware's


def test_slew_rate():
    amp = Amplifier(DeviceConfig(amp_slew_v_per_s=1e5), Ts=1e-4)  # 10 V per period
    assert [amp.apply(50.0) for _ in range(7)] == [10.0, 20.0, 30.0, 40.0, 50.0, 50.0, 50.0]
    assert amp.apply(-50.0) == 40.0


def test_bandwidth_first_order():
    bw, Ts = 1000.0, 1e-4
    amp = Amplifier(DeviceConfig(amp_bandwidth_hz=bw), Ts=Ts)
    a = math.exp(-2 * math.pi * bw * Ts)
    out = [amp.apply(50.0) for _ in range(40)]
    for k, v in enumerate(out, start=1):
        assert v == pytest.approx(50.0 * (1 - a ** k), rel=1e-12)
    # time constant: 63 % after 1/(2 pi bw) = 1.59 periods
    assert out[0] < 0.63 * 50.0 < out[1]


def test_amplifier_gain_and_rails_after_gain():
    amp = Amplifier(DeviceConfig(amp_gain=2.0), Ts=1e-4)
    assert amp.apply(10.0) == 20.0 and amp.apply(60.0) == 80.0 and amp.saturated
    assert amp.apply(math.nan) == 0.0 and amp.nonfinite_commands == 1


# ----------------------------------------------------------------------- sensors
def test_sensor_resolution(exp):
    res = 1e-7
    bench = EmulatedBench(exp, DeviceConfig(sensor_resolution_m=res))
    phi = load_plant(exp.plant)[0].phi_l
    for v in voltages(300):
        m = only(bench.handle("VoltageCommand", {"voltage": v}, bench.k, 0.0), "Measurement")
        tip, true = m[1]["tip_displacement"], phi * bench.true_state[0]
        assert abs(tip / res - round(tip / res)) < 1e-6
        assert abs(tip - true) <= res / 2 * (1 + 1e-9)
    assert quantise(0.26, 0.1) == pytest.approx(0.3) and quantise(0.26, 0.0) == 0.26


def test_noise_statistics_seeded(quiet):
    cfg = DeviceConfig(seed=5, sensor_noise_m=1e-8, charge_noise_c=1e-9,
                       current_noise_a=1e-5)
    bench = EmulatedBench(quiet, cfg)
    meas = np.array(run(bench, [0.0] * 4000))
    assert np.all(bench.true_state == 0.0)  # the plant is untouched at rest
    for col, rms in ((0, 1e-8), (1, 1e-9), (2, 1e-5)):
        x = meas[:, col]
        assert abs(x.mean()) < 4 * rms / math.sqrt(len(x))
        assert x.std() == pytest.approx(rms, rel=0.06)
    # the three streams are independent
    c = np.corrcoef(meas[:, :3].T)
    assert np.all(np.abs(c[np.triu_indices(3, 1)]) < 0.06)


def test_charge_gain_error_and_drift(quiet):
    e = dataclasses.replace(quiet, x0=(0.0, 0.0, 1e-6, 0.0))
    bench = EmulatedBench(e, DeviceConfig(charge_gain_error=0.01, charge_drift_c_per_s=1e-6,
                                          charge_offset_c=1e-8))
    m = only(bench.handle("Heartbeat", HB, 0, 0.0), "Measurement")[1]
    assert m["charge"] == pytest.approx(1.01 * 1e-6 + 1e-8, rel=1e-12)
    for _ in range(1000):
        r = bench.handle("VoltageCommand", {"voltage": 0.0}, bench.k, 0.0)
    Q = bench.true_state[2]
    got = only(r, "Measurement")[1]["charge"]
    assert got == pytest.approx(1.01 * Q + 1e-8 + 1e-6 * 1000 * e.Ts, rel=1e-9)


def test_sensor_range_status_and_fault(exp):
    bench = EmulatedBench(exp, DeviceConfig(sensor_range_m=1e-6))
    faults, flagged = [], []
    for _ in range(400):
        r = bench.handle("VoltageCommand", {"voltage": 80.0}, bench.k, 0.0)
        faults += [f for f in r if f[0] == "Fault"]
        m = only(r, "Measurement")[1]
        assert abs(m["tip_displacement"]) <= 1e-6
        flagged.append(bool(m["status"] & BIT["STATUS_SENSOR_RANGE"]))
    assert any(flagged) and not all(flagged)
    assert faults and all(f[1]["code"] == ERR["SENSOR_RANGE"] for f in faults)
    # one Fault per excursion, not per sample
    assert len(faults) == sum(1 for a, b in zip([False, *flagged], flagged) if b and not a)


# ----------------------------------------------------------------------- watchdog
def test_lockstep_watchdog_counts_bench_time_not_wall_time(exp):
    """Lockstep: wall-clock gaps shorter than the link timeout change nothing; the watchdog
    trips after watchdog_ms of *bench* time without a valid command (NaN commands advance
    the bench without feeding it) and the next valid command clears it."""
    bench = EmulatedBench(exp, watchdog_ms=20.0)
    assert bench.tick(10.0) == []  # not armed before the first command
    run(bench, [30.0] * 3, t0=10.0)  # last command at t = 10.0002
    assert bench.tick(11.9) == [] and not bench.tripped  # 1.9 s of wall clock: nothing
    nan = {"voltage": math.nan}
    for i in range(199):  # 19.9 ms of bench time without a valid command
        r = bench.handle("VoltageCommand", nan, bench.k, 11.9)
        assert [x[0] for x in r] == ["Fault", "Measurement"], (i, r)  # BAD_PARAM only
        assert only(r, "Fault")[1]["code"] == ERR["BAD_PARAM"]
    assert not bench.tripped
    r = bench.handle("VoltageCommand", nan, bench.k, 11.9)  # the period at 20 ms
    codes = [x[1]["code"] for x in r if x[0] == "Fault"]
    assert codes == [ERR["BAD_PARAM"], ERR["WATCHDOG"]]
    f = [x for x in r if x[0] == "Fault"][1]
    assert f[1]["detail"] == 20 and f[1]["status"] & BIT["STATUS_WATCHDOG"]
    assert bench.tripped and bench.amplifier.output == 0.0
    assert only(r, "Measurement")[1]["amp_voltage"] == 0.0
    hb = bench.handle("Heartbeat", HB, 1, 11.9)
    assert only(hb, "Heartbeat")[1]["state"] == 3
    assert only(hb, "Heartbeat")[1]["uptime"] == round(bench.k * 1e-4 * 1000)  # bench time
    assert only(hb, "Measurement")[1]["status"] & BIT["STATUS_WATCHDOG"]
    m = only(bench.handle("VoltageCommand", {"voltage": 30.0}, bench.k, 11.9), "Measurement")
    assert m[1]["status"] == 0 and m[1]["amp_voltage"] == 30.0 and not bench.tripped
    c = bench.counters
    assert c["watchdog_trips"] == 1 and c["watchdog_recoveries"] == 1 and c["link_lost"] == 0


def test_lockstep_link_loss_is_the_only_wall_clock_check(exp):
    bench = EmulatedBench(exp, watchdog_ms=20.0, link_timeout_s=0.5)
    run(bench, [30.0] * 3, t0=10.0)  # last command at t = 10.0002
    assert bench.tick(10.49) == []
    f = only(bench.tick(10.51), "Fault")
    assert f[1]["code"] == ERR["LINK_LOST"] and f[1]["detail"] == 510
    assert f[1]["status"] & BIT["STATUS_WATCHDOG"]
    assert bench.tick(20.0) == []  # one Fault per trip
    assert bench.tripped and bench.amplifier.output == 0.0
    m = only(bench.handle("VoltageCommand", {"voltage": 30.0}, bench.k, 20.0), "Measurement")
    assert m[1]["amp_voltage"] == 30.0 and not bench.tripped
    assert bench.counters["link_lost"] == 1 and bench.counters["watchdog_trips"] == 0
    # ParamSet WATCHDOG_MS takes effect (in bench time)
    bench.handle("ParamSet", {"target": 1, "param": PARAM["WATCHDOG_MS"], "value": 1.0},
                 3, 20.0)
    for _ in range(9):  # 0.1 .. 0.9 ms of bench time after the last valid command
        bench.handle("VoltageCommand", {"voltage": math.nan}, bench.k, 20.0)
    assert not bench.tripped
    r = bench.handle("VoltageCommand", {"voltage": math.nan}, bench.k, 20.0)
    assert ERR["WATCHDOG"] in [x[1]["code"] for x in r if x[0] == "Fault"]
    with pytest.raises(ValueError, match="link_timeout_s"):
        EmulatedBench(exp, link_timeout_s=0.0)


def test_lockstep_trajectory_independent_of_wall_clock_gaps(exp):
    """1.9 s between commands (the host stalled): no trip, the same trajectory bit for bit
    as back-to-back commands."""
    a, b = EmulatedBench(exp), EmulatedBench(exp)
    volts = voltages(50)
    ra = run(a, volts)
    rb = []
    for k, v in enumerate(volts):
        r = b.handle("VoltageCommand", {"voltage": v}, k, 1.9 * k)
        assert [x[0] for x in r] == ["Measurement"]
        rb.append(only(r, "Measurement")[1])
        assert b.tick(1.9 * k + 1.8) == []
    assert [m[0] for m in ra] == [m["tip_displacement"] for m in rb]
    assert b.counters["watchdog_trips"] == 0 and b.counters["link_lost"] == 0


def test_reset_starts_a_new_bench(exp):
    bench = EmulatedBench(exp, DeviceConfig.realistic(seed=3), watchdog_ms=50.0)
    first = run(bench, voltages(20))
    bench.handle("ParamSet", {"target": 1, "param": PARAM["WATCHDOG_MS"], "value": 7.0},
                 1, 0.0)
    bench.reset()
    assert bench.k == 0 and bench.watchdog_ms == 50.0
    assert run(bench, voltages(20)) == first  # noise streams restart too
    assert bench.counters["commands"] == 40  # the counters keep counting


# ----------------------------------------------------------------------- realtime
def test_realtime_clock(exp):
    bench = EmulatedBench(exp, clock="realtime", watchdog_ms=20.0, max_catchup=1000)
    assert bench.tick(1.0) == []  # not started: powers up with the first message
    assert bench.handle("Heartbeat", HB, 1, 2.0)[0][0] == "Heartbeat"
    r = bench.tick(2.0 + 0.01 + 1e-7)
    assert [m[2] for m in r] == list(range(1, 101))
    assert bench.handle("VoltageCommand", {"voltage": 10.0}, 0, 2.01) == []
    r = bench.tick(2.0150001)
    assert len(r) == 50 and all(m[1]["amp_voltage"] == 10.0 for m in r)
    f = only(bench.handle("VoltageCommand", {"voltage": 5.0}, 0, 2.0151), "Fault")
    assert f[1]["code"] == ERR["STALE_SEQ"]
    r = bench.tick(2.05)  # 40 ms after the last command: watchdog
    faults = [x for x in r if x[0] == "Fault"]
    assert [x[1]["code"] for x in faults] == [ERR["WATCHDOG"]]
    meas = [x for x in r if x[0] == "Measurement"]
    # the trip happens at the first period start >= 2.01 + 20 ms: from there on 0 V
    volts = [x[1]["amp_voltage"] for x in meas]
    assert volts == [10.0] * (volts.index(0.0)) + [0.0] * (len(volts) - volts.index(0.0))
    assert meas[-1][1]["amp_voltage"] == 0.0 and meas[-1][1]["status"] & BIT["STATUS_WATCHDOG"]
    assert bench.handle("VoltageCommand", {"voltage": 10.0}, 1, 2.05) == []
    assert not bench.tripped


def test_realtime_catches_up_bounded(exp):
    bench = EmulatedBench(exp, clock="realtime", max_catchup=100)
    bench.handle("Heartbeat", HB, 1, 0.0)
    assert len(bench.tick(0.5)) == 100  # bounded per call
    bench.tick(10.0)  # > 1 s behind: skips ahead
    assert bench.counters["skipped_periods"] > 0


# ----------------------------------------------------------------------- config
def test_device_config_presets_and_from_dict():
    ideal = DeviceConfig.ideal()
    assert ideal.amp_rail_v == 80.0 and math.isinf(ideal.amp_bandwidth_hz)
    assert ideal.sensor_noise_m == 0.0 and ideal.amp_gain == 1.0
    real = DeviceConfig.realistic()
    assert real.sensor_noise_m > 0 and math.isfinite(real.amp_slew_v_per_s)
    cfg = DeviceConfig.from_dict({"preset": "realistic", "sensor_noise_m": 1e-9, "seed": 4})
    assert cfg.sensor_noise_m == 1e-9 and cfg.seed == 4 and cfg.amp_bandwidth_hz == 2000.0
    assert DeviceConfig.from_dict(cfg.as_dict()) == cfg
    assert DeviceConfig.from_dict({"amp_bandwidth_hz": math.inf}) == ideal
    with pytest.raises(ValueError, match="bench.sensor_nose_m: unknown field"):
        DeviceConfig.from_dict({"sensor_nose_m": 1.0})
    with pytest.raises(ValueError, match="bench.amp_rail_v"):
        DeviceConfig.from_dict({"amp_rail_v": 100.0})
    with pytest.raises(ValueError, match="bench.charge_noise_c"):
        DeviceConfig.from_dict({"charge_noise_c": -1.0})
    with pytest.raises(ValueError, match="bench.amp_gain"):
        DeviceConfig.from_dict({"amp_gain": "1"})
    with pytest.raises(ValueError, match="bench.seed"):
        DeviceConfig.from_dict({"seed": 1.5})
    with pytest.raises(ValueError, match="bench.preset"):
        DeviceConfig.from_dict({"preset": "perfect"})
    with pytest.raises(ValueError, match="bench.amp_slew_v_per_s"):
        DeviceConfig(amp_slew_v_per_s=math.nan)


def test_bench_argument_validation(exp):
    with pytest.raises(ValueError, match="clock"):
        EmulatedBench(exp, clock="fast")
    with pytest.raises(ValueError, match="watchdog_ms"):
        EmulatedBench(exp, watchdog_ms=0.0)
    with pytest.raises(ValueError, match="seq_bits"):
        EmulatedBench(exp, seq_bits=12)
