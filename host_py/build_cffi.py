"""cffi (API mode) build of controller_c, twice: pz_real = double and pz_real = float.

The declarations below are checked by the C compiler against the real headers in
controller_c/include (API mode), so a drift between them is a build error, not a bug.
"""

from __future__ import annotations

from pathlib import Path

from cffi import FFI

ROOT = Path(__file__).resolve().parent.parent / "controller_c"
# The batch loop (host_py/csrc/pz_batch.c) steps the emulator's C plant, compiled in from
# its own sources (host -> emulator is the allowed direction; controller_c stays MCU-only).
HOST_CSRC = Path(__file__).resolve().parent / "csrc"
EMU_CSRC = Path(__file__).resolve().parent.parent / "hil_emulator" / "csrc"
# Compiled as one translation unit per precision (the sources are #included), so the
# float and double extensions never share object files in setuptools' build directory.
SOURCES = sorted(p.name for p in (ROOT / "src").glob("*.c"))
#: Host-only C (POSIX), after the target's sources: the emulator's plant, the batch engine and
#: the real-time loop. ``make -C host_py/csrc`` compiles the host_py/csrc files alone with the
#: strict flags (-Werror, both precisions).
HOST_SOURCES = ["pz_emu_plant.c", "pz_batch.c", "pz_rtloop.c"]

# Declarations for cffi live in host_py/cdef/*.cdef, one file per C header, concatenated in
# name order; "pz_real" is substituted per precision.
CDEF_DIR = Path(__file__).resolve().parent / "cdef"


def _cdef(real: str) -> str:
    files = [EMU_CSRC / "pz_emu_plant.cdef", *sorted(CDEF_DIR.glob("*.cdef"))]
    text = "\n".join(p.read_text() for p in files)
    return text.replace("PZ_REAL_T", real)


BENCH_SRC = """
void pz_bench_icsmc_run(pz_icsmc_t *inst, const pz_icsmc_input_t *in, pz_icsmc_output_t *out,
                        uint32_t n)
{
    for (uint32_t i = 0; i < n; ++i) (void)pz_icsmc_step(inst, &in[i], &out[i]);
}
"""


def _make(real: str, module: str, defines: list[tuple[str, str | None]]) -> FFI:
    ffi = FFI()
    ffi.cdef(_cdef(real))
    ffi.set_source(
        module,
        "".join(f'#include "{name}"\n' for name in SOURCES)
        + "".join(f'#include "{name}"\n' for name in HOST_SOURCES) + BENCH_SRC,
        include_dirs=[str(ROOT / "include"), str(ROOT / "src"), str(HOST_CSRC), str(EMU_CSRC)],
        # _GNU_SOURCE before the first system header: host_py/csrc/pz_rtloop.c needs ppoll
        define_macros=[*defines, ("_POSIX_C_SOURCE", "200809L"), ("_GNU_SOURCE", "1")],
        # no fused multiply-add: the plant rounds like its Python reference
        extra_compile_args=["-std=c11", "-O2", "-Wall", "-Wextra", "-ffp-contract=off"],
        libraries=["m"],
    )
    return ffi


ffi_f64 = _make("double", "piezoctl._pz_f64", [("PZ_REAL_DOUBLE", "1")])
ffi_f32 = _make("float", "piezoctl._pz_f32", [])

if __name__ == "__main__":
    for f in (ffi_f64, ffi_f32):
        f.compile(verbose=True)
