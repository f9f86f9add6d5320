"""The packages depend one way: piezoctl (host) -> piezoctl_emulator -> piezoctl_core.

Checked twice: statically (every import statement of every module, lazy ones included) and
dynamically (importing every emulator module in a fresh interpreter loads no host module).
"""

from __future__ import annotations

import ast
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = {
    "piezoctl_core": ROOT / "core_py" / "src" / "piezoctl_core",
    "piezoctl_emulator": ROOT / "hil_emulator" / "src" / "piezoctl_emulator",
    "piezoctl": ROOT / "host_py" / "src" / "piezoctl",
}
# what each package may import among the three
ALLOWED = {
    "piezoctl_core": {"piezoctl_core"},
    "piezoctl_emulator": {"piezoctl_core", "piezoctl_emulator"},
    "piezoctl": {"piezoctl_core", "piezoctl_emulator", "piezoctl"},
}


def _imported_packages(path: Path) -> set[tuple[int, str]]:
    """(line, top-level package) of every absolute import in one file."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out |= {(node.lineno, a.name.split(".")[0]) for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            out.add((node.lineno, node.module.split(".")[0]))
    return out


@pytest.mark.parametrize("package", sorted(PACKAGES))
def test_imports_point_one_way(package: str) -> None:
    bad = []
    for f in sorted(PACKAGES[package].rglob("*.py")):
        for line, top in _imported_packages(f):
            if top in PACKAGES and top not in ALLOWED[package]:
                bad.append(f"{f.relative_to(ROOT)}:{line} imports {top}")
    assert not bad, "\n".join(bad)


def test_pyproject_dependencies_point_one_way() -> None:
    def deps(rel: str) -> set[str]:
        with open(ROOT / rel / "pyproject.toml", "rb") as fh:
            d = tomllib.load(fh)["project"]["dependencies"]
        return {s.split("[")[0].split(">")[0].split("=")[0].strip() for s in d}

    assert not deps("core_py") & {"piezoctl", "piezoctl-emulator"}
    assert "piezoctl" not in deps("hil_emulator")
    assert "piezoctl-core" in deps("hil_emulator")
    assert {"piezoctl-core", "piezoctl-emulator"} <= deps("host_py")


def test_emulator_loads_no_host_module() -> None:
    mods = sorted(
        "piezoctl_emulator." + p.stem for p in PACKAGES["piezoctl_emulator"].glob("*.py")
        if p.stem != "__init__"
    )
    code = (
        "import importlib, sys\n"
        f"for m in {mods!r}: importlib.import_module(m)\n"
        "host = sorted(m for m in sys.modules if m == 'piezoctl' or m.startswith('piezoctl.'))\n"
        "print(','.join(host))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120, check=True)
    assert out.stdout.strip() == "", f"emulator modules loaded host modules: {out.stdout}"
