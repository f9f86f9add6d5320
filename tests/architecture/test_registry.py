"""Controller kinds come from one table, and importing a module registers nothing."""

from __future__ import annotations

import importlib
import pkgutil

import piezoctl
import pytest
from piezoctl.laws import controller as ctl
from piezoctl_core.config import config_dir


def test_every_kind_in_the_table_resolves_to_a_factory():
    for kind in ctl.CONTROLLER_KINDS:
        assert callable(ctl.controller_factory(kind)), kind


PRESETS = sorted(p.stem for p in (config_dir() / "controllers").glob("*.toml"))


@pytest.mark.parametrize("preset", PRESETS)
def test_every_controller_preset_loads_through_the_table(preset):
    path, kind = ctl.controller_kind(preset)
    assert kind in ctl.CONTROLLER_KINDS
    c = ctl.load_controller(preset, 1e-4)
    out = c.step([0.0, 0.0, 0.0, 0.0], 0.0)
    assert out.status & ctl.FAULT_MASK == 0 and abs(out.u) <= c.params.u_limit


def test_importing_every_host_module_registers_no_kind():
    for mod in pkgutil.walk_packages(piezoctl.__path__, "piezoctl."):
        if mod.name.endswith("__main__"):
            continue
        importlib.import_module(mod.name)
    assert ctl._EXTRA_KINDS == {}
