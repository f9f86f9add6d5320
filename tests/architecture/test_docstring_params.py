"""Every public function or method with two or more arguments documents each of them in
the numpydoc ``Parameters`` section of its docstring (issue 19 point 5).

Public means what ``test_docstrings.py`` walks: the modules of ``piezoctl_core``,
``piezoctl_emulator`` and ``piezoctl`` whose path has no ``_``-prefixed part, their
module-level functions and the methods of their classes whose names do not start with ``_``
(a class's hand-written ``__init__`` counts too; numpydoc lets the class docstring hold its
``Parameters``). ``self``/``cls`` and ``*args``/``**kwargs`` are not counted. The check is
static (the source is parsed, nothing is imported), so it costs ~0.1 s.

:data:`PENDING` lists the functions still undocumented; it may only shrink: the test fails
when a function outside it lacks a parameter, and when one in it is documented (then
remove it from the list).
"""

from __future__ import annotations

import ast
import re
from collections.abc import Iterator
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = (ROOT / "core_py/src/piezoctl_core", ROOT / "hil_emulator/src/piezoctl_emulator",
            ROOT / "host_py/src/piezoctl")

#: ``package/module.py: Qual.name`` of the functions whose Parameters section still lacks
#: a name; shrink it as they are documented, never grow it.
PENDING: set[str] = set()

_HEADER = re.compile(r"^\s*-{3,}\s*$")


def parameter_names(doc: str | None) -> set[str]:
    """The names listed in a numpydoc docstring's ``Parameters`` (and ``Other Parameters``)
    sections: each entry line at the section's indentation, ``name : type`` or
    ``a, b : type``; ``*args`` is ``args``."""
    if not doc:
        return set()
    lines = doc.expandtabs().splitlines()
    names: set[str] = set()
    i = 0
    while i < len(lines) - 1:
        title = lines[i].strip()
        if title in ("Parameters", "Other Parameters") and _HEADER.match(lines[i + 1]):
            indent = None
            j = i + 2
            while j < len(lines):
                line = lines[j]
                if j + 1 < len(lines) and _HEADER.match(lines[j + 1]) and line.strip():
                    break  # the next section's title
                if line.strip():
                    ind = len(line) - len(line.lstrip())
                    indent = ind if indent is None else indent
                    if ind <= indent:
                        head = line.split(" : ", 1)[0].strip().rstrip(":")
                        names.update(n.strip().lstrip("*") for n in head.split(","))
                j += 1
            i = j
        else:
            i += 1
    return names


def _arguments(fn: ast.FunctionDef | ast.AsyncFunctionDef, method: bool) -> list[str]:
    a = fn.args
    names = [x.arg for x in (*a.posonlyargs, *a.args, *a.kwonlyargs)]
    is_static = any(isinstance(d, ast.Name) and d.id == "staticmethod"
                    for d in fn.decorator_list)
    if method and not is_static and names and names[0] in ("self", "cls"):
        names = names[1:]
    return names


def _is_property(fn: ast.FunctionDef | ast.AsyncFunctionDef) -> bool:
    return any((isinstance(d, ast.Name) and d.id in ("property", "cached_property"))
               or (isinstance(d, ast.Attribute) and d.attr in ("setter", "deleter"))
               for d in fn.decorator_list)


def public_functions(path: Path) -> Iterator[tuple[str, list[str], set[str]]]:
    """``(qualified name, arguments, documented names)`` of every public function and
    method of one module with two or more arguments."""

    def visit(body, prefix: str, cls: ast.ClassDef | None) -> Iterator:
        for n in body:
            if isinstance(n, ast.ClassDef) and not n.name.startswith("_"):
                yield from visit(n.body, f"{prefix}{n.name}.", n)
            elif isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef)):
                if (n.name.startswith("_") and n.name != "__init__") or _is_property(n):
                    continue
                if n.name == "__init__" and cls is None:
                    continue
                args = _arguments(n, cls is not None)
                if len(args) < 2:
                    continue
                documented = parameter_names(ast.get_docstring(n))
                if n.name == "__init__" and cls is not None:
                    documented |= parameter_names(ast.get_docstring(cls))
                yield prefix + n.name, args, documented

    yield from visit(ast.parse(path.read_text()).body, "", None)


def _modules() -> Iterator[tuple[str, Path]]:
    for pkg in PACKAGES:
        for f in sorted(pkg.rglob("*.py")):
            rel = f.relative_to(pkg)
            if any(p.startswith("_") and p != "__init__.py" for p in rel.parts):
                continue
            yield f"{pkg.name}/{rel.as_posix()}", f


def undocumented() -> tuple[dict[str, list[str]], int]:
    """``{"pkg/mod.py: Qual.name": [missing argument, ...]}`` and the number of public
    functions with two or more arguments."""
    missing: dict[str, list[str]] = {}
    total = 0
    for key, f in _modules():
        for qual, args, documented in public_functions(f):
            total += 1
            lacking = [a for a in args if a not in documented]
            if lacking:
                missing[f"{key}: {qual}"] = lacking
    return missing, total


def test_parameter_parser():
    doc = """Summary.

    Parameters
    ----------
    exp : Experiment
        The run.
    out_dir, log_dir : str or Path, optional
        Folders.

        Second paragraph with a colon: not a name.
    *args
        Extra.

    Returns
    -------
    x : float
        Not a parameter.
    """
    assert parameter_names(doc) == {"exp", "out_dir", "log_dir", "args"}
    assert parameter_names("No sections.") == set()


def test_every_public_function_documents_its_parameters():
    missing, total = undocumented()
    new = sorted(set(missing) - PENDING)
    done = sorted(PENDING - set(missing))
    assert not new, ("public functions whose numpydoc Parameters section lacks an argument "
                     f"({len(missing)} of {total}):\n"
                     + "\n".join(f"{k}: {', '.join(missing[k])}" for k in new))
    assert not done, ("documented now, remove from PENDING in " + __file__ + ":\n"
                      + "\n".join(done))
