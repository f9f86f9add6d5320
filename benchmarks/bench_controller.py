"""Time per ICSMC step: C loop, C through cffi from Python, and pure numpy.

Ratios are against the C loop measured in the same run, so they mean something on any
machine. Not a test: run with `make bench`.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from _timing import best_of  # noqa: E402
from piezoctl.laws.controller import Icsmc, IcsmcParams  # noqa: E402

from tests.reference.icsmc_reference import ReferenceICSMC  # noqa: E402


def main(n: int = 20_000) -> None:
    params = IcsmcParams.from_toml("icsmc_paper", Ts=1e-4)
    rng = np.random.default_rng(0)
    x = rng.normal(size=(n, 4)) * np.array([2e-4, 2e-2, 4e-6, 2e-4])
    r = np.full(n, 1e-5)
    rows = []
    for prec in ("f64", "f32"):
        c = Icsmc(params, prec)
        ffi, lib = c.ffi, c.lib
        ins = ffi.new("pz_icsmc_input_t[]", n)
        outs = ffi.new("pz_icsmc_output_t[]", n)
        for i in range(n):
            ins[i].x[0:4] = list(x[i])
            ins[i].r = r[i]
        t_c = best_of(lambda: lib.pz_bench_icsmc_run(c._inst, ins, outs, n), 5) / n
        rows.append((f"C loop ({prec})", t_c))
        xl = x.tolist()
        t_py = best_of(lambda: [c.step(xi, 1e-5) for xi in xl], 5) / n
        rows.append((f"cffi Icsmc.step from Python ({prec})", t_py))
        inst, i1, o1 = c._inst, ffi.new("pz_icsmc_input_t *"), ffi.new("pz_icsmc_output_t *")
        t_raw = best_of(lambda: [lib.pz_icsmc_step(inst, i1, o1) for _ in range(n)], 5) / n
        rows.append((f"raw cffi call, no marshalling ({prec})", t_raw))

    ref = ReferenceICSMC.from_params(params)
    t_np = best_of(lambda: [ref.step(xi, 1e-5, 0.0) for xi in x], repeat=3) / n
    rows.append(("pure numpy (tests/reference, no fhat)", t_np))

    base = rows[0][1]
    print(f"ICSMC + MRC (4 elements) step, {n} steps, best of 5")
    print(f"{'implementation':44s} {'time/step':>12s} {'x C loop f64':>13s}")
    for name, t in rows:
        print(f"{name:44s} {t * 1e6:9.3f} us {t / base:12.1f}x")


if __name__ == "__main__":
    main()
