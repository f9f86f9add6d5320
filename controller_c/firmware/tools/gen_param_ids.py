#!/usr/bin/env python3
"""Generate the firmware's named parameter ids from the C headers (one definition).

The controller and observer parameter structs (``pz_icsmc_params_t`` in pz_icsmc.h,
``pz_observer_params_t`` in pz_observer.h, with the nested ``pz_mrc_params_t`` of pz_mrc.h)
are flattened into named scalar members -- ``c[2]``, ``mrc.beta[3]``, ``ad_delta[1][0]`` --
and each gets a ParamGet/ParamSet id (``FW_PARAM_CTRL_WORD`` + i, ``FW_PARAM_OBS_WORD`` + i,
i in header order). Both ends are generated from that list:

  controller_c/firmware/fw_param_ids.h     one X-macro list of the structs and their
                                           members; fw_params.h expands it into the ids (an
                                           enum) and a table {first id, offsetof(type,
                                           member), words, is_int}: the firmware addresses
                                           a member by its name, never as "word i"
  config/protocol/firmware_params.json     the same table for the host (piezoctl.engines.remote
                                           packs the cffi struct by member name)

so reordering or inserting a field changes ids consistently on both sides (re-run this;
tests/firmware/test_param_ids.py fails on a stale file) and can never make one side write
a member the other side meant to be another one.

Usage: python controller_c/firmware/tools/gen_param_ids.py [--check]
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path

FW = Path(__file__).resolve().parents[1]
REPO = FW.parents[1]
INC = REPO / "controller_c" / "include" / "pz"
HEADERS = ("pz_types.h", "pz_control.h", "pz_mrc.h", "pz_icsmc.h", "pz_observer.h")
OUT_H = FW / "fw_param_ids.h"
OUT_JSON = REPO / "config" / "protocol" / "firmware_params.json"
STRUCTS = {"pz_icsmc_params_t": ("CTRL", 0x1000, 0x10FF),
           "pz_observer_params_t": ("OBS", 0x1100, 0x11FF)}
_MEMBER = re.compile(r"^\s*(pz_real|uint32_t|pz_mrc_params_t)\s+(\w+)((?:\[\w+\])*)\s*;")


def _defines(text: str) -> dict[str, int]:
    return {m.group(1): int(m.group(2)) for m in
            re.finditer(r"(?m)^#define\s+(\w+)\s+(\d+)\b", text)}


def _expand_member_groups(text: str) -> str:
    """Expand the object-like multi-line macros of member groups (``PZ_CTRL_PARAMS_HEAD``
    and the like, pz_control.h) where a struct names one on a line of its own."""
    groups = {m.group(1): re.sub(r"\\\n", "\n", m.group(2)) for m in
              re.finditer(r"(?m)^#define\s+(\w+)[ \t]*\\\n((?:.*\\\n)*.*)$", text)}
    return re.sub(r"(?m)^\s*(\w+)\s*(?:/\*.*?\*/)?\s*$",
                  lambda m: groups.get(m.group(1), m.group(0)), text)


def _structs(text: str) -> dict[str, list[tuple[str, str, list[str]]]]:
    out = {}
    text = _expand_member_groups(text)
    for m in re.finditer(r"typedef struct \{(.*?)\}\s*(\w+)\s*;", text, re.S):
        members = []
        for line in m.group(1).splitlines():
            mm = _MEMBER.match(line)
            if mm:
                members.append((mm.group(1), mm.group(2), re.findall(r"\[(\w+)\]", mm.group(3))))
        out[m.group(2)] = members
    return out


def flatten(name: str, structs: dict, defines: dict) -> list[tuple[str, bool]]:
    """``[(member path, is_int)]`` of a struct in declaration order."""
    out: list[tuple[str, bool]] = []
    for ctype, member, dims in structs[name]:
        if ctype == "pz_mrc_params_t":
            out += [(f"{member}.{p}", i) for p, i in flatten("pz_mrc_params_t", structs, defines)]
            continue
        out += flatten_member(ctype, member, dims, defines)
    return out


def table() -> dict:
    text = "\n".join((INC / h).read_text() for h in HEADERS)
    defines, structs = _defines(text), _structs(text)
    tab = {}
    for sname, (tag, base, commit) in STRUCTS.items():
        fields = flatten(sname, structs, defines)
        tab[sname] = {"tag": tag, "base": base, "commit": commit,
                      "fields": [{"name": n, "id": base + i, "int": is_int}
                                 for i, (n, is_int) in enumerate(fields)]}
    return tab


def macro(path: str) -> str:
    return re.sub(r"[^A-Za-z0-9]+", "_", path).strip("_").upper()


def _rows(tag: str, base: int, sname: str, structs: dict, defines: dict) -> list[str]:
    """X-macro rows of a struct, one per member with the id of its first word (an array is
    one row: its words have consecutive ids); a nested pz_mrc_params_t is one
    FW_MRC_MEMBERS row."""
    rows, word = [], base
    for ctype, member, dims in structs[sname]:
        if ctype == "pz_mrc_params_t":
            rows.append(f"FW_MRC_MEMBERS(X, {tag}, {member}, {macro(member)}, 0x{word:04X}u)")
            word += len(flatten("pz_mrc_params_t", structs, defines))
        else:
            rows.append(f"X({tag}, {macro(member)}, {member}, 0x{word:04X}u, "
                        f"{int(ctype == 'uint32_t')})")
            word += len(flatten_member(ctype, member, dims, defines))
    return rows


def flatten_member(ctype: str, member: str, dims: list[str], defines: dict
                   ) -> list[tuple[str, bool]]:
    """``[(path, is_int)]`` of one scalar or array member, row-major."""
    paths = [member]
    for n in [int(d) if d.isdigit() else defines[d] for d in dims]:
        paths = [f"{p}[{i}]" for p in paths for i in range(n)]
    return [(p, ctype == "uint32_t") for p in paths]


def _macro_block(name: str, params: str, rows: list[str]) -> list[str]:
    return [f"#define {name}({params}) \\"] + [f"    {r} \\" for r in rows[:-1]] + \
        [f"    {rows[-1]}"]


_PREAMBLE = """\
/* GENERATED by controller_c/firmware/tools/gen_param_ids.py from the parameter
 * structs of controller_c/include/pz -- do not edit; re-run the generator. */
#ifndef PZ_FW_PARAM_IDS_H
#define PZ_FW_PARAM_IDS_H

/* The uploadable parameter structs and their members in header order, as one X-macro
 * list (expanded in fw_params.h):
 *   S(T, type, word, words, commit)  a struct: tag T, C type, the id of its first word,
 *                                    its words, its commit id
 *   X(T, NAME, member, id, is_int)   a member: FW_<T>_<NAME> = id is the id of its first
 *                                    word (an array's words follow, row-major)
 * A nested pz_mrc_params_t m is the rows of FW_MRC_MEMBERS: names prefixed with P, ids
 * from base. */
"""


def render_h(tab: dict) -> str:
    text = "\n".join((INC / h).read_text() for h in HEADERS)
    defines, structs = _defines(text), _structs(text)
    mrc_rows, k = [], 0
    for ctype, member, dims in structs["pz_mrc_params_t"]:
        mrc_rows.append(f"X(T, P##_{macro(member)}, m.{member}, (base) + {k}u, "
                        f"{int(ctype == 'uint32_t')})")
        k += len(flatten_member(ctype, member, dims, defines))
    rows = [f"S({t['tag']}, {sname}, 0x{t['base']:04X}u, {len(t['fields'])}u, "
            f"0x{t['commit']:04X}u)" for sname, t in tab.items()]
    for sname, t in tab.items():
        rows += _rows(t["tag"], t["base"], sname, structs, defines)
    lines = (_PREAMBLE.splitlines()
             + _macro_block("FW_MRC_MEMBERS", "X, T, m, P, base", mrc_rows) + [""]
             + _macro_block("FW_PARAM_LIST", "S, X", rows)
             + ["", "#endif /* PZ_FW_PARAM_IDS_H */", ""])
    return "\n".join(lines)


def outputs() -> dict[Path, str]:
    tab = table()
    return {OUT_H: render_h(tab), OUT_JSON: json.dumps(tab, indent=1) + "\n"}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="exit 1 if a generated file is stale")
    a = ap.parse_args(argv)
    stale = []
    for path, text in outputs().items():
        if not path.exists() or path.read_text() != text:
            stale.append(path)
            if not a.check:
                path.write_text(text)
                print(f"wrote {path.relative_to(REPO)}")
    if a.check and stale:
        print("stale: " + ", ".join(str(p.relative_to(REPO)) for p in stale), file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
