"""The layers show in the folders (issue 19 point 3).

* ``controller_c/`` holds only code that runs on the target: every ``src/*.c`` is in the
  Cortex-M4F build (``make -C controller_c arm``, freestanding), and no file of
  ``controller_c/src`` or ``controller_c/include`` includes a hosted/POSIX header or a header
  from outside ``controller_c``. Host-only C (the batch engine, the real-time loop) lives in
  ``host_py/csrc``.
"""

from __future__ import annotations

import re
import subprocess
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
