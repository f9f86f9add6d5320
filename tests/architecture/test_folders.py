"""The layers show in the folders (issue 19 point 3).

* ``controller_c/`` holds only code that runs on the target: every ``src/*.c`` is in the
  Cortex-M4F build (``make -C controller_c arm``, freestanding), and no file of
  ``controller_c/src`` or ``controller_c/include`` includes a hosted/POSIX header or a header
  from outside ``controller_c``. Host-only C (the batch engine, the real-time loop) lives in
  ``host_py/csrc``.
"""

from __future__ import annotations

import ast
import re
import subprocess
from collections.abc import Collection
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
CTRL = ROOT / "controller_c"

#: The C11 freestanding headers, plus the two hosted ones the target's libc provides and
#: the firmware uses (math.h with -fno-math-errno, string.h): nothing POSIX.
TARGET_HEADERS = {"float.h", "iso646.h", "limits.h", "stdalign.h", "stdarg.h", "stdbool.h",
                  "stddef.h", "stdint.h", "stdnoreturn.h", "math.h", "string.h"}
_INCLUDE = re.compile(r'^\s*#\s*include\s*([<"])([^>"]+)[>"]', re.M)


def _ctrl_files() -> list[Path]:
    return sorted([*(CTRL / "src").glob("*.[ch]"), *(CTRL / "include").rglob("*.h")])


def test_controller_c_includes_no_host_header() -> None:
    bad = []
    for f in _ctrl_files():
        for kind, name in _INCLUDE.findall(f.read_text()):
            rel = f.relative_to(ROOT)
            if kind == "<" and name not in TARGET_HEADERS:
                bad.append(f"{rel} includes <{name}> (not a target header)")
            if kind == '"' and not ((CTRL / "include" / name).exists()
                                    or (CTRL / "src" / name).exists()):
                bad.append(f'{rel} includes "{name}" from outside controller_c')
    assert not bad, "\n".join(bad)


def test_every_controller_c_source_is_in_the_target_build(tmp_path) -> None:
    """A dry run of ``make arm`` (no toolchain needed) compiles each src/*.c freestanding."""
    res = subprocess.run(["make", "-n", "-C", str(CTRL), "arm", f"BUILD={tmp_path}"],
                         capture_output=True, text=True, check=True)
    compiled = {m for line in res.stdout.splitlines() if "-ffreestanding" in line
                for m in re.findall(r"\bsrc/(\w+\.c)\b", line)}
    sources = {p.name for p in (CTRL / "src").glob("*.c")}
    assert sources, "controller_c/src has no sources"
    assert sources - compiled == set(), f"not in the target build: {sorted(sources - compiled)}"
    assert not any((CTRL / "src").glob("pz_rtloop*"))
    assert (ROOT / "host_py" / "csrc" / "pz_rtloop.c").exists()


# --- Python: who imports whom ---------------------------------------------------------------

HOST = ROOT / "host_py" / "src" / "piezoctl"
TOOLS = sorted([*(ROOT / "controller_c" / "firmware" / "tools").glob("*.py"),
                *(ROOT / "tools").glob("*.py")])


def _imports(path: Path, package: str | None = None,
             modules: Collection[str] = ()) -> list[tuple[int, str]]:
    """(line, module) of every import in ``path``, module-level and inside functions alike;
    a relative import is resolved against ``package`` (the module's package); ``modules``
    names the submodules ``from PACKAGE import NAME`` may mean."""
    out = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level and package:
                parts = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*parts, *([base] if base else [])])
            # ``from piezoctl import signals`` imports the submodule piezoctl.signals (an arrow
            # to it, not to the package); ``from piezoctl.x import f`` an arrow to piezoctl.x
            out += [(node.lineno, f"{base}.{a.name}" if modules and f"{base}.{a.name}" in modules
                     else base) for a in node.names]
    return out


def _host_modules() -> dict[str, Path]:
    mods = {}
    for f in sorted(HOST.rglob("*.py")):
        rel = f.relative_to(HOST.parent).with_suffix("")
        parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
        mods[".".join(parts)] = f
    return mods


def host_import_graph() -> dict[str, set[str]]:
    """module -> the host modules it imports (an import of a package's name counts as one of
    the package's ``__init__``, as Python runs it)."""
    mods = _host_modules()
    graph: dict[str, set[str]] = {}
    for name, f in mods.items():
        pkg = name if f.name == "__init__.py" else name.rpartition(".")[0]
        graph[name] = {m for _, m in _imports(f, pkg, mods) if m in mods and m != name}
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan), each as a
    shortest cycle through its first module, so the message shows a path to break."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    comps: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                comps.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    out = []
    for comp in comps:
        inside, start = set(comp), comp[0]
        prev: dict[str, str] = {}
        todo, seen = [start], {start}
        while todo:  # breadth first, back to start
            v = todo.pop(0)
            for w in sorted(graph[v] & inside):
                if w == start:
                    path = [v]
                    while path[-1] != start:
                        path.append(prev[path[-1]])
                    out.append([start, *reversed(path[:-1]), start] if v != start
                               else [start, start])
                    todo = []
                    break
                if w not in seen:
                    seen.add(w)
                    prev[w] = v
                    todo.append(w)
    return out


def test_host_has_no_import_loops() -> None:
    graph = host_import_graph()
    assert len(graph) > 50 and "piezoctl.engines.runner" in graph["piezoctl.cli"] | {
        m for ms in graph.values() for m in ms}
    loops = _cycles(graph)
    assert not loops, "import loops:\n" + "\n".join(" -> ".join(c) for c in loops)


def test_tools_import_piezoctl_core_only() -> None:
    """controller_c/firmware/tools/*.py and tools/*.py import neither the host (piezoctl)
    nor the emulator (piezoctl_emulator), at module level or in a function. A subprocess
    (fwrun's ``python -m piezoctl_emulator.frontend_bridge``, the Makefile's ``python -m
    piezoctl.firmware_defaults``, make hil-servo's ``python -m piezoctl.engines.hil_servo``)
    is a process boundary, not an import."""
    assert len(TOOLS) >= 6
    assert not (ROOT / "controller_c" / "firmware" / "tools" / "hil_servo.py").exists()
    bad = []
    for f in TOOLS:
        rel = f.relative_to(ROOT).as_posix()
        for line, mod in _imports(f):
            if mod.split(".")[0] in ("piezoctl", "piezoctl_emulator"):
                bad.append(f"{rel}:{line} imports {mod}")
    assert not bad, "\n".join(bad)


def test_firmware_defaults_from_the_host_render_the_same_header(tmp_path) -> None:
    """The host hands the firmware's generator its parameters as data (python -m
    piezoctl.firmware_defaults): the header gen_params.py renders has the host's exact
    doubles, the observer included, and gen_params.py refuses parameters for another rate."""
    import sys

    gen = ROOT / "controller_c" / "firmware" / "tools" / "gen_params.py"
    js, hdr = tmp_path / "params.json", tmp_path / "params_gen.h"
    subprocess.run([sys.executable, "-m", "piezoctl.firmware_defaults", "--rate-hz", "5000",
                    "-o", str(js)], check=True)
    subprocess.run([sys.executable, str(gen), "--params", str(js), "--rate-hz", "5000",
                    "-o", str(hdr)], check=True)
    from piezoctl.laws.controller import IcsmcParams
    from piezoctl.observer import load_observer_design

    text = hdr.read_text()
    p = IcsmcParams.from_toml("icsmc_paper", Ts=1 / 5000)
    d = load_observer_design("paper_kalman", 1 / 5000)
    assert "controller: icsmc_paper (piezoctl.laws.controller.IcsmcParams)" in text
    assert f".Ts = (pz_real){p.Ts!r}," in text and f".lambda = (pz_real){p.lam!r}," in text
    assert "#define PZ_GEN_HAVE_OBSERVER 1" in text
    assert f"(pz_real){float(d.scaled()['l'][0][0])!r}" in text
    res = subprocess.run([sys.executable, str(gen), "--params", str(js), "--rate-hz", "10000",
                          "-o", str(tmp_path / "other.h")], capture_output=True, text=True)
    assert res.returncode == 1 and "5000.0 Hz, not --rate-hz 10000.0" in res.stderr
    assert not (tmp_path / "other.h").exists()


def test_twin_deviation_is_the_tools_comparison() -> None:
    """make hil-servo's comparison with the float32 twin, now in the host
    (piezoctl.engines.servo_reference.twin_deviation: the tool no longer imports the emulator):
    the twin's own log is 0 away, a 0.5 V change of one sample's u is 0.5 V away."""
    from piezoctl.engines.servo_reference import simulate_servo, twin_deviation
    from piezoctl_core.experiment import Experiment
    from piezoctl_emulator.devices import DeviceConfig

    bench = {"seed": 1, "sensor_noise_m": 1e-9, "charge_noise_c": 1e-10, "current_noise_a": 1e-6}
    exp = Experiment.load(ROOT / "config/experiments/paper_step_disturbance.toml")
    exp = exp.with_overrides({"experiment.duration": 0.01})
    log = simulate_servo(exp, DeviceConfig.from_dict(bench))
    assert len(log["u"]) == 100
    assert twin_deviation(exp, bench, log) == {"max_abs_du_V": 0.0, "max_abs_dy_m": 0.0}
    log["u"][7] += 0.5
    assert twin_deviation(exp, bench, log) == {"max_abs_du_V": 0.5, "max_abs_dy_m": 0.0}
