"""``piezoctl serve --target PORT``'s refusals before any port is opened (the served
servo itself: tests/firmware/test_serve_target_qemu.py): one line naming the option, exit
2; a value the files refuse is refused before the port is touched (the port here does
not exist: opening it would be exit 3, as ``target run``)."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PZ = str(ROOT / ".venv" / "bin" / "piezoctl")
NO_PORT = "/dev/pts/987654"


@pytest.mark.parametrize("argv, needle, code", [
    ([], "--transport: give --transport SPEC|inproc (a bench) or --target PORT", 2),
    (["--target", NO_PORT, "--bench", "realistic", "--seed", "1"],
     "--bench: does not apply to --target (the servo's loop is paced by its own front "
     "end); nor do --seed", 2),
    (["--target", NO_PORT, "--set", "reference.amplitude=3e-5"],
     "beyond the target front end's tip range", 2),  # validated before the port
])
def test_serve_target_refusals(tmp_path, argv, needle, code):
    r = subprocess.run([PZ, "serve", "paper_step_disturbance", "--out", str(tmp_path / "o"),
                        *argv], capture_output=True, text=True, timeout=60,
                       env={**os.environ, "PYTHONWARNINGS": "ignore"})
    assert r.returncode == code, r.stderr
    assert needle in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert "Traceback" not in r.stderr
