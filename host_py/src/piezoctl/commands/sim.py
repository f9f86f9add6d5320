"""``piezoctl sim EXPERIMENT [--out DIR]``: the closed loop in process, with a verdict."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from piezoctl import cli_lab
from piezoctl.commands._common import add_command, add_lab_options, setup_logging
from piezoctl.logs.judge import flags_line

#: The line of ``piezoctl --help`` and the text of ``piezoctl sim --help``.
HELP = "run an experiment in process against the built-in emulator"
DESCRIPTION = (
    "Run EXPERIMENT (a TOML file, or the name of one in config/experiments) "
    "with the C controller in the loop and the emulated plant (full state feedback). "
    "Writes log.csv (t,r,y,u,... in SI units), metrics.json and plot.png to DIR, and "
    "prints a verdict: ok, unstable (diverged: non-finite, or the tip beyond the "
    "±1 mm sensor range) or saturated (the command at the voltage limit more than half "
    "of the last 10 % of the run), with two flags judged as robust --bench judges a "
    "corner: noisy (u noise, the rms of u above its low-pass, over 50 mV: exit 10) and "
    "out of range (the tip, charge or current beyond --front-end's range: exit 11), "
    "precedence unstable > noisy > out of range > saturated; the exit code says which, "
    "metrics.json has the figures (u_noise_V, du_p99_V, peak_*, flags). Every file the "
    "experiment "
    "names is validated before DIR is created. With a [learning] table (docs/learning.md) "
    "the learning feedforward runs in the loop (the C the target runs) and the run writes "
    "DIR/learning_table.csv and prints how far it learned and when and why it froze. "
    "Stopped by Ctrl-C, SIGTERM or SIGHUP, it "
    "writes the files of the samples done with the verdict interrupted (exit 130, 143, "
    "129)."
)


def cmd_sim(args: argparse.Namespace) -> int:
    """Run ``piezoctl sim``; returns the exit code (:mod:`piezoctl.exitcodes`).

    Every file is validated (:func:`piezoctl.setup.resolve`, once) before the output folder
    is created; the engine writes metrics.json once, with the verdict.
    """
    from piezoctl.preflight import warn_design_rate
    from piezoctl.setup import resolve

    exp, overrides = cli_lab.load_experiment(args.experiment, args)
    lopts = cli_lab.log_options(args, {"overrides": overrides})
    setup = resolve(exp, overrides, precision=args.precision or None, loop=args.engine,
                    front_end=args.front_end)
    exp = setup.experiment
    warn_design_rate(exp)
    from piezoctl.engines.learning_host import prepare

    prepare(setup)  # a [learning] table file that does not fit: refused before DIR exists
    out = Path(args.out) if args.out else Path("runs") / exp.name
    setup_logging(out, args.verbose)
    if exp.analysis is not None:  # e.g. [analysis] kind = "bode": no simulation
        from piezoctl.analysis.casestudies import run_analysis

        return run_analysis(exp, out)
    from piezoctl.engines.sim import simulate

    live = cli_lab.live_feed(args, exp, out)
    try:
        res = simulate(setup, out, progress=not args.quiet and live is None,
                       log_options=cli_lab.with_live(lopts, live), stop_on_interrupt=True)
    finally:
        if live is not None:
            live.close()
    m, verdict, figs = res.metrics, res.verdict, res.meta["verdict_figures"]
    print(f"{exp.name}: {m['n_samples']} steps in {res.wall_time_s:.1f} s wall")
    if not m["n_samples"]:
        print(f"  {verdict.line()}")
        return verdict.exit_code
    print(f"  peak |u| = {m['peak_abs_u_V']:.3f} V, max |du| = {m['max_abs_du_V']:.3f} V, "
          f"TV(u) = {m['total_variation_u_V']:.1f} V, at limit {m['time_at_limit_s']:.4f} s")
    print(f"  error: rms {m['rms_error_m'] * 1e6:.4f} um, peak {m['peak_abs_error_m'] * 1e6:.4f} um"
          f", final {m['final_error_m'] * 1e9:.3f} nm")
    if figs is not None:
        print(f"  {flags_line(figs)}")
    if "learning" in m:  # [learning]: how far it learned, when and why it froze
        from piezoctl.engines.learning_host import summary

        print(f"  {summary(m['learning'])}")
    print(f"  {verdict.line()}")
    print(f"  log:     {', '.join(str(out / f) for f in cli_lab.log_files(lopts))}")
    print(f"  metrics: {out / 'metrics.json'}")
    print(f"  plot:    {out / 'plot.png'}")
    if args.json:
        print(json.dumps({**m, "verdict": verdict.kind, "verdict_reason": verdict.reason},
                         indent=2))
    return verdict.exit_code


def _u_limit(exp) -> float:
    from piezoctl.engines.sim import build_controller

    return float(build_controller(exp).params.u_limit)


def _driven(exp) -> bool:
    from piezoctl.engines.sim import build_controller

    return bool(getattr(build_controller(exp), "driven", False))


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Register ``sim``."""
    s = add_command(subparsers, "sim", cmd_sim, help=HELP, description=DESCRIPTION)
    s.add_argument("experiment", help="experiment TOML file or preset name, e.g. "
                   "config/experiments/paper_step_disturbance.toml")
    s.add_argument("--out", metavar="DIR", help="output directory (default runs/<name>)")
    s.add_argument("--precision", choices=["f64", "f32"],
                   help="controller build: double (host default) or float (as on the MCU)")
    s.add_argument("--json", action="store_true", help="also print metrics as JSON")
    s.add_argument("--front-end", choices=["host", "target"], default="host",
                   help="the ranges the out of range flag judges the tip, charge and current "
                   "against: host (the ranges a host run faults on; default) or target (the "
                   "board's ADC, +-25.6 um, +-10.24 uC, +-102.4 uA)")
    s.add_argument("--engine", choices=["c", "python"], default="c",
                   help="c: the whole loop in C (default); python: the Python reference loop")
    add_lab_options(s, "live view while it runs (default: a window with a display, else a "
                    "status line)")
    return s
