"""Every public function, class and method of the three packages has a docstring
(numpydoc style; the check is for its presence, as python-control's docstring test does)."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = (ROOT / "core_py/src/piezoctl_core", ROOT / "hil_emulator/src/piezoctl_emulator",
            ROOT / "host_py/src/piezoctl")

#: Modules being rewritten in another lane right now (the servers.py split, the transport's
#: pty lock); their items are listed so the check still fails on anything new anywhere.
PENDING = {
    "piezoctl_emulator/servers.py": {
        "SerialServer.listen_line", "SerialServer.summary", "SerialServer.close",
        "SlcanServer.listen_line", "SlcanServer.summary", "SlcanServer.close"},
    "piezoctl/transport.py": {
        "FaultReport", "LinkCounters", "Transport", *(
            f"{c}.{m}" for c in ("Transport", "SerialTransport", "CanTransport",
                                 "InprocTransport")
            for m in ("send", "request_sample", "write_command", "read_measurement",
                      "close"))},
}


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
