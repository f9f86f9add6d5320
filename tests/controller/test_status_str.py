"""The C status conventions (controller_c/include/pz/pz_types.h): one typedef per return
convention (pz_status_t, pz_err_t), pz_status_str() for status words, pz_err_str() for every
PZ_ERR_* code, called through cffi, and the host's words for a C init that rejects
parameters."""

from __future__ import annotations

import re
import shutil
import subprocess

import pytest
from piezoctl.laws.controller import STATUS_BITS, Icsmc, backend
from piezoctl_core.errors import PiezoctlError
from piezoctl_core.protocol import load_protocol

UNKNOWN = "unknown error code"


def _err_codes(repo_root) -> dict[str, int]:
    text = (repo_root / "controller_c" / "include" / "pz" / "pz_protocol.h").read_text()
    codes = {m[1]: int(m[2]) for m in re.finditer(r"^#define PZ_ERR_(\w+) (\d+)\b", text, re.M)}
    assert len(codes) >= 15, codes
    return codes


@pytest.mark.parametrize("prec", ["f64", "f32"])
def test_err_str_names_every_defined_code_and_only_those(repo_root, prec):
    mod = backend(prec)

    def err_str(code: int) -> str:
        return mod.ffi.string(mod.lib.pz_err_str(code)).decode()

    codes = _err_codes(repo_root)
    docs = {e.name: e.doc for e in load_protocol().errors}
    assert set(codes) == set(docs)
    for name, code in codes.items():
        assert getattr(mod.lib, "PZ_ERR_" + name, code) == code  # the cdef has a few
        assert err_str(code) == docs[name] != UNKNOWN, name
        assert err_str(-code) == docs[name], name  # a codec's negative result
    for undefined in (max(codes.values()) + 1, 255, 1000, -1000, 2**31 - 1, -(2**31)):
        assert err_str(undefined) == UNKNOWN, undefined
    # the codec's own failures name their reason
    n = mod.ffi.new("size_t *")
    out = mod.ffi.new("uint8_t[8]")
    r = mod.lib.pz_cobs_decode(b"\x05\x01", 2, out, 8, n)
    assert r == -mod.lib.PZ_ERR_GARBAGE and err_str(r) == docs["GARBAGE"]


@pytest.mark.parametrize("prec", ["f64", "f32"])
def test_status_str_names_each_bit(prec):
    mod = backend(prec)

    def status_str(st: int) -> str:
        return mod.ffi.string(mod.lib.pz_status_str(st)).decode()

    assert status_str(0) == "ok"
    assert status_str(STATUS_BITS["FAULT_PARAM"]) == "invalid parameters"
    assert status_str(STATUS_BITS["FAULT_INPUT"] | STATUS_BITS["FAULT_UNINIT"]).startswith(
        "not initialised")
    assert status_str(0x0080) == "unknown fault"
    assert status_str(STATUS_BITS["STATUS_SATURATED"]) == "saturated"


def test_typedefs_one_per_convention(repo_root):
    text = (repo_root / "controller_c" / "include" / "pz" / "pz_types.h").read_text()
    assert "typedef uint32_t pz_status_t;" in text and "typedef int pz_err_t;" in text
    assert "const char *pz_status_str(pz_status_t status);" in text
    assert "const char *pz_err_str(pz_err_t err);" in text
    mod = backend("f64")
    assert mod.ffi.sizeof("pz_status_t") == 4 and mod.ffi.sizeof("pz_err_t") == mod.ffi.sizeof(
        "int")


@pytest.mark.parametrize("cc", ["cc", "arm-none-eabi-gcc"])
def test_status_source_compiles_warning_free(repo_root, tmp_path, cc):
    if shutil.which(cc) is None:
        pytest.skip(f"{cc} not installed")
    arch = (["-mcpu=cortex-m4", "-mthumb", "-mfpu=fpv4-sp-d16", "-mfloat-abi=hard",
             "-ffreestanding"] if cc.startswith("arm") else [])
    res = subprocess.run([cc, "-std=c11", "-Wall", "-Wextra", "-Werror", "-Wshadow",
                          "-Wconversion", "-Wno-sign-conversion", "-Os", *arch,
                          "-I", str(repo_root / "controller_c" / "include"), "-c",
                          str(repo_root / "controller_c" / "src" / "pz_status.c"), "-o",
                          str(tmp_path / "pz_status.o")], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    assert res.stderr == ""


@pytest.mark.parametrize("prec", ["f64", "f32"])
def test_init_rejection_says_what_the_status_means(paper_params, prec):
    """The error for a C init that refuses its parameters carries pz_status_str's words."""
    with pytest.raises(PiezoctlError) as ei:
        Icsmc(paper_params.with_(lam=-1e-5), precision=prec)
    msg = str(ei.value)
    assert "rejected" in msg
    assert "(status 0x0002: FAULT_PARAM: invalid parameters)" in msg, msg


def test_public_prototypes_use_the_typedefs(repo_root):
    """No public function of controller_c returns a bare uint32_t status or int result:
    the control functions return pz_status_t, the codec's int results pz_err_t."""
    inc = repo_root / "controller_c" / "include" / "pz"
    bare = []
    for h in sorted(inc.glob("*.h")):
        text = h.read_text().replace("\\\n", " ")
        bare += [f"{h.name}: {m[0].strip()}" for m in
                 re.finditer(r"^\s*(?:uint32_t|int) pz_[\w#]+\(", text, re.M)]
    assert not bare, bare
    ctrl = (inc / "pz_control.h").read_text()
    assert "pz_status_t pz_##law##_step(" in ctrl
    assert "pz_err_t pz_frame_decoder_feed(" in (inc / "pz_frame.h").read_text()
    assert "pz_err_t pz_msg_decode_words(" in (inc / "pz_protocol.h").read_text()
