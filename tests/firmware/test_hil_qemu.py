"""HIL in QEMU: the firmware (mps2-an386, Cortex-M4F, float32) is the controller of the
emulated plant, against the same run with the host's float64 observer + controller.

Both runs go through ``piezoctl.engines.runner.run_experiment`` in lockstep on a fresh emulated
bench with ideal devices (same plant, same measurements for the same commands); the only
difference is ``remote=``: the firmware (ControlRequest -> observer correct -> ICSMC ->
observer predict -> ControlOutput, in QEMU ``-icount shift=0``, UART on TCP) or the host.
``piezoctl.engines.remote.open_remote`` uploads the experiment's controller and the paper_kalman
observer at Ts into the firmware, so both sides use the same parameters (the target's are
the float32 roundings of the host's).

Experiment: config/experiments/paper_step_disturbance.toml shortened to
PIEZOCTL_HIL_DURATION seconds (default 3 s, so the 1e-5 disturbance step at 2.5 s is
included; the full 5 s takes ~5/3 as long). QEMU costs ~2 ms of wall time per sample
(the emulated UART moves one byte per QEMU main-loop iteration), so 3 s = 30000 samples
take about a minute.

Tolerance. The target runs the observer and the ICSMC in float32, the host in float64.
docs/decisions/006-observer.md: float32 vs float64 observer differ by < 1 % of the
posterior sigma (q: 7.6 nm, i.e. ~1e-5 of the 10 um scale after scaling); the ICSMC's law
(13) sums terms of up to ~500 V that cancel to |u| <= 80 V, so float32 rounding of those
terms (ulp(512) = 6.1e-5 V) shows in u at the 1e-4 V level, and the closed loop feeds the
difference back through the (stable) plant. The loop is continuous (boundary layer
lambda), so the differences stay bounded instead of growing. Asserted:
  max |du| <= 5e-3 V  (6e-5 of the 80 V range; ~50x the expected 1e-4 V float32 level,
                       headroom for the saturated transient right after the step)
  max |dy| <= 2e-9 m  (2e-4 of the 10 um step; ~1 % of the 7.6 nm observer sigma)
  the tracking metrics (rms error, final error) agree to 1e-3 relative.
The measured numbers are printed (pytest -s).

Also here: heartbeat + params (WATCHDOG_MS, VOLTAGE_LIMIT <= 80 V, read-only ids), the
watchdog (0 V report + Fault WATCHDOG after silence, RESYNC on the next request), a
corrupted frame (dropped, LINK_ERR flagged), and a dead target (LinkError, no hang).

Skipped only if arm-none-eabi-gcc / qemu-system-arm are missing AND PIEZOCTL_REQUIRE_ARM
is unset. QEMU always runs under `timeout` and every read has a timeout, so a hung image
fails the test instead of hanging CI.
"""

from __future__ import annotations

import dataclasses
import math
import os
import socket
import sys
import time
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "controller_c" / "firmware" / "tools"))
import fwrun  # noqa: E402

DURATION = float(os.environ.get("PIEZOCTL_HIL_DURATION", "3"))
TOL_U = 5e-3   # V
TOL_Y = 2e-9   # m
STATUS_WATCHDOG, STATUS_RESYNC, STATUS_LINK_ERR = 0x1000, 0x2000, 0x4000

_missing = fwrun.tools_missing()
if _missing and not os.environ.get("PIEZOCTL_REQUIRE_ARM"):
    pytest.skip(f"ARM toolchain / QEMU not installed: {_missing}", allow_module_level=True)


@pytest.fixture(scope="module")
def build(firmware_build):
    return firmware_build("RATE_HZ=10000")[0] / "piezoctl_fw.elf"


@pytest.fixture(scope="module")
def experiment():
    from piezoctl_core.experiment import Experiment

    exp = Experiment.load("paper_step_disturbance")
    return dataclasses.replace(exp, duration=min(DURATION, exp.duration))


def _bench_transport(exp):
    """The emulated bench in-process; a minimal Plant wrapper if bench.py is absent."""
    from piezoctl.link.transport import InprocTransport

    try:
        from piezoctl_emulator.bench import EmulatedBench
        from piezoctl_emulator.devices import DeviceConfig
    except ImportError:
        return _PlantTransport(exp)
    # 1 s watchdogs: the bench's runs on the wall clock, and a QEMU step is ~2 ms
    return InprocTransport(EmulatedBench(exp, DeviceConfig.ideal(), clock="lockstep",
                                         watchdog_ms=1000.0))


class _PlantTransport:
    """Lockstep transport straight on piezoctl_emulator.plant.Plant (ideal sensors)."""

    def __init__(self, exp) -> None:
        from piezoctl.link.transport import LinkCounters
        from piezoctl_emulator.disturbance import make_disturbance
        from piezoctl_emulator.plant import Plant
        from piezoctl_emulator.presets import load_plant

        params, hyst = load_plant(exp.plant)
        self.plant = Plant(params, hyst, exp.Ts, exp.substeps)
        self.plant.reset(exp.x0)
        self.phi_l, self.Ts = params.phi_l, exp.Ts
        self.dist = make_disturbance(exp.disturbance, exp.Ts)
        self.name, self.bitrate = "plant", None
        self.counters, self.faults = LinkCounters(), []
        self.k, self.u = 0, 0.0
        self._pending = True

    def _meas(self):
        from piezoctl.link.transport import Measurement

        x = self.plant.x
        return Measurement(self.k, self.phi_l * x[0], x[2], x[3], self.u, 0, time.monotonic())

    def request_sample(self) -> None:
        self._pending = True

    def write_command(self, seq: int, voltage: float) -> None:
        self.u = voltage
        self.plant.step(voltage, self.dist.value(self.k * self.Ts))
        self.k += 1
        self._pending = True

    def read_measurement(self, timeout: float):
        if not self._pending:
            return None
        self._pending = False
        return self._meas()

    def close(self) -> None:
        pass


def _log(out: Path) -> dict[str, np.ndarray]:
    a = np.genfromtxt(out / "log.csv", delimiter=",", names=True)
    return {n: a[n] for n in a.dtype.names}


def _open(url: str, exp, **kw):
    from piezoctl.engines.remote import open_remote

    return open_remote("firmware:" + url, exp, watchdog_ms=1000.0, timeout=5.0,
                       connect_timeout=10.0, **kw)


def test_hil_firmware_vs_host(build, experiment, tmp_path):
    from piezoctl.engines.runner import EXIT_OK, run_experiment

    exp = experiment
    host = run_experiment(exp, _bench_transport(exp), tmp_path / "host", "paper_kalman",
                          clock="lockstep", progress=False)
    assert host.exit_code == EXIT_OK, host.reason
    with fwrun.QemuFirmware(build, timeout_s=60 + 10 * exp.duration * 10) as q:
        fw = _open(q.url, exp)
        t0 = time.monotonic()
        tgt = run_experiment(exp, _bench_transport(exp), tmp_path / "fw", "paper_kalman",
                             clock="lockstep", progress=False, remote=fw)
        wall = time.monotonic() - t0
        assert q.alive(), "QEMU exited during the run"
    assert tgt.exit_code == EXIT_OK, tgt.reason
    assert tgt.steps == host.steps == exp.n_steps
    h, t = _log(tmp_path / "host"), _log(tmp_path / "fw")
    du, dy = np.abs(t["u"] - h["u"]), np.abs(t["y"] - h["y"])
    k_u, k_y = int(np.argmax(du)), int(np.argmax(dy))
    status = t["status"].astype(int)
    print(f"\nHIL {exp.name} {exp.duration:g} s ({exp.n_steps} samples, {wall:.1f} s wall, "
          f"{wall / exp.n_steps * 1e3:.2f} ms/sample): max |du| = {du.max():.3g} V at "
          f"t = {h['t'][k_u]:.4f} s, max |dy| = {dy.max():.3g} m at t = {h['t'][k_y]:.4f} s; "
          f"rms du {np.sqrt(np.mean(du ** 2)):.3g} V; peak |u| {np.abs(h['u']).max():.2f} V; "
          f"rms error host {host.metrics['rms_error_m']:.6g} fw {tgt.metrics['rms_error_m']:.6g}"
          f" m; final host {host.metrics['final_error_m']:.4g} fw "
          f"{tgt.metrics['final_error_m']:.4g} m")
    assert status[0] & STATUS_RESYNC and not np.any(status[1:] & 0xF0FF)
    assert np.all(np.isfinite(t["u"])) and np.abs(t["u"]).max() <= 80.0
    assert du.max() <= TOL_U, (du.max(), k_u)
    assert dy.max() <= TOL_Y, (dy.max(), k_y)
    for key in ("rms_error_m", "final_error_m"):
        a, b = host.metrics[key], tgt.metrics[key]
        assert abs(a - b) <= 1e-3 * abs(a) + 1e-12, (key, a, b)
    if exp.duration >= 1.0:  # the step was tracked (and the disturbance rejected)
        final = np.abs(t["y"][-100:] - t["r"][-100:]).max()
        assert final < 0.05 * 1e-5, final


def test_services_watchdog_and_bad_frames(build, experiment):
    from piezoctl.engines.remote import FW_PARAM_CTRL_COMMIT, FW_PARAM_CTRL_WORD, RemoteError
    from piezoctl.link.transport import LinkError
    from piezoctl_core.protocol import encode_message

    exp = experiment
    with fwrun.QemuFirmware(build, timeout_s=120) as q:
        fw = _open(q.url, exp, upload=False)
        try:
            hb = fw.heartbeat()
            assert hb["protocol_version"] == 1 and hb["state"] == 1  # idle: 0 V, no request
            assert fw.get_param(0x0001) == 1000.0          # WATCHDOG_MS (set by _open)
            assert fw.get_param(0x0003) == 10000.0         # SAMPLE_RATE
            assert fw.get_param(0x0101) == 3.0             # NODE_ID firmware
            with pytest.raises(RemoteError):
                fw.set_param(0x0003, 5000.0)               # read-only
            with pytest.raises(RemoteError):
                fw.set_param(0x0002, 81.0)                 # VOLTAGE_LIMIT above 80 V
            with pytest.raises(RemoteError):
                fw.set_param(0x7777, 1.0)                  # unknown id
            assert fw.set_param(0x0002, 5.0) == 5.0
            # controller word 0 = Ts: an invalid value is refused at commit, the old stays
            ts = fw.get_param(FW_PARAM_CTRL_WORD)
            assert ts == pytest.approx(1e-4, rel=1e-6)
            fw.set_param(FW_PARAM_CTRL_WORD, -1.0)
            with pytest.raises(RemoteError):
                fw.set_param(FW_PARAM_CTRL_COMMIT, 1.0)
            fw.set_param(FW_PARAM_CTRL_COMMIT, 0.0)        # staged copy back to defaults
            assert fw.get_param(FW_PARAM_CTRL_WORD) == ts

            # Run a few samples at a large error: the 5 V clamp holds.
            outs = [fw.step(k, 0.0, 0.0, 0.0, 5e-4) for k in range(20)]
            assert outs[0].status & STATUS_RESYNC
            assert all(abs(o.u) <= 5.0 for o in outs)
            assert abs(outs[-1].u) == 5.0 and outs[-1].status & 0x0100  # SATURATED
            assert fw.heartbeat()["state"] == 2            # running
            fw.set_param(0x0002, 80.0)
            # Silence: WATCHDOG_MS = 20 -> 200 periods, then one 0 V report + a Fault.
            fw.set_param(0x0001, 20.0)
            fw.step(20, 0.0, 0.0, 0.0, 0.0)
            fw._running = False
            n_faults = len(fw.faults)
            fw.timeout = 5.0
            deadline = time.monotonic() + 5
            while not fw.watchdog_reports and time.monotonic() < deadline:
                try:
                    fw._recv("__none__", None, "watchdog report")
                except LinkError:
                    break
            assert fw.watchdog_reports, "no watchdog report"
            seq_w, tick_w = fw.watchdog_reports[-1]
            assert seq_w == 20 and tick_w - fw.last_tick == 200
            assert any(f["code"] == 5 for f in fw.faults[n_faults:])  # Fault WATCHDOG
            fw.set_param(0x0001, 1000.0)
            o = fw.step(21, 0.0, 0.0, 0.0, 0.0)
            assert o.status & STATUS_RESYNC and not o.status & STATUS_WATCHDOG
            # A corrupted frame is dropped (no reply) and flagged in the next reply.
            bad = bytearray(encode_message("ControlRequest", {
                "tip_displacement": 0.0, "charge": 0.0, "current": 0.0, "reference": 0.0},
                22))
            bad[3] ^= 0x55
            fw.link.write(bytes(bad))
            o = fw.step(23, 0.0, 0.0, 0.0, 0.0)
            assert o.status & STATUS_LINK_ERR
            o = fw.step(24, 0.0, 0.0, 0.0, 0.0)
            assert not o.status & STATUS_LINK_ERR
        finally:
            fw.close()


def test_dead_target_raises_link_error():
    """A listener that never answers: LinkError after the timeout, not a hang."""
    from piezoctl.engines.remote import open_remote
    from piezoctl.link.transport import LinkError
    from piezoctl_core.experiment import Experiment

    exp = Experiment.load("paper_step_disturbance")
    with socket.socket() as srv:
        srv.bind(("127.0.0.1", 0))
        srv.listen(1)
        port = srv.getsockname()[1]
        t0 = time.monotonic()
        with pytest.raises(LinkError, match="no Heartbeat"):
            open_remote(f"firmware:socket://127.0.0.1:{port}", exp, timeout=0.5)
        assert time.monotonic() - t0 < 5
    with pytest.raises(LinkError, match="cannot open"):
        open_remote(f"firmware:socket://127.0.0.1:{fwrun.free_port()}", exp, timeout=0.5)
    with pytest.raises(ValueError):
        open_remote("serial:/dev/null", exp)
    assert math.isfinite(TOL_U)
