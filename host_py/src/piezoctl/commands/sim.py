"""``piezoctl sim EXPERIMENT [--out DIR]``: the closed loop in process, with a verdict."""

from __future__ import annotations

import argparse
import json
from dataclasses import dataclass, replace
from pathlib import Path

from piezoctl import cli_lab
from piezoctl.commands._common import add_command, add_lab_options, setup_logging

#: The line of ``piezoctl --help`` and the text of ``piezoctl sim --help``.
HELP = "run an experiment in process against the built-in emulator"
DESCRIPTION = (
    "Run EXPERIMENT (a TOML file, or the name of one in config/experiments) "
    "with the C controller in the loop and the emulated plant (full state feedback). "
    "Writes log.csv (t,r,y,u,... in SI units), metrics.json and plot.png to DIR, and "
    "prints a verdict: ok, unstable (diverged: non-finite, or the tip beyond the "
    "±1 mm sensor range) or saturated (the command at the voltage limit more than half "
    "of the last 10 % of the run); the exit code says which. Every file the experiment "
    "names is validated before DIR is created. Stopped by Ctrl-C, SIGTERM or SIGHUP, it "
    "writes the files of the samples done with the verdict interrupted (exit 130, 143, "
    "129)."
)


def cmd_sim(args: argparse.Namespace) -> int:
    """Run ``piezoctl sim``; returns the exit code (:mod:`piezoctl.exitcodes`).

    Every file is validated before the output folder is created.
    """
    from piezoctl.preflight import check_experiment, warn_design_rate

    exp, overrides = cli_lab.load_experiment(args.experiment, args)
    lopts = cli_lab.log_options(args, {"overrides": overrides})
    if args.precision:
        exp = replace(exp, precision=args.precision)
    check_experiment(exp)
    warn_design_rate(exp)
    out = Path(args.out) if args.out else Path("runs") / exp.name
    setup_logging(out, args.verbose)
    if exp.analysis is not None:  # e.g. [analysis] kind = "bode": no simulation
        from piezoctl.casestudies import run_analysis

        return run_analysis(exp, out)
    from piezoctl.sim import simulate
    from piezoctl.verdict import sim_verdict

    live = cli_lab.live_feed(args, exp, out)
    try:
        res = simulate(exp, out, progress=not args.quiet and live is None, engine=args.engine,
                       log_options=cli_lab.with_live(lopts, live), stop_on_interrupt=True)
    finally:
        if live is not None:
            live.close()
    cli_lab.record_overrides(out / "metrics.json", overrides)
    m = res.metrics
    u_limit = _u_limit(exp)
    verdict = sim_verdict(res.log, u_limit) if not res.stopped else Interrupted(
        f"{m['reason']} at sample {m['n_samples']} of {exp.n_steps}", res.stopped)
    _record_verdict(out / "metrics.json", verdict)
    print(f"{exp.name}: {m['n_samples']} steps in {res.wall_time_s:.1f} s wall")
    if not m["n_samples"]:
        print(f"  {verdict.line()}")
        return verdict.exit_code
    print(f"  peak |u| = {m['peak_abs_u_V']:.3f} V, max |du| = {m['max_abs_du_V']:.3f} V, "
          f"TV(u) = {m['total_variation_u_V']:.1f} V, at limit {m['time_at_limit_s']:.4f} s")
    print(f"  error: rms {m['rms_error_m'] * 1e6:.4f} um, peak {m['peak_abs_error_m'] * 1e6:.4f} um"
          f", final {m['final_error_m'] * 1e9:.3f} nm")
    print(f"  {verdict.line()}")
    print(f"  log:     {', '.join(str(out / f) for f in cli_lab.log_files(lopts))}")
    print(f"  metrics: {out / 'metrics.json'}")
    print(f"  plot:    {out / 'plot.png'}")
    if args.json:
        print(json.dumps({**m, "verdict": verdict.kind, "verdict_reason": verdict.reason},
                         indent=2))
    return verdict.exit_code


@dataclass(frozen=True)
class Interrupted:
    """The verdict of a run stopped by Ctrl-C, SIGTERM or SIGHUP (:mod:`piezoctl.signals`):
    its log, metrics and plot hold the samples done."""

    reason: str
    exit_code: int
    kind: str = "interrupted"

    def line(self) -> str:
        """``verdict: interrupted (terminated (SIGTERM) at sample k of n)``."""
        return f"verdict: {self.kind} ({self.reason})"


def _u_limit(exp) -> float:
    from piezoctl.sim import build_controller

    return float(build_controller(exp).params.u_limit)


def _record_verdict(path: Path, verdict) -> None:
    data = json.loads(path.read_text())
    data.update(verdict=verdict.kind, verdict_reason=verdict.reason,
                verdict_exit_code=verdict.exit_code)
    path.write_text(json.dumps(data, indent=2) + "\n")


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Register ``sim``."""
    s = add_command(subparsers, "sim", cmd_sim, help=HELP, description=DESCRIPTION)
    s.add_argument("experiment", help="experiment TOML file or preset name, e.g. "
                   "config/experiments/paper_step_disturbance.toml")
    s.add_argument("--out", metavar="DIR", help="output directory (default runs/<name>)")
    s.add_argument("--precision", choices=["f64", "f32"],
                   help="controller build: double (host default) or float (as on the MCU)")
    s.add_argument("--json", action="store_true", help="also print metrics as JSON")
    s.add_argument("--engine", choices=["c", "python"], default="c",
                   help="c: the whole loop in C (default); python: the Python reference loop")
    add_lab_options(s, "live view while it runs (default: a window with a display, else a "
                    "status line)")
    return s
