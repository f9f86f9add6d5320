"""The servo in QEMU: the loop on the target, the emulator as its analog front end.

QEMU mps2-an386 runs piezoctl_fw.elf with UART0 = host link (a pty) and UART1 = the
front-end bridge (``piezoctl_emulator.frontend_bridge``, its own process: plant, devices,
16-bit ADC, 12-bit DAC). The bridge's sample frames are the target's sample clock, so every
number here is independent of the wall clock and of the machine's load.

Tested: the log against the in-process float32 twin with the same device models
(``piezoctl.engines.servo_reference``; derived bound 0, see docs/firmware.md "Servo: accuracy"),
the same run twice bit-identical, the recorder's sequence gap-free, the wave generator
(step, square, sine, chirp, an uploaded 4096-point table read back equal and played
sample for sample), the front-end constants host == firmware, and every safety path: NaN
channel, out-of-range channel, front end silent, host silent under both policies, the
voltage limit. Short experiments (a few hundred to 3000 samples); the full paper run is
``make hil-servo`` (tests/firmware/test_hil_servo.py).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import sys
import time
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "controller_c" / "firmware" / "tools"))
import fwrun  # noqa: E402

from tests.experiments import paper_variant  # noqa: E402

_missing = fwrun.tools_missing()
if _missing and not os.environ.get("PIEZOCTL_REQUIRE_ARM"):
    pytest.skip(f"ARM toolchain / QEMU not installed: {_missing}", allow_module_level=True)

BENCH = {"seed": 1, "sensor_noise_m": 1e-9, "charge_noise_c": 1e-10, "current_noise_a": 1e-6}
DAC_MID, DAC_LSB = 2048, 0.0390625
SENSOR_RANGE, SATURATED, WATCHDOG = 0x8000, 0x0100, 0x1000
FLAG_FAULT, FLAG_RAMP, FLAG_HOST_SILENT = 0x01 << 16, 0x02 << 16, 0x04 << 16
ERR_WATCHDOG, ERR_SENSOR_RANGE, ERR_LINK_LOST = 5, 6, 7


@pytest.fixture(scope="module")
def elf(firmware_build):
    return firmware_build("RATE_HZ=10000")[0] / "piezoctl_fw.elf"


def experiment_file(tmp_path: Path, duration: float, reference: str | None = None) -> Path:
    """The paper experiment shortened (and with another [reference] table if given)."""
    return paper_variant(tmp_path, duration, reference)


@dataclasses.dataclass
class Session:
    records: list
    faults: list
    state: str
    trace: np.ndarray  # k, dac, status, volts, F_m, tip_true
    bridge_rc: int
    bridge_out: str
    info: dict


def session(elf: Path, tmp_path: Path, exp_file: Path, n: int, *, params=None, inject=None,
            table=None, upload: bool = False, log_dir: Path | None = None) -> Session:
    """Boot, configure, arm; the bridge plays ``n`` samples; collect everything."""
    from piezoctl.engines.target import CMD_ARM, open_target, recorder_config, run_on_target, wave_config
    from piezoctl_core.experiment import Experiment

    exp = Experiment.load(exp_file)
    trace = tmp_path / f"trace_{time.monotonic_ns()}.csv"
    with fwrun.QemuServo(elf, timeout_s=300) as q:
        q.start_bridge(str(exp_file), bench=json.dumps(BENCH),
                       inject=json.dumps(inject) if inject else None, trace=trace,
                       max_samples=None if upload else n, timeout=20.0)
        tg = open_target(q.host_url(), timeout=5.0, connect_timeout=30.0)
        try:
            info = tg.info()
            if upload:  # the whole host path: uploads, run, stop, files
                run_on_target(dataclasses.replace(exp, duration=n * exp.Ts), tg, log_dir)
            else:
                wave, _ = wave_config(exp)
                if table is not None:
                    tg.upload_table(table[1])
                    wave = table[0]
                tg.configure({**wave, **recorder_config(), **(params or {})})
                tg.command(CMD_ARM)
                deadline = time.monotonic() + 120
                while q.bridge.poll() is None and time.monotonic() < deadline:
                    tg.poll(0.2)
                tg.poll(1.0)
            state = tg.state()
            records, faults = list(tg.records), list(tg.faults)
        finally:
            tg.close()
        rc, out, err = q.bridge_result(30)
    data = np.loadtxt(trace, delimiter=",", skiprows=1, ndmin=2) if trace.exists() else \
        np.zeros((0, 6))
    return Session(records, faults, state, data, rc, out + err, info)


def volts(dac) -> np.ndarray:
    return (np.asarray(dac) - DAC_MID) * DAC_LSB


# ------------------------------------------------------------------ closed loop
def test_servo_log_equals_float32_twin_and_repeats_bit_identically(elf, tmp_path):
    from piezoctl.engines.servo_reference import simulate_servo
    from piezoctl.logs.recorder import read_log
    from piezoctl_core.experiment import Experiment
    from piezoctl_emulator.devices import DeviceConfig

    n = 1500  # 0.15 s: the 10 um step at 0.1 s and 0.05 s of its transient
    exp_file = experiment_file(tmp_path, n * 1e-4)
    runs = []
    for i in range(2):
        out = tmp_path / f"run{i}"
        s = session(elf, tmp_path, exp_file, n, upload=True, log_dir=out)
        assert s.bridge_rc == 0 and "stopped by the firmware" in s.bridge_out, s.bridge_out
        runs.append((s, read_log(out / "log.csv"), (out / "log.csv").read_bytes()))
        assert (out / "metrics.json").exists() and (out / "plot.png").exists()
    assert runs[0][2] == runs[1][2], "the same run twice must give a bit-identical log.csv"
    log = runs[0][1]
    assert len(log["u"]) == n
    ref = simulate_servo(Experiment.load(exp_file), DeviceConfig.from_dict(BENCH), n=n)
    du = np.max(np.abs(log["u"] - ref["u"]))
    dy = np.max(np.abs(log["y"] - ref["y"]))
    print(f"\nservo vs float32 twin over {n} samples: max |du| = {du:.3g} V, "
          f"max |dy| = {dy:.3g} m")
    assert du == 0.0 and dy == 0.0
    # the loop did close: the tip follows the step and the DAC got the recorded u
    rise = np.mean(log["y"][-100:]) - np.mean(log["y"][900:1000])
    assert rise > 0.5e-6 and np.max(np.abs(log["u"])) > 1.0
    trace = runs[0][0].trace
    np.testing.assert_array_equal(
        volts(trace[:n, 1]), volts([ref["dac"][k] for k in range(n)]))


def test_frontend_constants_agree(elf, tmp_path):
    from piezoctl_emulator.frontend_bridge import FrontEndConfig

    s = session(elf, tmp_path, experiment_file(tmp_path, 0.01), 20)
    fe = FrontEndConfig()
    i = s.info
    assert i["fe_adc_bits"] == fe.bits
    assert i["fe_tip_lsb"] == np.float32(fe.tip_lsb)
    assert i["fe_charge_lsb"] == np.float32(fe.charge_lsb)
    assert i["fe_current_lsb"] == np.float32(fe.current_lsb)
    assert i["fe_dac_lsb"] == fe.dac_lsb
    assert i["wave_table_max"] >= 4096 and i["rec_capacity"] > 40000
    idx = [r[0] for r in s.records]
    assert idx == list(range(20))


# ------------------------------------------------------------------ wave generator
def _r_of(s: Session) -> np.ndarray:
    return np.array([r[1][0] for r in sorted(s.records)], dtype=np.float64)


@pytest.mark.parametrize("reference", [
    '[reference]\nkind = "square"\namplitude = 1.0e-6\nt0 = 0.002\nfrequency = 50.0',
    '[reference]\nkind = "step"\namplitude = 2.0e-6\nt0 = 0.0123',
])
def test_wave_equals_sim_reference(elf, tmp_path, reference):
    from piezoctl_core.experiment import Experiment

    n = 600
    f = experiment_file(tmp_path, n * 1e-4, reference)
    exp = Experiment.load(f)
    s = session(elf, tmp_path, f, n)
    r = _r_of(s)
    want = np.array([np.float32(exp.reference(k * exp.Ts)) for k in range(n)], dtype=np.float64)
    assert len(r) == n
    np.testing.assert_array_equal(r, want)


def test_excitation_reference_is_played_from_the_wave_table(elf, tmp_path):
    """An excitation kind (here a Schroeder multisine) is sampled into the wave table by
    run_on_target and played once: the recorded reference is the host's, in float32."""
    from piezoctl_core.experiment import Experiment

    n = 600
    f = experiment_file(tmp_path, n * 1e-4, '[reference]\nkind = "multisine"\n'
                        'amplitude = 1.0e-6\nf_min = 50.0\nf_max = 500.0\nperiod = 0.02')
    exp = Experiment.load(f)
    s = session(elf, tmp_path, f, n, upload=True, log_dir=tmp_path / "run")
    r = _r_of(s)
    want = np.array([np.float32(exp.reference(k * exp.Ts)) for k in range(n)], dtype=np.float64)
    assert len(r) == n and np.ptp(want) > 1e-6
    np.testing.assert_array_equal(r, want)


def test_wave_sine_and_chirp_within_float32(elf, tmp_path):
    from piezoctl_core.experiment import Experiment

    n = 400
    f = experiment_file(tmp_path, n * 1e-4, '[reference]\nkind = "sine"\namplitude = 1.0e-6'
                        '\nt0 = 0.001\nfrequency = 125.0\nphase = 0.3')
    exp = Experiment.load(f)
    s = session(elf, tmp_path, f, n)
    r = _r_of(s)
    want = np.array([exp.reference(k * exp.Ts) for k in range(n)])
    # sinf on the target vs sin in f64: argument 2 pi m / P + phase in float32 (|arg| < 7,
    # ulp 4.8e-7) and sinf's own ~1 ulp: |dr| <= A (2 * 4.8e-7 + 2^-24) = 1.1e-12 m
    assert np.max(np.abs(r - want)) <= 1.1e-12
    # chirp: f0 -> f1 cycles/step over P steps, offset 0, amplitude 1 um, from sample 5
    P, f0, f1 = 300.0, 0.002, 0.05
    chirp = {"WAVE_KIND": 4, "WAVE_AMPLITUDE": 1e-6, "WAVE_OFFSET": 0.0, "WAVE_PERIOD": P,
             "WAVE_CHIRP_F0": f0, "WAVE_CHIRP_F1": f1, "WAVE_DELAY": 5, "WAVE_REPEAT": 1}
    s = session(elf, tmp_path, f, n, params=chirp)
    r = _r_of(s)
    m = np.arange(n) - 5.0
    cyc = f0 * m + (f1 - f0) * m * m / (2 * P)
    want = np.where((m >= 0) & (m < P), 1e-6 * np.sin(2 * np.pi * (cyc - np.floor(cyc))), 0.0)
    # float32 cycle count (|cyc| < 8, ulp 9.5e-7 -> 6e-6 rad) and sinf: 1e-6 * 1e-5
    assert np.max(np.abs(r - want)) <= 1e-11
    assert np.all(r[int(5 + P):] == 0.0)  # repeat 1: back to the offset after one cycle


def test_wave_table_uploaded_read_back_and_played(elf, tmp_path):
    from piezoctl.engines.target import open_target, table_wave
    from piezoctl_core.experiment import Experiment

    # the host's reference: sim's sequence of a sine experiment, 4096 points
    f = experiment_file(tmp_path, 0.05, '[reference]\nkind = "sine"\namplitude = 3.0e-6\n'
                        'frequency = 7.0\nt0 = 0.0')
    exp = Experiment.load(f)
    table = [float(np.float32(exp.reference(k * exp.Ts))) for k in range(4096)]
    n = 500
    params, _ = table_wave(table[:n] + table[n:], rate_div=2, repeat=1)
    s = session(elf, tmp_path, f, n, table=(params, table))
    r = _r_of(s)
    # rate divider 2: each point held for two samples
    np.testing.assert_array_equal(r, np.repeat(table[:n // 2], 2))
    # read back the whole table from a fresh target
    with fwrun.QemuServo(elf, timeout_s=120) as q:
        q.start_bridge(str(f), max_samples=1)
        tg = open_target(q.host_url(), timeout=5.0, connect_timeout=30.0)
        try:
            tg.upload_table(table)
            assert tg.read_table(4096) == table
        finally:
            tg.close()


# ------------------------------------------------------------------ recorder
def test_recorder_rate_divider_threshold_trigger_length(elf, tmp_path):
    from piezoctl.engines.target import CHANNELS

    f = experiment_file(tmp_path, 0.05, '[reference]\nkind = "step"\namplitude = 1.0e-6\n'
                        't0 = 0.002')
    rec = {"REC_CHANNELS": (1 << CHANNELS.index("r")) | (1 << CHANNELS.index("u")),
           "REC_RATE_DIV": 3, "REC_TRIGGER": 1, "REC_THRESH_CHANNEL": 0,
           "REC_THRESHOLD": 0.5e-6, "REC_LENGTH": 50}
    s = session(elf, tmp_path, f, 300, params=rec)
    assert [r[0] for r in s.records] == list(range(50))
    r = np.array([x[1][0] for x in s.records])
    assert np.all(r == np.float32(1e-6))  # triggered by the step crossing 0.5 um


# ------------------------------------------------------------------ safety
def _status(s: Session) -> np.ndarray:
    return np.array([int(x[1][11]) for x in sorted(s.records)], dtype=np.int64)


@pytest.mark.parametrize(("kind", "inject", "detail"), [
    ("nan", {"invalid": {"60": 1}}, 2 | 16),  # charge out of range, because NaN (bit 3 + 1)
    ("range", {"rail": {"60": 0}}, 1),
])
def test_safety_bad_channel_latches_zero_volts(elf, tmp_path, kind, inject, detail):
    f = experiment_file(tmp_path, 0.02, '[reference]\nkind = "step"\namplitude = 5.0e-6\n'
                        't0 = 0.0')
    s = session(elf, tmp_path, f, 200, inject=inject)
    assert s.state == "fault"
    assert [(x["code"], x["detail"]) for x in s.faults] == [(ERR_SENSOR_RANGE, detail)]
    st = _status(s)
    assert len(st) == 61 and st[60] & SENSOR_RANGE and st[60] & FLAG_FAULT
    assert not np.any(st[:60] & (SENSOR_RANGE | FLAG_FAULT))
    v = volts(s.trace[:, 1])
    assert np.max(np.abs(v[:60])) > 0.5  # it was driving the actuator
    assert v[60] == 0.0 and len(v) == 61  # 0 V, and the fault stopped the sample clock
    assert "stopped by the firmware at sample 61" in s.bridge_out


def test_safety_frontend_silent_watchdog(elf, tmp_path):
    f = experiment_file(tmp_path, 0.02, '[reference]\nkind = "step"\namplitude = 5.0e-6\n'
                        't0 = 0.0')
    s = session(elf, tmp_path, f, 200, inject={"missing": [100, 10]},
                params={"FE_WATCHDOG_PERIODS": 3})
    v = volts(s.trace[:, 1])
    assert s.state == "fault"
    assert [(x["code"], x["detail"]) for x in s.faults] == [(ERR_WATCHDOG, 3)]
    assert v[100] == v[99] and v[101] == v[99] and abs(v[99]) > 0.1  # held, then 0 V
    assert np.all(v[102:] == 0.0) and len(v) == 103  # 0 V, sample clock stopped
    st = _status(s)
    assert st[102] & WATCHDOG and not np.any(st[:102] & FLAG_FAULT)
    assert [r[0] for r in sorted(s.records)] == list(range(103))


@pytest.mark.parametrize("policy", [0, 1])
def test_safety_host_silent(elf, tmp_path, policy):
    f = experiment_file(tmp_path, 0.08, '[reference]\nkind = "step"\namplitude = 5.0e-6\n'
                        't0 = 0.0')
    params = {"HOST_POLICY": policy, "HOST_TIMEOUT_MS": 20, "SERVO_RAMP_V_PER_S": 100.0}
    s = session(elf, tmp_path, f, 800, params=params)
    st = _status(s)
    silent = np.nonzero(st & FLAG_HOST_SILENT)[0]
    assert silent[0] == 199  # 20 ms = 200 periods of silence after the arm (deterministic)
    v = volts(s.trace[:, 1])
    if policy == 0:  # keep running the wave
        assert s.state == "running" and not s.faults and len(st) == 800
        assert abs(v[-1]) > 0.5
        return
    assert [x["code"] for x in s.faults] == [ERR_LINK_LOST]
    assert s.state == "idle" and "stopped by the firmware" in s.bridge_out
    ramp = v[200:]
    assert np.all(np.abs(np.diff(np.abs(ramp))) <= 100.0 * 1e-4 + DAC_LSB)
    assert np.all(np.diff(np.abs(ramp)) <= DAC_LSB / 2 + 1e-12)  # monotone toward 0 V
    assert ramp[-1] == 0.0 and np.all(st[200:] & FLAG_RAMP)


def test_the_recorded_length_ends_the_run_with_the_ramp(elf, tmp_path):
    """Issue 21: after REC_LENGTH records the servo ramps to 0 V by itself, as a stop does,
    and stops the sample clock: the run ends at the same sample every time. Before, it ran
    on until the host's stop came (here: never), so a fault a few samples past the recorded
    length (the rail at sample 170) latched or not depending on when the stop landed."""
    f = experiment_file(tmp_path, 0.04, '[reference]\nkind = "step"\namplitude = 5.0e-6\n'
                        't0 = 0.0')
    s = session(elf, tmp_path, f, 400, params={"REC_LENGTH": 150, "SERVO_RAMP_V_PER_S": 1e3},
                inject={"rail": {"170": 0}})
    assert [r[0] for r in sorted(s.records)] == list(range(150))
    assert s.faults == [] and s.state == "idle", (s.faults, s.state)
    v = volts(s.trace[:, 1])
    assert abs(v[149]) > 0.3  # it was driving the actuator at the last recorded sample
    ramp = v[150:]
    assert len(ramp) >= abs(v[149]) / 0.1 - 1 and np.all(ramp[:-1] != 0.0)  # a ramp, not a cut
    assert np.all(np.diff(np.abs(np.r_[v[149], ramp])) <= DAC_LSB / 2 + 1e-12)  # toward 0 V
    assert np.all(np.abs(np.diff(np.r_[v[149], ramp])) <= 1e3 * 1e-4 + DAC_LSB)  # 0.1 V/sample
    assert ramp[-1] == 0.0 and len(v) < 170  # 0 V, the sample clock stopped before 170
    assert f"stopped by the firmware at sample {len(v)}" in s.bridge_out


def test_safety_voltage_limit(elf, tmp_path):
    f = experiment_file(tmp_path, 0.03, '[reference]\nkind = "step"\namplitude = 1.0e-5\n'
                        't0 = 0.0')
    s = session(elf, tmp_path, f, 300, params={"VOLTAGE_LIMIT": 1.0})
    u = np.array([x[1][2] for x in sorted(s.records)])
    v = volts(s.trace[:, 1])
    assert np.max(np.abs(u)) == np.float32(1.0) and np.max(np.abs(v)) <= 1.0
    assert np.any(_status(s) & SATURATED) and s.state == "running"
    assert not any(math.isnan(x) for x in u)


def test_cli_target_info_and_run(elf, tmp_path, capsys):
    from piezoctl.cli import main
    from piezoctl.logs.recorder import read_log

    f = experiment_file(tmp_path, 0.03)
    with fwrun.QemuServo(elf, timeout_s=300) as q:
        q.start_bridge(str(f), bench=json.dumps(BENCH), timeout=20.0)
        url = q.host_url()
        assert main(["target", "info", "--port", url, "--connect-timeout", "30"]) == 0
        assert "fe_adc_bits" in capsys.readouterr().out
        out = tmp_path / "cli"
        assert main(["target", "run", str(f), "--port", url, "--out", str(out), "-q"]) == 0
        rc, bout, _ = q.bridge_result(30)
    assert rc == 0 and "stopped by the firmware" in bout
    log = read_log(out / "log.csv")
    assert len(log["t"]) == 300 and (out / "plot.png").exists()
    assert json.loads((out / "metrics.json").read_text())["records"] == 300
