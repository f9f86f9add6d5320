"""docs/identification.md "On a bench, step by step" runs as written (issue 18, points 9
and 10): the ``sh`` block's commands, in order, in a fresh folder, against the emulated
realistic bench. On 6cf3520 ``identify_chirp`` stopped with a SENSOR_RANGE fault at
12.7 s (5 V: 0.67 mm at the tip against the ±0.5 mm sensor) and ``design`` without
``--auto`` exited 1; the shipped identification presets now stay inside the realistic
bench's ranges, identify finds nothing to warn about, and design + robust exit 0."""

from __future__ import annotations

import json
import re
import shlex
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from piezoctl.engines.runner import CHARGE_RANGE_C, CURRENT_RANGE_A
from piezoctl.logs.recorder import read_log
from piezoctl_emulator.devices import DeviceConfig

ROOT = Path(__file__).resolve().parents[2]
BIN = Path(sys.executable).parent


def doc_commands() -> list[list[str]]:
    """The ``sh`` block of the step-by-step section, one argv per command line."""
    text = (ROOT / "docs" / "identification.md").read_text()
    section = text.split("## On a bench, step by step", 1)[1]
    block = re.search(r"```sh\n(.*?)```", section, re.S)
    assert block is not None, "no sh block in the step-by-step section"
    cmds = [shlex.split(line, comments=True) for line in block.group(1).splitlines()]
    return [c for c in cmds if c]


def _run(argv: list[str], cwd: Path) -> subprocess.CompletedProcess:
    assert argv[0] == "piezoctl", argv
    return subprocess.run([str(BIN / "piezoctl"), *argv[1:]], cwd=cwd, capture_output=True,
                          text=True, timeout=300)


@pytest.fixture(scope="module")
def steps(tmp_path_factory) -> tuple[Path, list[list[str]]]:
    """The folder the block runs in and its commands (the bench runs done)."""
    cwd = tmp_path_factory.mktemp("doc")
    cmds = doc_commands()
    assert [c[1] for c in cmds] == ["run", "run", "run", "identify", "design", "robust"]
    for argv in cmds[:3]:
        r = _run(argv, cwd)
        assert r.returncode == 0, (argv, r.stdout, r.stderr)
    return cwd, cmds


def test_identification_presets_stay_inside_the_realistic_bench(steps):
    """Every shipped identify_* experiment is run by the block on --bench realistic, ends
    exit 0 and keeps its tip within 60 % of the sensor range, charge and current within
    the host's plausibility limits."""
    cwd, cmds = steps
    shipped = {p.stem for p in (ROOT / "config" / "experiments").glob("identify_*.toml")}
    assert {c[2] for c in cmds[:3]} == shipped
    rng = DeviceConfig.realistic().sensor_range_m
    for argv in cmds[:3]:
        assert "--bench" in argv and argv[argv.index("--bench") + 1] == "realistic"
        log = read_log(cwd / argv[argv.index("--out") + 1] / "log.csv")
        exp = argv[2]
        assert log["t"].size == {"identify_chirp": 200_000, "identify_hysteresis": 160_000,
                                 "identify_multisine": 40_000}[exp]
        assert np.max(np.abs(log["y"])) < 0.6 * rng, exp
        assert np.max(np.abs(log["Q"])) < 0.5 * CHARGE_RANGE_C, exp
        assert np.max(np.abs(log["Qdot"])) < 0.5 * CURRENT_RANGE_A, exp
        assert np.max(np.abs(log["u"])) > 1.0, exp  # the drive was played


@pytest.fixture(scope="module")
def identified(steps) -> tuple[Path, list[list[str]], subprocess.CompletedProcess]:
    cwd, cmds = steps
    r = _run(cmds[3], cwd)
    assert r.returncode == 0, (r.stdout, r.stderr)
    return cwd, cmds, r


def test_identify_as_written_warns_nothing_and_validates(identified):
    cwd, _, r = identified
    assert "warning" not in r.stdout
    assert re.search(r"^validation fit y 9\d\.\d\d %  Q 9\d\.\d\d %  on run_multisine/log.csv "
                     r"\(held out\)$", r.stdout, re.M), r.stdout
    summary = json.loads((cwd / "ident" / "identify.json").read_text())
    assert summary["warnings"] == []
    assert summary["validation"]["held_out"] is True
    assert summary["validation"]["fit_y"] >= 95.0 and summary["validation"]["fit_Q"] >= 95.0
    md = (cwd / "ident" / "identify.md").read_text()
    assert "## Warnings: what the data cannot identify" in md and "\n- " not in md.split(
        "## Warnings", 1)[1].split("MRC elements", 1)[0]
    # the quality the doc states: within 1 % of the paper plant (calibration errors 0.5 %)
    from tests.identification.drives import true_combinations

    for k, want in true_combinations("paper").items():
        assert summary["combinations"][k]["value"] == pytest.approx(want, rel=0.01), k


def test_design_and_robust_as_written_exit_0(identified):
    cwd, cmds, _ = identified
    for argv in cmds[4:]:
        r = _run(argv, cwd)
        assert r.returncode == 0, (argv, r.stdout, r.stderr)
    assert (cwd / "my_ctrl.toml").is_file()
