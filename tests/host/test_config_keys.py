"""An unknown key is refused in every table of every file kind (issue 18, point 2).

For every shipped preset (``config/**/*.toml`` but the protocol) and every table in it
(the document's top level, ``[output]``, ``[controller.drive]``, ``random.m``, inline
tables...), a misspelled key is refused with one line naming the file, ``table.key`` and
the allowed keys: a copy of a key with an ``x`` appended beside the original (``lamda``
beside ``lambda``), and a key renamed by dropping its last letter (``u_limt`` instead of
``u_limit``). Most cases go through the loaders (in process, fast); a few through
``piezoctl sim`` end to end, ``--set`` included.
"""

from __future__ import annotations

import copy
import subprocess
import sys
import tomllib
from pathlib import Path
from typing import Any

import pytest
import tomli_w
from piezoctl.cli import main
from piezoctl_core.config import ConfigError, config_dir

CFG = config_dir()
KINDS = ("experiments", "plants", "hysteresis", "controllers", "observers", "sweeps")
PRESETS = sorted(p for k in KINDS for p in (CFG / k).glob("*.toml"))


def _tables(doc: dict[str, Any], prefix: str = "") -> list[str]:
    """Dotted names of every table of ``doc`` ("" for the document itself)."""
    out = [prefix.rstrip(".")]
    for k, v in doc.items():
        if isinstance(v, dict):
            out += _tables(v, f"{prefix}{k}.")
    return out


def _node(doc: dict[str, Any], dotted: str) -> dict[str, Any]:
    for part in filter(None, dotted.split(".")):
        doc = doc[part]
    return doc


CASES = [(p, t) for p in PRESETS for t in _tables(tomllib.loads(p.read_text()))]


def _load(kind: str, path: Path) -> None:
    """Every loader of a file of ``kind``, as the commands call them."""
    if kind == "experiments":
        from piezoctl.engines.sim import OVERRIDES
        from piezoctl_core.experiment import Experiment, check_overrides

        check_overrides(Experiment.load(path), OVERRIDES)
    elif kind == "controllers":
        from piezoctl.laws.controller import load_controller

        load_controller(path, 1e-4)
    elif kind == "plants":
        from piezoctl_emulator.presets import load_plant

        load_plant(path)
    elif kind == "hysteresis":
        from piezoctl.laws.controller import MrcParams
        from piezoctl_core.plant import PlantParams
        from piezoctl_emulator.presets import load_hysteresis

        load_hysteresis(path, PlantParams.from_preset("paper"))
        if "kind" not in tomllib.loads(path.read_text()).get("hysteresis", {}):
            MrcParams.from_preset(path, h_p=2.67e-4, area=1.8e-3)  # the C estimator's reader
    elif kind == "observers":
        from piezoctl.observer import ObserverConfig

        ObserverConfig.from_toml(path)
    else:
        from piezoctl.analysis.sweep.spec import load_sweep

        load_sweep(path)


def _refused(kind: str, path: Path, field: str, allowed: str) -> None:
    """Refused as an unknown ``field``, or (a required key renamed) as ``allowed`` missing."""
    with pytest.raises(ConfigError) as info:
        _load(kind, path)
    msg = str(info.value)
    assert "\n" not in msg, msg
    if msg.startswith(f"{path}: field {field}: unknown field (allowed: "):
        assert allowed in msg.split("(allowed: ", 1)[1].rstrip(")").split(", "), msg
        return
    table = field.rpartition(".")[0]
    missing = f"{table}.{allowed}" if table else allowed
    assert msg.startswith(f"{path}: field {missing}: missing"), msg


@pytest.fixture(scope="module")
def shipped_load():
    """Every shipped preset loads as it is (the mutations are the only change)."""
    for p in PRESETS:
        _load(p.parent.name, p)


@pytest.mark.parametrize("preset,table", CASES,
                         ids=[f"{p.parent.name}/{p.stem}:{t or '<top>'}" for p, t in CASES])
def test_a_misspelled_key_is_refused_in_every_table(tmp_path, shipped_load, preset, table):
    doc = tomllib.loads(preset.read_text())
    kind = preset.parent.name
    path = tmp_path / preset.name
    dot = f"{table}." if table else ""
    key = next(iter(_node(doc, table)))
    # beside the original (lamda beside lambda)
    bad = copy.deepcopy(doc)
    _node(bad, table)[key + "x"] = copy.deepcopy(_node(doc, table)[key])
    path.write_text(tomli_w.dumps(bad))
    with pytest.raises(ConfigError) as info:
        _load(kind, path)
    msg = str(info.value)
    assert msg.startswith(f"{path}: field {dot}{key}x: unknown field (allowed: "), msg
    assert key in msg.split("(allowed: ", 1)[1].rstrip(")").split(", "), msg
    assert "\n" not in msg
    # instead of it (u_limt for u_limit), where dropping a letter leaves a name
    optional = [k for k in _node(doc, table) if len(k) > 2 and k not in ("kind", "dist")]
    if optional:
        key = optional[-1]
        bad = copy.deepcopy(doc)
        node = _node(bad, table)
        node[key[:-2] + key[-1]] = node.pop(key)
        path.write_text(tomli_w.dumps(bad))
        _refused(kind, path, f"{dot}{key[:-2] + key[-1]}", key)


def test_the_cases_cover_every_file_kind_and_the_controller_tables():
    kinds = {p.parent.name for p, _ in CASES}
    assert kinds == set(KINDS)
    tables = {t for p, t in CASES if p.parent.name == "controllers"}
    assert {"output", "gains", "bounds", "manifold", "controller.drive", "checked",
            "hysteresis_estimate", "design", "switching", "reference", "feedforward"} <= tables
    assert len(CASES) > 250


def _exp_with(tmp_path: Path, ctrl: str) -> Path:
    exp = (CFG / "experiments" / "paper_step_disturbance.toml").read_text()
    exp = exp.replace('controller = "icsmc_paper"', f'controller = "{ctrl}"')
    assert f'"{ctrl}"' in exp
    p = tmp_path / "exp.toml"
    p.write_text(exp.replace("duration = 5.0", "duration = 0.05"))
    return p


@pytest.mark.parametrize("old,new,field", [
    ("u_limit = 80.0", "u_limt = 20.0", "output.u_limt"),
    ("lambda = 1e-5", "lambda = 1e-5\nlamda = 2e-5", "gains.lamda"),
    ("beta_sup = 2.4237", "beta_sup = 2.4237\nbeta_sp = 1.0", "bounds.beta_sp"),
    ("c = [", "cc = 1\nc = [", "manifold.cc"),
])
def test_sim_refuses_a_controller_typo_end_to_end(tmp_path, old, new, field):
    """The issue's case: ``[output] u_limt = 20.0`` ran at the full 80 V."""
    text = (CFG / "controllers" / "icsmc_paper.toml").read_text()
    assert old in text
    (tmp_path / "ctrl.toml").write_text(text.replace(old, new, 1))
    exp, out = _exp_with(tmp_path, "ctrl.toml"), tmp_path / "out"
    r = subprocess.run([str(Path(sys.executable).parent / "piezoctl"), "sim", str(exp),
                        "--out", str(out), "-q"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2, r.stderr
    assert r.stderr.strip() == (f"piezoctl: error: {tmp_path / 'ctrl.toml'}: field {field}: "
                                f"unknown field (allowed: {r.stderr.split('(allowed: ')[1]}"
                                .strip()), r.stderr
    assert not out.exists()


@pytest.mark.parametrize("setting,field", [
    ("experiment.controller_overrides.u_limt=20", "experiment.controller_overrides.u_limt"),
    ("disturbance.amplitud=1e-5", "disturbance.amplitud"),
    ("initial.x=[0, 0, 0, 0]", "initial.x"),
])
def test_set_typo_in_any_table_is_refused(tmp_path, capsys, setting, field):
    out = tmp_path / "out"
    assert main(["sim", "paper_step_disturbance", "--out", str(out), "-q",
                 "--set", setting]) == 2
    err = capsys.readouterr().err.strip()
    assert f"field {field}: unknown field (allowed: " in err and "\n" not in err, err
    assert not out.exists()


@pytest.mark.parametrize("text,field", [
    ('[bench]\npreset = "realistic"\nsensor_nose_m = 1e-9\n', "bench.sensor_nose_m"),
    ('[bench]\npreset = "realistic"\n[bnech]\nseed = 1\n', "bnech"),
])
def test_a_bench_file_typo_is_refused(tmp_path, text, field):
    from piezoctl_emulator.options import device_config

    path = tmp_path / "bench.toml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=rf"^{path}: field {field}: unknown field \(allowed: "):
        device_config(str(path))
