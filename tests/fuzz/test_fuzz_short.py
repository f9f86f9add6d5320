"""The fuzzers' short budget in the test suite: >= 100,000 inputs per C build (ASan +
UBSan) and 100,000 Python inputs, no defect. `make fuzz` runs the long budget.

Skipped only if clang is missing AND PIEZOCTL_REQUIRE_ARM is unset (CI sets it, and
.ci/run installs clang-14 + libclang-rt-14-dev).
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
import run_fuzz  # noqa: E402

RUNS = 100_000

_missing = run_fuzz.clang() is None
if _missing and not os.environ.get("PIEZOCTL_REQUIRE_ARM"):
    pytest.skip("clang (libFuzzer) not installed", allow_module_level=True)


@pytest.fixture(scope="module")
def binaries(tmp_path_factory):
    assert not _missing, "PIEZOCTL_REQUIRE_ARM is set but clang is missing"
    return run_fuzz.build(tmp_path_factory.mktemp("fuzzbuild"))


@pytest.mark.parametrize("prec", ["f64", "f32"])
def test_c_fuzz_short_budget_finds_no_defect(binaries, prec, tmp_path):
    n, defects, tail = run_fuzz.run_c(binaries[prec], RUNS, tmp_path)
    assert n >= RUNS, tail
    assert defects == 0, tail


def test_python_fuzz_short_budget_finds_no_defect():
    import fuzz_py

    fz = fuzz_py.run(RUNS, seed=1)
    assert fz.inputs == RUNS
    assert fz._bench is not None and fz._bench.counters["commands"] > 0  # it got that far
    assert not fz.defects, fz.defects[:3]
