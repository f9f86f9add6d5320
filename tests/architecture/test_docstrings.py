"""Every public function, class and method of the three packages has a docstring
(numpydoc style; the check is for its presence, as python-control's docstring test does)."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = (ROOT / "core_py/src/piezoctl_core", ROOT / "hil_emulator/src/piezoctl_emulator",
            ROOT / "host_py/src/piezoctl")

#: Items allowed to stay undocumented (none today).
PENDING: dict[str, set[str]] = {}


def _undocumented(path: Path) -> set[str]:
    out: set[str] = set()

    def visit(body, prefix: str) -> None:
        for n in body:
            if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
                if n.name.startswith("_"):
                    continue
                if not ast.get_docstring(n):
                    out.add(prefix + n.name)
                if isinstance(n, ast.ClassDef):
                    visit(n.body, f"{prefix}{n.name}.")

    visit(ast.parse(path.read_text()).body, "")
    return out


def test_every_public_item_has_a_docstring():
    missing = []
    for pkg in PACKAGES:
        for f in sorted(pkg.rglob("*.py")):
            rel = f.relative_to(pkg)
            if any(p.startswith("_") and p != "__init__.py" for p in rel.parts):
                continue
            key = f"{pkg.name}/{rel.as_posix()}"
            missing += [f"{key}: {q}" for q in sorted(_undocumented(f) - PENDING.get(key, set()))]
    assert not missing, "undocumented public items:\n" + "\n".join(missing)
