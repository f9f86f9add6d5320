"""cffi (API mode) build of controller_c, twice: pz_real = double and pz_real = float.

The declarations below are checked by the C compiler against the real headers in
controller_c/include (API mode), so a drift between them is a build error, not a bug.
"""

from __future__ import annotations

from pathlib import Path

from cffi import FFI

ROOT = Path(__file__).resolve().parent.parent / "controller_c"
# Compiled as one translation unit per precision (the sources are #included), so the
# float and double extensions never share object files in setuptools' build directory.
SOURCES = sorted(p.name for p in (ROOT / "src").glob("*.c"))

CDEF = """
typedef {real} pz_real;
#define PZ_MRC_MAX_ELEMENTS ...
#define PZ_OK ...
#define PZ_FAULT_INPUT ...
#define PZ_FAULT_PARAM ...
#define PZ_FAULT_STATE ...
#define PZ_FAULT_NUMERIC ...
#define PZ_FAULT_UNINIT ...
#define PZ_STATUS_SATURATED ...
#define PZ_STATUS_INT_HELD ...
#define PZ_FAULT_MASK ...

typedef struct {{
    uint32_t n_elements;
    pz_real beta[8];
    pz_real e_rc[8];
    pz_real gamma;
    pz_real h_p;
    pz_real area;
}} pz_mrc_params_t;
typedef struct {{ pz_real d_b[8]; ...; }} pz_mrc_t;
uint32_t pz_mrc_init(pz_mrc_t *inst, const pz_mrc_params_t *params);
void pz_mrc_reset(pz_mrc_t *inst);
pz_real pz_mrc_update(pz_mrc_t *inst, pz_real charge);
pz_real pz_mrc_peek(const pz_mrc_t *inst, pz_real charge);
uint32_t pz_mrc_check_params(const pz_mrc_params_t *params);

typedef struct {{
    pz_real Ts;
    pz_real phi_l;
    pz_real c[5];
    pz_real cb_bar;
    pz_real alpha_bar[4];
    pz_real alpha_sup[4];
    pz_real delta[4];
    pz_real beta_bar;
    pz_real beta_sup;
    pz_real gamma_bar;
    pz_real gamma_sup;
    pz_real gamma_inf;
    pz_real delta_d;
    pz_real lambda;
    pz_real u_limit;
    uint32_t use_fhat;
    uint32_t antiwindup;
    pz_mrc_params_t mrc;
}} pz_icsmc_params_t;
typedef struct {{ pz_real x[4]; pz_real r; }} pz_icsmc_input_t;
typedef struct {{
    pz_real u; pz_real u_unsat; pz_real s; pz_real z; pz_real fhat; uint32_t status;
}} pz_icsmc_output_t;
typedef struct {{ pz_real z_hi; pz_real z_lo; uint32_t status; ...; }} pz_icsmc_t;
uint32_t pz_icsmc_init(pz_icsmc_t *inst, const pz_icsmc_params_t *params);
void pz_icsmc_reset(pz_icsmc_t *inst);
uint32_t pz_icsmc_step(pz_icsmc_t *inst, const pz_icsmc_input_t *in, pz_icsmc_output_t *out);
uint32_t pz_icsmc_check_params(const pz_icsmc_params_t *params);

/* Batch helpers for tests and benchmarks: many steps in one call. */
void pz_bench_icsmc_run(pz_icsmc_t *inst, const pz_icsmc_input_t *in, pz_icsmc_output_t *out,
                        uint32_t n);
"""

BENCH_SRC = """
void pz_bench_icsmc_run(pz_icsmc_t *inst, const pz_icsmc_input_t *in, pz_icsmc_output_t *out,
                        uint32_t n)
{
    for (uint32_t i = 0; i < n; ++i) (void)pz_icsmc_step(inst, &in[i], &out[i]);
}
"""


def _make(real: str, module: str, defines: list[tuple[str, str | None]]) -> FFI:
    ffi = FFI()
    ffi.cdef(CDEF.format(real=real))
    ffi.set_source(
        module,
        "".join(f'#include "{name}"\n' for name in SOURCES) + BENCH_SRC,
        include_dirs=[str(ROOT / "include"), str(ROOT / "src")],
        define_macros=defines,
        extra_compile_args=["-std=c11", "-O2", "-Wall", "-Wextra"],
    )
    return ffi


ffi_f64 = _make("double", "piezoctl._pz_f64", [("PZ_REAL_DOUBLE", "1")])
ffi_f32 = _make("float", "piezoctl._pz_f32", [])

if __name__ == "__main__":
    for f in (ffi_f64, ffi_f32):
        f.compile(verbose=True)
