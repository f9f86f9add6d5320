"""controller_c compiles warning-free for a Cortex-M4F (-Wall -Wextra -Werror)."""

from __future__ import annotations

import os
import shutil
import subprocess

import pytest

NEED = bool(os.environ.get("PIEZOCTL_REQUIRE_ARM"))


def test_arm_build_warning_free(repo_root, tmp_path):
    if shutil.which("arm-none-eabi-gcc") is None:
        if NEED:
            pytest.fail("arm-none-eabi-gcc is required (PIEZOCTL_REQUIRE_ARM is set)")
        pytest.skip("arm-none-eabi-gcc not installed")
    res = subprocess.run(["make", "-C", str(repo_root / "controller_c"), "arm",
                          f"BUILD={tmp_path}"], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    assert "warning:" not in res.stderr.lower() and "error:" not in res.stderr.lower()
    assert "-mfpu=fpv4-sp-d16" in res.stdout and "-Werror" in res.stdout
    assert "(TOTALS)" in res.stdout


def test_host_builds_warning_free_both_precisions(repo_root, tmp_path):
    res = subprocess.run(["make", "-C", str(repo_root / "controller_c"), "host",
                          f"BUILD={tmp_path}"], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    assert (tmp_path / "host" / "libpiezoctl_f32.a").exists()
    assert (tmp_path / "host" / "libpiezoctl_f64.a").exists()
