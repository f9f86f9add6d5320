"""The law's filter stage on its command (issue 22.3): a controller preset's [filter] runs in
C in the batch engine (host_py/csrc/pz_batch.c) and in the Python loop (CController), the
same numbers bit for bit; design --notch-from places the notches from a measured frf.csv;
the C real-time loop runs it too (tests/host/test_filter_c_loop.py)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from piezoctl.analysis.frf import FrfResult, model_response
from piezoctl.laws.controller import load_controller
from piezoctl.laws.filters import chain_response
from piezoctl.logs.frf_csv import write_frf_csv
from piezoctl.logs.recorder import read_log
from piezoctl_core.config import ConfigError, config_dir
from piezoctl_emulator.presets import load_plant

ROOT = Path(__file__).resolve().parents[2]
ENV = {**os.environ, "MPLBACKEND": "Agg"}


def _cli(*args: str, timeout: float = 600) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "piezoctl.cli", *args], cwd=ROOT, env=ENV,
                          capture_output=True, text=True, timeout=timeout)


def test_filter_stage_c_engine_equals_python_loop(tmp_path):
    logs = {}
    for engine in ("c", "python"):
        out = tmp_path / engine
        p = _cli("sim", "track_sine_1hz_strong", "--set", "experiment.plant=paper_strong_3modes",
                 "--set", "experiment.controller=icsmc_bench_strong_ff_notch",
                 "--set", "experiment.duration=0.5", "--engine", engine, "--out", str(out), "-q")
        assert p.returncode == 0, p.stderr
        logs[engine] = read_log(out / "log.csv")
    for col in ("y", "u", "u_unsat", "q", "Q", "status"):
        assert np.array_equal(logs["c"][col], logs["python"][col]), col
    out = tmp_path / "plain"
    p = _cli("sim", "track_sine_1hz_strong", "--set", "experiment.plant=paper_strong_3modes",
             "--set", "experiment.duration=0.5", "--out", str(out), "-q")
    assert p.returncode == 0, p.stderr
    plain = read_log(out / "log.csv")
    assert np.max(np.abs(plain["u"] - logs["c"]["u"])) > 1e-4  # the stage is in the loop


def test_filter_stage_output_is_the_chain_of_the_laws_command():
    ctrl = load_controller("icsmc_bench_strong_ff_notch", 1e-4)
    bare = load_controller("icsmc_bench_strong_ff", 1e-4)
    assert bare.u_filter is None and len(ctrl.u_filter) == 2
    f0 = [226.539, 631.316]
    for f, sec in zip(f0, ctrl.u_filter, strict=True):
        assert 20 * np.log10(abs(chain_response([sec], [f], 1e4)[0])) == pytest.approx(-40, abs=0.5)
    from piezoctl.laws.filters import BiquadChain

    chain = BiquadChain(ctrl.u_filter, ctrl.precision)
    rng = np.random.default_rng(0)
    for _ in range(200):
        x = (rng.normal(0, 1e-6), rng.normal(0, 1e-3), rng.normal(0, 1e-7), rng.normal(0, 1e-5))
        rd = (0.0, 0.0, 0.0, 0.0)
        a, b = ctrl.step_ff(x, 1e-6, rd), bare.step_ff(x, 1e-6, rd)
        y, _ = chain.step(b.u)
        assert a.u == max(min(y, ctrl.params.u_limit), -ctrl.params.u_limit)


def test_filter_table_is_validated(tmp_path):
    base = (config_dir() / "controllers" / "icsmc_bench_strong_ff.toml").read_text()
    base = base.replace('nominal_plant = "paper_strong"',
                        f'nominal_plant = "{config_dir() / "plants" / "paper_strong.toml"}"')
    for table, field in (("[filter]\nnotch_hz = [200.0]\nnotch_q = 3\n", "filter.notch_q"),
                         ("[filter]\nnotch_hz = [6000.0]\n", "filter.notch_hz[0]"),
                         ("[filter]\nnotch_hz = [200.0, 300.0]\nnotch_width_hz = [20.0]\n",
                          "filter.notch_width_hz")):
        p = tmp_path / "c.toml"
        p.write_text(base + "\n" + table)
        with pytest.raises(ConfigError) as exc:
            load_controller(p, 1e-4)
        assert exc.value.field == field, str(exc.value)


def test_design_notch_from_a_measured_frf(tmp_path):
    params, hyst = load_plant("paper_strong_3modes")
    f = np.arange(2.0, 700.0, 0.5)
    tip, q = model_response(params, hyst, f, 1e-4)
    one = np.ones_like(f)
    write_frf_csv(tmp_path / "frf.csv", FrfResult(f, tip, q, one, one, 11, 3, 2.0))
    out = tmp_path / "icsmc_notch.toml"
    p = _cli("design", "--plant", "paper_strong", "--poles", "-4,-80,-1500,-2000", "--force",
             "--notch-from", str(tmp_path / "frf.csv"), "--out", str(out))
    assert p.returncode == 0, p.stderr
    assert "notch 226.5" in p.stdout and "notch 631.3" in p.stdout
    ctrl = load_controller(out, 1e-4)
    assert len(ctrl.u_filter) == 2
    p = _cli("design", "--plant", "paper_strong", "--poles", "-4,-80,-1500,-2000",
             "--notch-from", str(tmp_path / "missing.csv"))
    assert p.returncode == 2 and "--notch-from" in p.stderr and "no such file" in p.stderr


def test_c_realtime_loop_takes_the_filter_stage_only_with_a_law_and_a_limit():
    """The C loop runs the stage (tests/host/test_filter_c_loop.py); pz_rtloop_init refuses
    it on the open loop or without a positive limit."""
    ctrl = load_controller("icsmc_bench_strong_ff_notch", 1e-4)
    ffi, lib = ctrl.ffi, ctrl.lib
    ref = ffi.new("double[]", [0.0, 0.0])
    obs = ffi.new("char[]", 4096)  # any non-NULL pointer: init only checks it is set
    ring = ffi.new("pz_rtloop_sample_t[]", 4)
    loop = ffi.new("pz_rtloop_t *")
    cfg = ffi.new("pz_rtloop_config_t *")
    lib.pz_rtloop_config_default(cfg)
    cfg.fd, cfg.n_steps, cfg.ref, cfg.obs = 0, 2, ref, ffi.cast("pz_observer_t *", obs)
    cfg.ctrl_kind, cfg.ctrl = lib.pz_law_kind(b"icsmc_ff"), ffi.cast("void *", ctrl._inst)
    cfg.filt_u, cfg.filt_limit = ctrl._filt._f, 80.0
    assert lib.pz_rtloop_init(loop, cfg, ring, 4) == lib.PZ_OK
    cfg.filt_limit = 0.0
    assert lib.pz_rtloop_init(loop, cfg, ring, 4) != lib.PZ_OK
    cfg.filt_limit, cfg.ctrl_kind, cfg.ctrl = 80.0, lib.PZ_LAW_NONE, ffi.NULL
    assert lib.pz_rtloop_init(loop, cfg, ring, 4) != lib.PZ_OK


def test_target_takes_a_filter_stage_and_remote_refuses_it(tmp_path):
    """The servo runs the stage (tests/firmware/test_filter_qemu.py): `target run` gets to
    the port (nothing listens: exit 3); `run --remote` refuses the preset in one line."""
    base = (config_dir() / "controllers" / "icsmc_auto_strong.toml").read_text()
    base = base.replace('nominal_plant = "paper_strong"',
                        f'nominal_plant = "{config_dir() / "plants" / "paper_strong.toml"}"')
    p = tmp_path / "icsmc_notch.toml"
    p.write_text(base + "\n[filter]\nnotch_hz = [226.5]\n")
    r = _cli("target", "run", "track_sine_1hz_strong", "--set", f"experiment.controller={p}",
             "--port", "socket://127.0.0.1:9", "--out", str(tmp_path / "t"), timeout=120)
    assert r.returncode == 3 and "filter" not in r.stderr, r.stderr
    r = _cli("run", "track_sine_1hz_strong", "--set", f"experiment.controller={p}",
             "--transport", "inproc", "--remote", "firmware:socket://127.0.0.1:9",
             "--out", str(tmp_path / "r"), timeout=120)
    assert r.returncode == 2, r.stderr
    assert "field filter" in r.stderr and "co-processor does not run" in r.stderr
