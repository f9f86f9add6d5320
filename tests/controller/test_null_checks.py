"""NULL checks follow one style across controller_c/src (described in pz/pz_types.h):
every pointer argument of a public function is tested with ``p == NULL`` (``!= NULL``),
or handed to a function that tests it (a public pz_* function, which this test checks in
turn, or the shared guards pz_step_guard / mrc_checked); never ``p == 0`` or ``!p``.
A static grep of the sources: it needs no compiler."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent.parent
SRC = ROOT / "controller_c" / "src"
#: documented in pz/pz_mrc.h as the hot path's "no checks at all" (the caller guarantees)
UNCHECKED = {"pz_mrc_evaluate", "pz_mrc_commit"}
#: static helpers that test the pointers handed to them (asserted below)
GUARDS = {"pz_step_guard", "mrc_checked"}
DEF = re.compile(r"(?P<head>[^;{}]*?)\b(?P<name>(?:pz_|mrc_)[\w#]+)\s*\((?P<params>[^;{}()]*)\)\s*\{")


def _sources() -> dict[str, str]:
    files = sorted(SRC.glob("*.c")) + sorted(SRC.glob("*.h"))
    return {f.name: f.read_text().replace("\\\n", " ") for f in files}


def _body(text: str, open_brace: int) -> str:
    depth = 0
    for i in range(open_brace, len(text)):
        depth += {"{": 1, "}": -1}.get(text[i], 0)
        if depth == 0:
            return text[open_brace:i + 1]
    raise AssertionError("unbalanced braces")


def _functions() -> list[tuple[str, str, bool, list[str], str]]:
    """(file, name, static, pointer parameter names, body) of every function definition."""
    out = []
    for fname, text in _sources().items():
        text = re.sub(r"/\*.*?\*/", " ", text, flags=re.S)
        # a file's own storage-class macros (pz_ilc.c: PZ_ILC_HOT = static inline ...)
        static_macros = set(re.findall(r"#\s*define\s+(\w+)\s+static\b", text))
        for m in DEF.finditer(text):
            head = m["head"].strip().splitlines()[-1] if m["head"].strip() else ""
            if re.search(r"\b(if|for|while|switch|return)\b", head) or not head:
                continue
            ptrs = []
            for p in m["params"].split(","):
                p = p.strip()
                if "*" in p or "[" in p:
                    ptrs.append(re.findall(r"[A-Za-z_]\w*", p.split("[")[0])[-1])
            static = "static" in head or any(re.search(rf"\b{w}\b", head)
                                             for w in static_macros)
            out.append((fname, m["name"], static, ptrs,
                        _body(text, m.end() - 1)))
    return out


def _checked(name: str, body: str) -> bool:
    n = re.escape(name)
    if re.search(rf"\b{n}\s*[!=]=\s*NULL\b", body):
        return True
    if re.search(rf"\bPZ_(STEP_LATCHED|ISTEP_RESET)\(\s*{n}\s*\)", body):
        return True
    for call in re.finditer(r"\b((?:pz|mrc)_[\w#]+)\s*\(([^;]*)", body):
        if (call[1] in GUARDS or (call[1].startswith("pz_") and call[1] not in UNCHECKED)) \
                and re.search(rf"\b{n}\b", call[2]):
            return True
    return False


def test_every_public_pointer_argument_is_checked_against_null():
    funcs = _functions()
    public = [f for f in funcs if not f[2] and f[1].startswith("pz_")]
    names = {f[1] for f in public}
    assert {"pz_icsmc_init", "pz_csmc_step", "pz_observer_correct", "pz_frame_decoder_feed",
            "pz_mrc_peek", "pz_msg_##s##_encode", "pz_msg_decode_words"} <= names, names
    missing = []
    for fname, name, _static, ptrs, body in public:
        if name in UNCHECKED:
            continue
        missing += [f"{fname}: {name}({p})" for p in ptrs if not _checked(p, body)]
    assert not missing, "pointer arguments without a NULL check: " + ", ".join(missing)
    guards = {f[1]: f for f in funcs if f[1] in GUARDS}
    assert set(guards) == GUARDS
    for _fname, name, _static, ptrs, body in guards.values():
        for p in ptrs:
            if name == "mrc_checked" and p == "next":
                continue  # the caller's own stack buffer
            assert re.search(rf"\b{p}\s*[!=]=\s*NULL", body), (name, p)


def test_one_spelling_of_the_null_test():
    """`p == NULL`, never `p == 0`, `p != 0` or `!p` on a pointer argument."""
    bad = []
    for fname, name, _static, ptrs, body in _functions():
        for p in ptrs:
            for pat in (rf"\b{p}\s*[!=]=\s*0\b(?!\.)", rf"!\s*{p}\b(?!\s*(->|\[|\.))"):
                if re.search(pat, body):
                    bad.append(f"{fname}: {name}: {p}")
    assert not bad, bad
    # the macros' own tests
    text = (SRC / "pz_step_common.h").read_text()
    assert "(inst) == NULL" in text and "(inst) != NULL" in text
    assert "pz/pz_types.h" and "`if (p == NULL)`" in (
        ROOT / "controller_c" / "include" / "pz" / "pz_types.h").read_text()
