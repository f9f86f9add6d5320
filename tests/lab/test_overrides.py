"""--set / --rate / --duration: typed and validated like the file, recorded in
metrics.json; a wrong key or type is the config contract's one-line error, exit 2,
nothing written."""

from __future__ import annotations

import json

import pytest
from piezoctl.cli import main
from piezoctl.logs.recorder import read_log
from piezoctl_core.config import ConfigError
from piezoctl_core.experiment import Experiment
from piezoctl_core.overrides import apply_overrides, parse_override

EXP = "paper_step_disturbance"


def test_values_are_typed_like_toml():
    assert parse_override("experiment.rate_hz=5000") == ("experiment.rate_hz", 5000)
    assert parse_override("reference.amplitude=5e-6") == ("reference.amplitude", 5e-6)
    assert parse_override("reference.kind=sine") == ("reference.kind", "sine")
    assert parse_override('reference.kind="sine"') == ("reference.kind", "sine")
    assert parse_override("initial.x0=[0, 1e-3, 0, 0]") == ("initial.x0", [0, 1e-3, 0, 0])
    assert parse_override("experiment.controller_overrides.use_fhat=false")[1] is False
    data = apply_overrides({"a": {"b": 1}}, {"a.c": 2, "d.e": 3})
    assert data == {"a": {"b": 1, "c": 2}, "d": {"e": 3}}


def test_overrides_go_through_the_file_validation():
    exp = Experiment.load(EXP, {"experiment.rate_hz": 5000, "reference.kind": "sine",
                                "reference.frequency": 2.0})
    assert exp.rate_hz == 5000.0 and exp.reference.kind == "sine"
    assert exp.reference.frequency == 2.0
    with pytest.raises(ConfigError, match="field reference.frequency: missing"):
        Experiment.load(EXP, {"reference.kind": "sine"})


def test_set_rate_duration_change_the_run_and_are_recorded(tmp_path):
    out = tmp_path / "o"
    assert main(["sim", EXP, "--out", str(out), "-q", "--rate", "5000", "--duration", "0.2",
                 "--set", "reference.amplitude=5e-6"]) == 0
    log = read_log(out / "log.csv")
    assert log["t"].size == 1000 and log["t"][1] == pytest.approx(2e-4)
    assert max(log["r"]) == pytest.approx(5e-6)
    m = json.loads((out / "metrics.json").read_text())
    assert m["overrides"] == {"reference.amplitude": 5e-6, "experiment.rate_hz": 5000.0,
                              "experiment.duration": 0.2}
    assert m["rate_hz"] == 5000.0


@pytest.mark.parametrize("argv,needle", [
    (["--set", "experiment.rate=5000"], "field experiment.rate: unknown field (allowed:"),
    (["--set", "experiment.rate_hz=fast"], "field experiment.rate_hz: must be a number, got "
                                           "'fast'"),
    (["--set", "reference.kind=sqare"], "field reference.kind: 'sqare' is not one of step"),
    (["--set", "nosection.key=1"], "field nosection: unknown field"),
    (["--set", "reference.kind.x=1"], "field reference.kind: is 'step', not a table"),
    (["--set", "rate_hz"], "--set: 'rate_hz': expected section.key=value"),
    (["--rate", "-5"], "field experiment.rate_hz: must be > 0"),
])
@pytest.mark.parametrize("command", ["sim", "run", "robust", "target"])
def test_wrong_key_or_type_is_refused_in_one_line(tmp_path, capsys, command, argv, needle):
    out = tmp_path / "o"
    head = {"sim": ["sim", EXP], "run": ["run", EXP, "--transport", "inproc"],
            "robust": ["robust", "icsmc_paper"],
            "target": ["target", "run", EXP, "--port", "/dev/null"]}[command]
    assert main([*head, "--out", str(out), "-q", *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert needle in err and len(err.splitlines()) == 1, err
    assert err.startswith("piezoctl: error: ") and "Traceback" not in err
    assert not out.exists()


@pytest.mark.parametrize("argv,needle", [
    (["--set", "sweep.nn=3"], "field sweep.nn: unknown field (allowed:"),
    (["--set", "sweep.duration=long"], "field sweep.duration: must be a number, got 'long'"),
])
def test_sweep_set_is_validated_like_the_file(tmp_path, capsys, argv, needle):
    out = tmp_path / "o"
    assert main(["sweep", "paper_box_montecarlo", "--out", str(out), "-q", *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert needle in err and len(err.splitlines()) == 1, err
    assert not out.exists()


def test_with_overrides_validates_through_load():
    """``exp.with_overrides`` (docs/api.md's way to change a loaded experiment) re-reads
    the file through ``Experiment.load``: the earlier overrides kept, later ones win, and an
    out-of-range value is the one ConfigError naming the field (``dataclasses.replace``
    would have taken 1e9 Hz silently)."""
    exp = Experiment.load(EXP, {"experiment.duration": 0.5})
    fast = exp.with_overrides({"experiment.rate_hz": 5000.0})
    assert (fast.rate_hz, fast.duration, fast.n_steps) == (5000.0, 0.5, 2500)
    assert (exp.rate_hz, exp.n_steps) == (10_000.0, 5000)  # unchanged
    assert fast == Experiment.load(EXP, {"experiment.duration": 0.5,
                                         "experiment.rate_hz": 5000.0})
    with pytest.raises(ConfigError) as err:
        exp.with_overrides({"experiment.rate_hz": 1e9})
    assert err.value.field == "experiment.rate_hz"
    assert str(err.value) == ("--set: field experiment.rate_hz: 1e+09 Hz is outside "
                              "100..100000 Hz")
    with pytest.raises(ConfigError, match="experiment.rat_hz: unknown field"):
        exp.with_overrides({"experiment.rat_hz": 5000.0})
