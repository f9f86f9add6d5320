"""The one table of control laws (controller_c/include/pz/pz_laws.h, piezoctl.laws.LAWS):
the PID added through it closes the loop in `piezoctl sim` (C batch engine = Python
reference loop, bit for bit) and on the realistic bench through the observer (`piezoctl
run --transport inproc --bench realistic`); a kind unknown to the table is one clear line;
the two tables agree; a law kind is named in few files."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from piezoctl import _pz_f64
from piezoctl.laws import LAWS, law
from piezoctl_core.config import ConfigError

ROOT = Path(__file__).resolve().parents[2]
EXP = ROOT / "config" / "experiments"


def _cli(*args: str, timeout: float = 600) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "piezoctl.cli", *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=timeout)


def _log(d: Path) -> np.ndarray:  # t_wall, latency (wall clock) aside
    return np.genfromtxt(d / "log.csv", delimiter=",", skip_header=1)[:, :14]


def test_pid_closes_the_loop_in_sim(tmp_path):
    """paper_step_disturbance with pid_paper: settles (final error < 1 nm), rms error 1.30
    um, peak 9.25 V; the C batch loop through the law table equals the Python loop."""
    runs = {}
    for engine in ("c", "python"):
        p = _cli("sim", str(EXP / "paper_step_disturbance.toml"), "--set",
                 "experiment.controller=pid_paper", "--engine", engine, "--out",
                 str(tmp_path / engine), "-q")
        assert p.returncode == 0, p.stderr
        runs[engine] = _log(tmp_path / engine)
    np.testing.assert_array_equal(runs["c"], runs["python"])
    m = json.loads((tmp_path / "c" / "metrics.json").read_text())
    assert abs(m["final_error_m"]) < 1e-9
    assert 1.2e-6 < m["rms_error_m"] < 1.4e-6
    assert 9.0 < m["peak_abs_u_V"] < 9.5


def test_pid_on_the_realistic_bench_through_the_observer(tmp_path):
    """paper_step_disturbance_observer on the realistic bench (noise, quantisation,
    amplifier) in lockstep: the same step response as on the ideal bench (rms 1.30 um,
    peak 9.23 V), final error < 1 nm, the tip-only law's u noise far below the limit."""
    p = _cli("run", str(EXP / "paper_step_disturbance_observer.toml"), "--transport",
             "inproc", "--bench", "realistic", "--set", "experiment.controller=pid_paper",
             "--out", str(tmp_path / "real"), "-q")
    assert p.returncode == 0, p.stderr
    m = json.loads((tmp_path / "real" / "metrics.json").read_text())
    assert abs(m["final_error_m"]) < 1e-9
    assert 1.2e-6 < m["rms_error_m"] < 1.4e-6
    assert 9.0 < m["peak_abs_u_V"] < 9.5


def test_a_kind_unknown_to_the_table_is_one_line(tmp_path):
    ctl = tmp_path / "bogus.toml"
    ctl.write_text('[controller]\nkind = "bogus"\nname = "bogus"\nnominal_plant = "paper"\n')
    exp = tmp_path / "exp.toml"
    exp.write_text((EXP / "paper_step_disturbance.toml").read_text()
                   .replace('controller = "icsmc_paper"', f'controller = "{ctl}"'))
    p = _cli("sim", str(exp), "--out", str(tmp_path / "out"))
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "bogus" in lines[0] and str(ctl) in lines[0], p.stderr
    assert "Traceback" not in p.stderr
    with pytest.raises(ConfigError, match="'bogus' is not in the law table") as e:
        law("bogus")
    assert "\n" not in str(e.value)
    # C: an id not in PZ_LAWS is no law (0 V), refused by init and by the batch engine
    ffi, lib = _pz_f64.ffi, _pz_f64.lib
    assert lib.pz_law_kind(b"bogus") == lib.PZ_LAW_NONE and not lib.pz_law_known(99)
    out = ffi.new("pz_ctrl_output_t *", {"u": 1.0, "status": 7})
    assert lib.pz_law_step(99, ffi.NULL, ffi.new("pz_ctrl_input_t *"), ffi.NULL, out) == 0
    assert out.u == 0.0 and out.status == 0
    assert lib.pz_law_init(99, ffi.NULL, ffi.NULL) == lib.PZ_FAULT_PARAM
    b = ffi.new("pz_batch_t *")
    b.kind, b.ctrl, b.n = 99, ffi.cast("void *", out), 1
    assert lib.pz_batch_run(b, 1) == 0


def test_the_registry_and_the_c_table_agree():
    lib = _pz_f64.lib
    c_laws = {ffi_str(lib.pz_law_name(k)) for k in range(64) if lib.pz_law_known(k)}
    py_laws = {k for k, v in LAWS.items() if v.params_cls is not None}
    assert c_laws == py_laws == {"icsmc", "icsmc_ff", "csmc", "ivsc", "lqr", "pid"}
    for name in py_laws:
        k = lib.pz_law_kind(name.encode())
        assert ffi_str(lib.pz_law_name(k)) == name
        assert LAWS[name].c_type == f"pz_{name}_params_t"
        assert bool(lib.pz_law_takes_ff(k)) == (name == "icsmc_ff")


def ffi_str(p) -> str:
    return _pz_f64.ffi.string(p).decode()


def _naming(pattern: str, roots: list[str], exts: tuple[str, ...]) -> set[str]:
    rx = re.compile(rf"(^|[^a-zA-Z]){pattern}([^a-zA-Z]|$)", re.IGNORECASE)
    return {str(f.relative_to(ROOT)) for r in roots for f in (ROOT / r).rglob("*")
            if f.suffix in exts and "build" not in f.parts and rx.search(f.read_text())}


def test_a_law_is_named_in_its_own_files_and_the_tables():
    """Adding the PID took its C file and header, one line in the C table, its Python
    module and one line in the registry: no engine names it (nor any other law)."""
    c = _naming("pid", ["controller_c", "host_py/csrc"], (".c", ".h"))
    assert c == {"controller_c/src/pz_pid.c", "controller_c/include/pz/pz_pid.h",
                 "controller_c/include/pz/pz_laws.h"}
    # Python: the law's names (the word "pid" is also a process id elsewhere)
    law_names = re.compile(r"\bPid(Params)?\b|[\"']pid[\"'](?!\s*:)|laws\.pid\b|pz_pid")
    py = {str(f.relative_to(ROOT)) for f in (ROOT / "host_py/src/piezoctl").rglob("*.py")
          if law_names.search(f.read_text())}
    assert py == {"host_py/src/piezoctl/laws/__init__.py", "host_py/src/piezoctl/laws/pid.py"}
    engines = ["host_py/csrc/pz_batch.c", "host_py/csrc/pz_rtloop.c",
               "controller_c/firmware/servo.c", "host_py/src/piezoctl/engines/batch.py",
               "host_py/src/piezoctl/engines/rtloop.py"]
    for name in ("csmc", "ivsc", "lqr", "icsmc_ff", "pid"):
        rx = re.compile(rf"(^|[^a-zA-Z]){name}([^a-zA-Z]|$)", re.IGNORECASE)
        named = {e for e in engines if rx.search((ROOT / e).read_text())}
        assert named == ENGINES_NAMING.get(name, set()), name


#: Engines that still name a law, shrink-only: the firmware servo's feedforward mode
#: (FF_ENABLE, issue 21) pairs its ICSMC with icsmc_ff's model inverse by name.
ENGINES_NAMING = {"icsmc_ff": {"controller_c/firmware/servo.c"}}
