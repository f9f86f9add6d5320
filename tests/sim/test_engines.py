"""The C engine (piezoctl.engines.batch: the whole loop in C) against the Python reference loop.

The C loop keeps the Python loop's order of operations and its double -> pz_real
conversions, and the C plant rounds like the Python plant (tests/emulator/test_cplant.py),
so the logs must agree to the last bit in every column except the wall-clock ones.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from piezoctl.engines.sim import simulate
from piezoctl.logs.recorder import COLUMNS, read_log
from piezoctl_core.experiment import Experiment, Reference

WALL = ("t_wall", "latency")


def _short(name: str, **changes) -> Experiment:
    exp = Experiment.load(name)
    dist = dict(exp.disturbance)
    if dist.get("kind") == "step":
        dist["t0"] = 0.25
    return replace(exp, duration=0.4, disturbance=dist, **changes)


def _assert_same(a, b) -> None:
    for c in COLUMNS:
        if c in WALL:
            continue
        np.testing.assert_array_equal(a.log[c], b.log[c], err_msg=c)
    assert a.metrics == b.metrics


@pytest.mark.parametrize(("name", "changes"), [
    ("paper_step_disturbance", {}),
    ("paper_step_disturbance", {"precision": "f32"}),
    ("paper_step_disturbance_observer", {}),
    ("paper_step_disturbance_observer", {"precision": "f32"}),
    ("fig09_csmc_step_disturbance", {}),
    ("fig11_12_ivsc", {}),
    ("hysteresis_strong_lqr", {}),
    ("fig13_square_gaussian_icsmc", {}),
    ("sine_icsmc_paper", {}),
    ("fig15_initial_velocity_uncontrolled", {}),
])
def test_c_engine_log_equals_python_engine(name, changes):
    exp = _short(name, **changes)
    a = simulate(exp, engine="c")
    b = simulate(exp, engine="python")
    assert a.log["u"].size == exp.n_steps
    assert np.max(np.abs(a.log["u"])) > 0 or exp.controller.startswith("open")
    _assert_same(a, b)


def test_c_engine_observer_perturbation_equals_python():
    exp = _short("paper_step_disturbance_observer")
    rng = np.random.default_rng(1)
    noise = rng.normal(0.0, 1.0, (exp.n_steps, 3)) * np.array([1e-9, 1e-10, 1e-8])

    def perturb(k: int) -> tuple[float, float, float]:
        return tuple(noise[k])

    a = simulate(exp, engine="c", perturb=perturb)
    b = simulate(exp, engine="python", perturb=perturb)
    _assert_same(a, b)
    assert a.metrics["observer_rms_error_q"] > 0


def test_log_files_equal_and_written_in_chunks(tmp_path, monkeypatch):
    exp = replace(_short("paper_step_disturbance"), duration=1.2,
                  reference=Reference(kind="square", amplitude=5e-6, t0=0.05, frequency=3.0))
    simulate(exp, tmp_path / "c", engine="c")
    simulate(exp, tmp_path / "py", engine="python")
    text = {e: [line.split(",")[:14] for line in (tmp_path / e / "log.csv").read_text()
                .splitlines()] for e in ("c", "py")}
    assert text["c"] == text["py"]  # the same characters, not only the same numbers
    assert read_log(tmp_path / "c" / "log.csv")["t"].size == exp.n_steps

    # a run that dies mid-way keeps the chunks it finished in log.csv
    import piezoctl.engines.sim as sim

    def boom(self, done):
        if done > 0:
            raise KeyboardInterrupt

    monkeypatch.setattr(sim.Progress, "update", boom)
    with pytest.raises(KeyboardInterrupt):
        simulate(exp, tmp_path / "crash", engine="c")
    kept = read_log(tmp_path / "crash" / "log.csv")
    assert 0 < kept["t"].size < exp.n_steps
    np.testing.assert_array_equal(kept["u"], read_log(tmp_path / "c" / "log.csv")["u"][
        : kept["t"].size])


def test_engine_is_checked():
    with pytest.raises(ValueError, match="engine"):
        simulate(_short("paper_step_disturbance"), engine="fortran")
