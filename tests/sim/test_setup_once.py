"""One resolved setup, built once (issue 19.1): ``piezoctl sim`` builds the controller once,
loads the plant once and writes metrics.json once; ``piezoctl run --transport inproc`` too
(its second plant is the emulated bench's own, the far side of the wire). On 5d8412b sim
built the controller 5 times, loaded the plant twice and wrote metrics.json 3 times."""

from __future__ import annotations

import importlib
import json
import pathlib
import sys
from collections import Counter

import pytest
from piezoctl.cli import main

#: Each builder and its homes (the first that imports; piezoctl.controller before laws/).
BUILDERS = {"load_controller": ("piezoctl.laws.controller", "piezoctl.controller"),
            "load_plant": ("piezoctl_emulator.presets",)}
#: Modules an engine or a command may hold a builder from (imported first, so every name
#: bound to a builder is found and counted).
MODULES = ("piezoctl.engines.sim", "piezoctl.engines.runner", "piezoctl.engines.remote",
           "piezoctl.engines.servo_reference", "piezoctl.engines.target", "piezoctl.preflight",
           "piezoctl.setup", "piezoctl.commands.sim", "piezoctl.commands.run",
           "piezoctl.observer", "piezoctl_emulator.bench")


def _first(homes: tuple[str, ...]) -> str:
    for h in homes:
        try:
            importlib.import_module(h)
            return h
        except ImportError:
            continue
    raise ImportError(homes)


@pytest.fixture
def counts(monkeypatch):
    seen: Counter = Counter()
    for m in MODULES:
        try:
            importlib.import_module(m)
        except ImportError:  # a module of another revision (the test also runs on 5d8412b)
            pass
    for name, homes in BUILDERS.items():
        orig = getattr(importlib.import_module(_first(homes)), name)

        def counted(*a, _orig=orig, _name=name, **k):
            seen[_name] += 1
            return _orig(*a, **k)

        for mod in list(sys.modules.values()):
            for attr, v in list(getattr(mod, "__dict__", {}).items()):
                if v is orig:
                    monkeypatch.setattr(mod, attr, counted)
    write_text = pathlib.Path.write_text

    def counted_write(self, *a, **k):
        if self.name == "metrics.json":
            seen["metrics.json"] += 1
        return write_text(self, *a, **k)

    monkeypatch.setattr(pathlib.Path, "write_text", counted_write)
    return seen


@pytest.mark.parametrize("experiment", ["paper_step_disturbance",
                                        "paper_step_disturbance_observer"])
def test_sim_builds_the_controller_once(tmp_path, counts, experiment):
    out = tmp_path / "out"
    assert main(["sim", experiment, "--duration", "0.05", "--out", str(out), "-q"]) == 0
    assert dict(counts) == {"load_controller": 1, "load_plant": 1, "metrics.json": 1}
    m = json.loads((out / "metrics.json").read_text())
    # the one write holds what three writes held before: meta, figures, overrides, verdict
    assert m["overrides"] == {"experiment.duration": 0.05}
    assert m["verdict"] == "ok" and m["verdict_exit_code"] == 0
    assert list(m)[:3] == ["experiment", "source", "plant"] and "u_noise_V" in m


def test_run_inproc_builds_the_controller_once(tmp_path, counts):
    out = tmp_path / "run"
    code = main(["run", "paper_step_disturbance", "--transport", "inproc", "--duration",
                 "0.02", "--out", str(out), "-q"])
    assert counts["load_controller"] == 1 and counts["metrics.json"] == 1
    assert counts["load_plant"] == 2  # the setup's, and the emulated bench's own
    m = json.loads((out / "metrics.json").read_text())
    assert m["exit_code"] == 0 and m["verdict_exit_code"] == code  # 0.02 s: noisy, exit 10
    assert m["overrides"] == {"experiment.duration": 0.02} and "u_noise_V" in m


def test_one_result_type(tmp_path):
    """sim, run and the target (and the API) return the same RunResult."""
    from piezoctl.engines import runner, sim, target
    from piezoctl.engines.result import RunResult
    from piezoctl.setup import resolve

    setup = resolve("paper_step_disturbance", {"experiment.duration": 0.05})
    res = sim.simulate(setup)
    assert isinstance(res, RunResult) and res.verdict.kind == "ok"
    assert res.meta["engine"] == "c" and res.steps == setup.experiment.n_steps
    hints = {f.__name__: f.__annotations__["return"] for f in
             (sim.simulate, runner.run_experiment, target.run_on_target)}
    assert set(hints.values()) == {"RunResult"}
    with pytest.raises(ValueError, match="a Setup names its law"):
        sim.simulate(setup, plant=(setup.plant, setup.hysteresis))
