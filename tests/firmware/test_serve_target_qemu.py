"""``piezoctl serve EXP --target PORT`` (issue 24.1): the server owns the target servo.

The servo runs in QEMU (UART0 = the host link on a pty, UART1 = the front-end bridge in
``--serve`` mode, as ``make qemu-servo``). One short session through the CLI, the HTTP API
and :mod:`piezoctl.client`: a parameter set between runs is read back from the target's
own parameters; a second controller is refused with who holds it; a change during the
run is refused (the servo takes parameters only while idle); the run's records reach a
viewer live; a stop ramps the output to 0 V, seen in the target's own record (its ramp
flag, the ramp's steps, the last command 0.0 V); the downloaded log.parquet has the log's
columns and ``target run``'s metadata; SIGINT ends the server with 130. Nothing here
depends on the wall clock: the bridge's sample frames are the target's sample clock; the
stop comes once the first records are in, so only the sample it lands on varies.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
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

PIEZOCTL = Path(sys.executable).parent / "piezoctl"
FLAG_RAMP = 0x02 << 16
RAMP_V_PER_S, TS = 100.0, 1e-4  # SERVO_RAMP_V_PER_S default, 10 kHz
DAC_LSB = 0.0390625  # V


@pytest.fixture(scope="module")
def elf(firmware_build):
    return firmware_build("RATE_HZ=10000")[0] / "piezoctl_fw.elf"


def _wait_for(cond, what: str, timeout: float = 60.0):
    end = time.monotonic() + timeout
    while True:
        got = cond()
        if got:
            return got
        assert time.monotonic() < end, f"timed out waiting for {what}"
        time.sleep(0.05)


def test_serve_target_read_back_second_controller_stop_ramp(elf, tmp_path):
    import pyarrow.parquet as pq
    from piezoctl.client import BenchClient, ServerRefused, connect
    from piezoctl.logs.recorder import COLUMNS

    f32 = lambda v: float(np.float32(v))  # noqa: E731
    exp = paper_variant(tmp_path, 1.0)  # 10000 samples: still running at the stop
    out = tmp_path / "out"
    with fwrun.QemuServo(elf, timeout_s=300, host_link="pty") as q:
        q.start_bridge(str(exp), serve=True, timeout=20.0)
        port = q.host_url()
        p = subprocess.Popen([str(PIEZOCTL), "serve", str(exp), "--target", port,
                              "--port", "0", "--out", str(out), "--connect-timeout", "30",
                              "--set", "reference.t0=0", "--set", "disturbance.t0=0.5"],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            line = p.stdout.readline()
            assert line.startswith("serving paper_step_disturbance (target "), \
                line + (p.stderr.read() if p.poll() is not None else "")
            url = json.loads((out / "serve.json").read_text())["url"]
            token = (out / "serve.token").read_text().strip()
            with connect(url, token=token) as bench:
                st = bench.state()
                assert st["state"] == "idle" and st["servo"]["state"] == "idle"
                # the experiment as uploaded, read back from the target's parameters
                tv = bench.params()["target"]
                assert tv["values"]["reference.amplitude"] == f32(1e-5)
                assert tv["params"]["SAMPLE_RATE"] == 10000.0
                got = bench.set_params({"reference.amplitude": 1.5e-5})
                assert got["target"]["values"]["reference.amplitude"] == f32(1.5e-5)
                assert got["target"]["params"]["WAVE_AMPLITUDE"] == f32(1.5e-5)
                assert got["overrides"]["reference.amplitude"] == 1.5e-5
                # a value the files refuse changes nothing on the target
                with pytest.raises(ServerRefused) as e:
                    bench.set_params({"reference.amplitude": 3e-5})  # > 25.6 um
                assert e.value.status == 400 and "tip range" in e.value.reason
                assert bench.params()["target"]["params"]["WAVE_AMPLITUDE"] == f32(1.5e-5)
                # a second controller is refused with the reason; no token, no change
                with pytest.raises(ServerRefused) as e:
                    BenchClient(url, token=token).claim()
                assert e.value.status == 409 and e.value.code == "busy"
                assert "127.0.0.1" in e.value.reason
                with pytest.raises(ServerRefused) as e:
                    BenchClient(url).start()
                assert e.value.status == 401
                # no [learning] in this experiment: refused with the reason
                with pytest.raises(ServerRefused) as e:
                    bench.learning("reset")
                assert "has no [learning]" in e.value.reason

                rid = bench.start()
                frame = next(iter(bench.subscribe(seconds=60, frames=1)))  # live records
                assert frame["run"] == rid and len(frame["u"]) > 0
                # u has grown to a few 100 mV (from 0 V, chattering) by then: the ramp shows
                _wait_for(lambda: bench.state()["samples"] >= 250, "250 records")
                st = bench.state()
                assert st["state"] == "running" and st["run"] == rid
                with pytest.raises(ServerRefused) as e:  # the servo: only while idle
                    bench.set_params({"reference.amplitude": 5e-6})
                assert e.value.status == 409 and "only while idle" in e.value.reason
                bench.stop(wait=30)
                st = bench.wait(60)
                assert st["state"] == "stopped", st
                assert st["exit_code"] == 130
                assert st["reason"] == "stopped by the controlling client"
                assert st["ramped_to_0V"] is True and st["output_V"] == 0.0
                assert st["servo"]["state"] == "idle" and st["servo"]["fault"] is None
                rows = st["samples"]
                assert 250 <= rows < 10_000 and st["records"] == rows
                bench.download(rid, tmp_path / "served.parquet")
                meta = json.loads(bench.download(rid, tmp_path / "m.json",
                                                 "log.meta.json").read_text())
                metrics = json.loads(bench.download(rid, tmp_path / "x.json",
                                                    "metrics.json").read_text())
        finally:
            p.send_signal(signal.SIGINT)
            try:
                so, se = p.communicate(timeout=30)
            finally:
                p.kill()
    assert p.returncode == 130, so + se
    assert "Traceback" not in se
    # the target's own record: gap-free from sample 0, the new amplitude, the stop's ramp
    tab = pq.read_table(tmp_path / "served.parquet")
    assert tab.column_names == list(COLUMNS)
    t, r, u = (tab.column(c).to_numpy() for c in ("t", "r", "u"))
    status = tab.column("status").to_numpy().astype(np.int64)
    assert len(t) == rows
    np.testing.assert_allclose(t, np.arange(rows) * TS, rtol=0, atol=1e-9)
    ramp = np.nonzero(status & FLAG_RAMP)[0]
    assert ramp.size >= 2 and ramp[-1] == rows - 1 and np.all(np.diff(ramp) == 1)
    k = ramp[0]
    assert k >= 250 and np.all(r[:k] == f32(1.5e-5))
    u0 = abs(u[k])  # the ramp starts at the DAC's output when the stop came
    assert u0 <= abs(u[k - 1]) + DAC_LSB
    steps = np.diff(np.abs(u[k:]))
    assert np.all(steps <= 0) and np.all(steps >= -(RAMP_V_PER_S * TS + 1e-6))  # 10 mV/sample
    assert ramp.size >= int(u0 / (RAMP_V_PER_S * TS)) and u[-1] == 0.0
    # the metadata and metrics of target run's log
    assert (meta["mode"], meta["bench"], meta["transport"]) == ("target", "target", port)
    assert meta["served_by"] == "piezoctl serve" and meta["files"] == ["log.parquet"]
    assert meta["overrides"]["reference.amplitude"] == 1.5e-5
    assert metrics["exit_code"] == 130 and metrics["verdict"] == "interrupted"
    assert metrics["records"] == rows and metrics["reason"] == "stopped by the controlling client"
