"""cffi (API mode) build of the emulator's C plant, ``hil_emulator/csrc/pz_emu_plant.c``.

Written for the emulator, independently of ``controller_c``; the Python plant
(``piezoctl_emulator.plant.Plant``) stays the reference it is tested against. The host
package compiles the same source into its batch loop (host -> emulator is the allowed
direction of dependency).
"""

from __future__ import annotations

from pathlib import Path

from cffi import FFI

CSRC = Path(__file__).resolve().parent / "csrc"
#: Flags shared with the host's build: no fused multiply-add, so C and Python round alike.
CFLAGS = ["-std=c11", "-O2", "-Wall", "-Wextra", "-Werror", "-ffp-contract=off"]

ffi = FFI()
ffi.cdef((CSRC / "pz_emu_plant.cdef").read_text())
ffi.set_source(
    "piezoctl_emulator._pz_plant",
    '#include "pz_emu_plant.c"\n',
    include_dirs=[str(CSRC)],
    extra_compile_args=CFLAGS,
    libraries=["m"],
)

if __name__ == "__main__":
    ffi.compile(verbose=True)
