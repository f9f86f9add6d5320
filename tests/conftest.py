"""Shared fixtures. The repository root is put on sys.path so tests can import the
independent reference implementations in tests/reference/."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))


@pytest.fixture(scope="session")
def repo_root() -> Path:
    return ROOT


@pytest.fixture(scope="session")
def paper_params():
    from piezoctl.laws.controller import IcsmcParams

    return IcsmcParams.from_toml("icsmc_paper", Ts=1e-4)
