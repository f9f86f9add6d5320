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


def pytest_collection_modifyitems(config, items):
    """`make test` runs the suite on two pytest-xdist workers (``-n 2 --dist loadgroup``).
    A test file stays on one worker, so its module fixtures are built once; the firmware
    tests (QEMU, the cross-compiled images) all stay on one worker, so two QEMU runs and
    their front-end bridges never contend with each other. Without xdist the marks do
    nothing."""
    tests = ROOT / "tests"
    for item in items:
        rel = Path(str(item.fspath)).resolve().relative_to(tests)
        group = "firmware" if rel.parts[0] == "firmware" else rel.as_posix()
        item.add_marker(pytest.mark.xdist_group(group))
        if group == "firmware":
            # Guard for the first-samples stall (docs/firmware.md: a stack overflow into the
            # front-end decoder, fixed with a 4 KB stack): a run that still stops answering the
            # bridge is re-run once, for that error only, and pytest reports the rerun.
            item.add_marker(pytest.mark.flaky(reruns=1, only_rerun=[QEMU_STALL]))


#: The words of the QEMU lockstep stall (host side, bridge side).
QEMU_STALL = r"the target missed samples|the firmware missed sample"
