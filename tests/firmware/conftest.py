"""What the QEMU firmware tests share: one firmware build per set of make arguments."""

from __future__ import annotations

import sys
from collections.abc import Callable
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "controller_c" / "firmware" / "tools"))
import fwrun  # noqa: E402


@pytest.fixture(scope="session")
def firmware_build(tmp_path_factory) -> Callable[..., tuple[Path, str]]:
    """``firmware_build("RATE_HZ=10000")`` -> (build folder, make's output), built once.

    The test modules skip themselves when the ARM toolchain or QEMU is missing; with
    ``PIEZOCTL_REQUIRE_ARM`` set a missing tool fails here instead.
    """
    missing = fwrun.tools_missing()
    builds: dict[tuple[str, ...], tuple[Path, str]] = {}

    def build(*make_args: str) -> tuple[Path, str]:
        assert not missing, f"PIEZOCTL_REQUIRE_ARM is set but {missing} are missing"
        if make_args not in builds:
            out = tmp_path_factory.mktemp("fw")
            builds[make_args] = out, fwrun.make(out, *make_args)
        return builds[make_args]

    return build
