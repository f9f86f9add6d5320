"""The open-loop drive (``[controller.drive]``) is played on every host loop (issue 18,
point 1): on 6cf3520 the C loop mapped the open loop to "u = 0 V" and a wire run of
``identify_chirp`` recorded u = y = 0 with exit 0.

For every shipped drive preset (config/controllers/drive_*.toml) one short experiment is
run as docs/identification.md says (``piezoctl-emulator EXP --serial pty``, then
``piezoctl run EXP --transport serial:PTY``: lockstep, the C loop), and its logged u must be
the ``sim`` u of the same experiment bit for bit; the same over the Python loop and the
inproc transport. A real-time wire run plays sample k of the drive at every logged k."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from piezoctl.engines.batch import drive_series
from piezoctl.engines.sim import build_controller
from piezoctl.logs.recorder import read_log
from piezoctl_core.experiment import Experiment

from tests.host.test_run_transports import emulator

ROOT = Path(__file__).resolve().parents[2]
BIN = Path(sys.executable).parent
DRIVES = sorted(p.stem for p in (ROOT / "config" / "controllers").glob("drive_*.toml"))
DURATION = "0.4"  # s: 4000 samples, every preset well away from 0 V


def _experiment(tmp: Path, drive: str) -> Path:
    exp = tmp / f"wire_{drive}.toml"
    exp.write_text(f'[experiment]\nname = "wire_{drive}"\nplant = "paper"\n'
                   f'controller = "{drive}"\nduration = 20.0\nrate_hz = 10000.0\n'
                   '[reference]\nkind = "zero"\n[disturbance]\nkind = "none"\n')
    return exp


def _piezoctl(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([str(BIN / "piezoctl"), *args, "--duration", DURATION, "-q"],
                          cwd=cwd, capture_output=True, text=True, timeout=120)


def test_every_drive_preset_has_a_test_experiment():
    assert {"drive_chirp", "drive_multisine", "drive_triangle"} <= set(DRIVES)


@pytest.mark.parametrize("drive", DRIVES)
def test_wire_run_plays_the_drive_bit_for_bit_as_sim(tmp_path, drive):
    exp = _experiment(tmp_path, drive)
    sim = _piezoctl("sim", str(exp), "--out", "sim", cwd=tmp_path)
    assert sim.returncode == 0, sim.stderr
    want = read_log(tmp_path / "sim" / "log.csv")
    # the drive is not 0 V over the run (drive_frf_target plays 0.4 V: the front end's range)
    assert np.max(np.abs(want["u"])) > 0.2
    with emulator("--serial", "pty", exp=str(exp), idle=30.0) as (_, line):
        pty = next(w for w in line if w.startswith("/dev/"))
        for loop in ("c", "python"):
            run = _piezoctl("run", str(exp), "--transport", f"serial:{pty}", "--loop", loop,
                            "--out", f"run_{loop}", cwd=tmp_path)
            assert run.returncode == 0, (loop, run.stdout, run.stderr)
            got = read_log(tmp_path / f"run_{loop}" / "log.csv")
            assert got["u"].size == want["u"].size
            np.testing.assert_array_equal(got["u"], want["u"], err_msg=loop)
            np.testing.assert_array_equal(got["u_unsat"], want["u_unsat"], err_msg=loop)
            # the bench moved with it (float32 on the wire: not bit for bit)
            assert np.max(np.abs(got["y"])) > 0.5 * np.max(np.abs(want["y"])) > 0.0
    run = _piezoctl("run", str(exp), "--transport", "inproc", "--out", "inproc", cwd=tmp_path)
    assert run.returncode == 0, run.stderr
    np.testing.assert_array_equal(read_log(tmp_path / "inproc" / "log.csv")["u"], want["u"])


def test_realtime_c_loop_plays_sample_k_of_the_drive(tmp_path):
    """Real time (bench on the wall clock): whichever samples the loop acted on, the u it
    logged at sample k is the drive at k Ts clipped, as sim plays it (no timing asserted)."""
    exp = _experiment(tmp_path, "drive_chirp")
    with emulator("--serial", "pty", "--clock", "realtime", exp=str(exp), idle=30.0) as (_, line):
        pty = next(w for w in line if w.startswith("/dev/"))
        # a pty has no baud rate: spell a link that carries 10 kHz (docs/realtime.md)
        run = _piezoctl("run", str(exp), "--transport", f"serial:{pty}@4000000",
                        "--clock", "realtime", "--loop", "c", "--out", "rt", cwd=tmp_path)
    got = read_log(tmp_path / "rt" / "log.csv")
    assert got["u"].size > 100, (run.returncode, run.stdout, run.stderr)
    e = Experiment.load(str(exp))
    w = drive_series(build_controller(e), e.n_steps)
    k = np.rint(got["t"] / e.Ts).astype(int)
    np.testing.assert_array_equal(got["u_unsat"], w[k])
    np.testing.assert_array_equal(got["u"], np.clip(w[k], -80.0, 80.0))
    assert np.max(np.abs(got["u"])) > 1.0


def test_remote_stepper_with_a_drive_is_refused_up_front(tmp_path):
    """A remote stepper runs its own law: a drive would not be played, so the run is
    refused before the link is used (exit 2 in the CLI)."""
    from piezoctl.engines.runner import run_experiment

    class Stepper:
        name, u_limit = "fake", 80.0

        def step(self, *a):  # pragma: no cover - never reached
            raise AssertionError("stepped")

        def close(self) -> None:
            pass

    class Link:
        name = "fake"

    e = Experiment.load(str(_experiment(tmp_path, "drive_chirp")))
    with pytest.raises(ValueError, match="open-loop drive"):
        run_experiment(e, Link(), tmp_path / "out", "paper_kalman", remote=Stepper())
    assert not (tmp_path / "out").exists()


def test_c_loop_rejects_a_drive_on_a_feedback_kind():
    """pz_rtloop_init: a drive is only for PZ_LAW_NONE, with u_limit > 0."""
    from piezoctl.laws.controller import backend

    b = backend("f64")
    ffi, lib = b.ffi, b.lib
    ref = ffi.new("double[]", [0.0, 0.0])
    drive = ffi.new("double[]", [1.0, 2.0])
    obs = ffi.new("char[]", 4096)  # any non-NULL pointer: init only checks it is set
    ring = ffi.new("pz_rtloop_sample_t[]", 4)
    loop = ffi.new("pz_rtloop_t *")
    cfg = ffi.new("pz_rtloop_config_t *")
    lib.pz_rtloop_config_default(cfg)
    cfg.fd, cfg.n_steps, cfg.ref, cfg.obs = 0, 2, ref, ffi.cast("pz_observer_t *", obs)
    cfg.drive, cfg.u_limit = drive, 80.0
    assert lib.pz_rtloop_init(loop, cfg, ring, 4) == lib.PZ_OK
    cfg.u_limit = 0.0
    assert lib.pz_rtloop_init(loop, cfg, ring, 4) != lib.PZ_OK
    cfg.u_limit, cfg.ctrl_kind, cfg.ctrl = 80.0, lib.pz_law_kind(b"lqr"), ffi.cast("void *", obs)
    assert lib.pz_rtloop_init(loop, cfg, ring, 4) != lib.PZ_OK


@pytest.mark.parametrize("argv", [
    ["target", "run", "identify_chirp", "--port", "socket://127.0.0.1:1"],
    ["run", "identify_chirp", "--transport", "inproc", "--remote",
     "firmware:socket://127.0.0.1:1"],
])
def test_firmware_paths_refuse_a_drive_before_the_port(tmp_path, argv):
    """The firmware servo runs the ICSMC: a drive on it would be 0 V, so `target run` and
    `run --remote` refuse it in one line with exit 2 before any port is opened (nothing
    listens on port 1: a connect would be exit 3)."""
    r = subprocess.run([str(BIN / "piezoctl"), *argv], cwd=tmp_path, capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 2, (r.stdout, r.stderr)
    err = r.stderr.strip().splitlines()
    assert len(err) == 1 and "kind open_loop" in err[0] and "drive_chirp.toml" in err[0], err
    assert not any(tmp_path.iterdir())  # nothing written
