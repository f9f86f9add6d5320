"""Simulation kernel: the paper run in C against real time, the Python loop and
``scipy.integrate.solve_ivp``; robust over 256 corners; sweep throughput and the parallel
efficiency of 2 Dask workers. Ratios are measured in the same run (the machine's load
moves every figure; the ratios less). Not a test: ``make bench`` or
``python benchmarks/bench_sim.py [--quick] [--sweep-points N]``.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
from _timing import best_of
from piezoctl.engines.sim import simulate
from piezoctl_core.experiment import Experiment
from piezoctl_emulator.cplant import CPlant
from piezoctl_emulator.plant import Plant
from piezoctl_emulator.presets import load_plant
from scipy.integrate import solve_ivp

IVP_PERIODS = 5000  # 0.5 s of the paper run for solve_ivp


def paper_run(repeat: int) -> dict[str, float]:
    """One 5 s paper run at 10 kHz: C engine, Python engine; the plant alone in C, in
    Python and by solve_ivp (RK45, rtol 1e-7, max_step Ts) on the same input. solve_ivp
    takes minutes for the whole run, so it and the C plant it is compared with integrate
    the first ``IVP_PERIODS`` periods (the step response, the stiffest part)."""
    exp = Experiment.load("paper_step_disturbance")
    res = simulate(exp, engine="c")
    t_c = best_of(lambda: simulate(exp, engine="c"), repeat)
    with tempfile.TemporaryDirectory() as d:
        t_c_files = best_of(lambda: simulate(exp, Path(d) / "c", engine="c"), 1)
    t_py = best_of(lambda: simulate(exp, engine="python"), 1)

    u, f_m = res.log["u"].copy(), res.log["F_m"].copy()
    params, hyst = load_plant(exp.plant)
    Ts, n = exp.Ts, exp.n_steps

    def c_plant() -> np.ndarray:
        p = CPlant(params, hyst, Ts, exp.substeps)
        return p.run(u, f_m)

    x_c = c_plant()
    t_plant_c = best_of(c_plant, repeat)

    def py_plant() -> None:
        p = Plant(params, hyst.copy(), Ts, exp.substeps)
        for a, b in zip(u.tolist(), f_m.tolist(), strict=True):
            p.step(a, b)

    t_plant_py = best_of(py_plant, 1)

    # solve_ivp on eq. (8) with the same held input; f(Q) with the virgin slider memory
    # (the paper plant's charge stays far inside the elastic range: no slip in this run)
    h = hyst.copy()
    im, iL = 1.0 / params.m, 1.0 / params.L
    p_ = params

    def rhs(t: float, x: np.ndarray) -> list[float]:
        k = min(int(t / Ts + 1e-9), n - 1)
        q, v, Q, current = x
        return [v, (-p_.k * q - p_.g * v - p_.k1 * Q + f_m[k]) * im, current,
                (u[k] - p_.R * current - p_.k2 * Q - p_.k3 * q - h.voltage(Q)) * iL]

    m = IVP_PERIODS
    t_eval = (np.arange(m) + 1) * Ts
    sol = {}

    def ivp() -> None:
        sol["s"] = solve_ivp(rhs, (0.0, m * Ts), np.zeros(4), method="RK45", t_eval=t_eval,
                             rtol=1e-7, atol=[1e-13, 1e-11, 1e-15, 1e-13], max_step=Ts)

    def c_plant_m() -> None:
        CPlant(params, hyst, Ts, exp.substeps).run(u[:m], f_m[:m])

    t_ivp = best_of(ivp, 1)
    t_plant_c_m = best_of(c_plant_m, repeat)
    y_ivp = sol["s"].y[0] * params.phi_l
    y_c = x_c[:m, 0] * params.phi_l
    return {"duration_s": exp.duration, "c_engine_s": t_c, "c_engine_with_files_s": t_c_files,
            "python_engine_s": t_py, "plant_c_s": t_plant_c, "plant_python_s": t_plant_py,
            "solve_ivp_s": t_ivp, "plant_c_ivp_span_s": t_plant_c_m,
            "ivp_nfev": float(sol["s"].nfev),
            "ivp_vs_c_max_rel_dev": float(np.max(np.abs(y_ivp - y_c)) / np.max(np.abs(y_c)))}


def robust_corners() -> dict[str, float]:
    """``piezoctl robust icsmc_paper`` with its default nonlinear runs (2 s each)."""
    from piezoctl.analysis.robust import analyse
    from piezoctl_core.experiment import Reference

    exp = replace(Experiment.load("paper_step_disturbance"), name="robust_step", duration=2.0,
                  disturbance={"kind": "none"},
                  reference=Reference(kind="step", amplitude=1e-5, t0=0.1))
    t0 = time.perf_counter()
    res = analyse("icsmc_paper", "paper", experiment=exp, nonlinear=True)
    return {"robust_256_s": time.perf_counter() - t0, "robust_unstable": float(res.n_unstable)}


def sweep_efficiency(n_points: int) -> dict[str, float]:
    """Wall time of an ``n_points`` paper_box_montecarlo sweep with 1 and 2 LocalCluster
    workers (cluster start-up excluded), and in this process without Dask."""
    from distributed import Client, LocalCluster
    from piezoctl.analysis.sweep import load_sweep, run_sweep

    spec = load_sweep("paper_box_montecarlo").with_n(n_points)
    out: dict[str, float] = {}
    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        run_sweep(spec, Path(d) / "serial", workers=0, progress=False, log=lambda m: None)
        out["sweep_in_process_s"] = time.perf_counter() - t0
        for k in (1, 2):
            with LocalCluster(n_workers=k, threads_per_worker=1, processes=True,
                              dashboard_address=None) as cluster, Client(cluster) as client:
                client.run(lambda: __import__("piezoctl.analysis.sweep"))  # warm imports
                t0 = time.perf_counter()
                run_sweep(spec, Path(d) / f"w{k}", client=client, progress=False,
                          log=lambda m: None)
                out[f"sweep_{k}_workers_s"] = time.perf_counter() - t0
    out["parallel_efficiency_2"] = out["sweep_1_workers_s"] / (2 * out["sweep_2_workers_s"])
    return out


def Ts_of(r: dict[str, float]) -> float:
    """Control period of the paper run (s)."""
    return r["duration_s"] / 50_000


def emulator_period() -> dict[str, float]:
    """Per-period cost of the emulated bench in lockstep (decoded VoltageCommand in,
    amplifier, disturbance, plant, sensors, Measurement out) with each plant."""
    from piezoctl_emulator.bench import EmulatedBench

    exp = Experiment.load("paper_step_disturbance")
    out = {}
    for engine in ("c", "python"):
        b = EmulatedBench(exp, clock="lockstep", plant_engine=engine)
        n = 20_000

        def run(b=b, n=n) -> None:
            k0 = b.k
            for k in range(n):
                b.handle("VoltageCommand", {"voltage": 1.0}, k0 + k, 0.0)

        out[engine] = best_of(run, 1) / n
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--quick", action="store_true", help="skip robust and the sweep")
    ap.add_argument("--sweep-points", type=int, default=64)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    r = paper_run(args.repeat)
    d = r["duration_s"]
    print(f"paper run ({d:g} s at 10 kHz, 50,000 steps):")
    print(f"  C engine (in memory)      {r['c_engine_s'] * 1e3:8.1f} ms  "
          f"{d / r['c_engine_s']:7.0f}x real time")
    print(f"  C engine + log/plot files {r['c_engine_with_files_s'] * 1e3:8.1f} ms  "
          f"{d / r['c_engine_with_files_s']:7.1f}x real time")
    print(f"  Python engine             {r['python_engine_s'] * 1e3:8.1f} ms  "
          f"{d / r['python_engine_s']:7.1f}x real time  "
          f"(C engine {r['python_engine_s'] / r['c_engine_s']:.0f}x faster)")
    print(f"  plant alone, C            {r['plant_c_s'] * 1e3:8.1f} ms  "
          f"({r['plant_c_s'] / 5e4 * 1e6:.2f} us/period)")
    print(f"  plant alone, Python       {r['plant_python_s'] * 1e3:8.1f} ms  "
          f"({r['plant_python_s'] / 5e4 * 1e6:.1f} us/period)")
    print(f"  plant, solve_ivp RK45, first {IVP_PERIODS} periods {r['solve_ivp_s'] * 1e3:.1f} ms "
          f"vs C plant {r['plant_c_ivp_span_s'] * 1e3:.2f} ms: C "
          f"{r['solve_ivp_s'] / r['plant_c_ivp_span_s']:.0f}x faster "
          f"({r['ivp_nfev']:.0f} evaluations, max |y_ivp - y_C| / max |y| = "
          f"{r['ivp_vs_c_max_rel_dev']:.1e}); per simulated second the C closed loop is "
          f"{r['solve_ivp_s'] / (IVP_PERIODS * Ts_of(r)) / (r['c_engine_s'] / d):.0f}x "
          f"faster than solve_ivp on the plant alone")
    e = emulator_period()
    print(f"emulated bench, one lockstep period (handle VoltageCommand -> Measurement): "
          f"C plant {e['c'] * 1e6:.1f} us, Python plant {e['python'] * 1e6:.1f} us "
          f"(10 kHz leaves 100 us)")
    if args.quick:
        return
    rb = robust_corners()
    print(f"robust icsmc_paper, 256 corners + 2 s nonlinear runs: {rb['robust_256_s']:.1f} s "
          f"({rb['robust_unstable']:.0f} unstable)")
    s = sweep_efficiency(args.sweep_points)
    n = args.sweep_points
    print(f"sweep paper_box_montecarlo, {n} points (5 s runs): in process "
          f"{s['sweep_in_process_s']:.1f} s, 1 worker {s['sweep_1_workers_s']:.1f} s, "
          f"2 workers {s['sweep_2_workers_s']:.1f} s -> parallel efficiency "
          f"{s['parallel_efficiency_2']:.0%}; 10,000 points at this rate: "
          f"{1e4 / n * s['sweep_2_workers_s'] / 60:.1f} min")
    sys.stdout.flush()
    if not math.isfinite(s["parallel_efficiency_2"]):  # pragma: no cover
        sys.exit(1)


if __name__ == "__main__":
    main()
