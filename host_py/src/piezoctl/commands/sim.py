"""``piezoctl sim EXPERIMENT [--out DIR]``: the closed loop in process, with a verdict."""

from __future__ import annotations

import argparse
import json
import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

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
    "of the last 10 % of the run), with two flags judged as robust --bench judges a "
    "corner: noisy (u noise, the rms of u above its low-pass, over 50 mV: exit 10) and "
    "out of range (the tip, charge or current beyond --front-end's range: exit 11), "
    "precedence unstable > noisy > out of range > saturated; the exit code says which, "
    "metrics.json has the figures (u_noise_V, du_p99_V, peak_*, flags). Every file the "
    "experiment "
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
    from piezoctl.engines.sim import simulate
    from piezoctl.logs.verdict import sim_verdict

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
    figs = None
    if res.stopped:
        verdict = Interrupted(f"{m['reason']} at sample {m['n_samples']} of {exp.n_steps}",
                              res.stopped)
    else:
        verdict, figs = judge_with_flags(exp, res.log, sim_verdict(res.log, u_limit),
                                         front_end=args.front_end)
    _record_verdict(out / "metrics.json", verdict, figs)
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
    from piezoctl.engines.sim import build_controller

    return float(build_controller(exp).params.u_limit)


def judge_with_flags(exp, log, law, *, front_end: str = "host", slew_v_per_s: float = math.inf,
                     not_logged=()) -> tuple[Any, dict[str, Any]]:
    """The verdict of a finished ``sim`` / ``run``: the law's own (``law``) with the flags
    of :func:`piezoctl.logs.verdict.log_flags` (noisy, out of range; the precedence of
    :data:`piezoctl.logs.verdict.PRECEDENCE`), and the figures for metrics.json (with
    ``flags``: the kinds raised).

    Parameters
    ----------
    exp : Experiment
        The experiment run.
    log : mapping of str to numpy.ndarray
        The run's log.
    law : Verdict
        The law's own verdict.
    front_end : {"host", "target"}, optional
        The front end whose ranges flag ``out of range`` (``--front-end``).
    slew_v_per_s : float, optional
        The amplifier's slew rate [V/s] (inf: none).
    not_logged : sequence of str, optional
        Columns the run does not log (NaN by construction, not judged).
    """
    from piezoctl.logs.verdict import FrontEnd, log_flags, with_flags

    f_ref = float(getattr(exp.reference, "frequency", 0.0) or 0.0)
    driven = _driven(exp)
    fe = FrontEnd.target() if front_end == "target" else FrontEnd.host()
    figs, flags = log_flags(log, exp.Ts, f_ref=f_ref, slew_v_per_s=slew_v_per_s,
                            front_end=fe, judge_noise=not driven, not_logged=not_logged,
                            u_limit=_u_limit(exp))
    figs["flags"] = [f.kind for f in flags]
    return with_flags(law, *flags), figs


def _driven(exp) -> bool:
    from piezoctl.engines.sim import build_controller

    return bool(getattr(build_controller(exp), "driven", False))


def flags_line(figs: dict[str, Any]) -> str:
    """``u noise 38.6 mV rms (limit 50 mV), |du| p99 0.13 V; peak tip 10 um, ... (host
    front end ±1000 um, ...)``: the figures behind the noisy / out of range flags."""
    fe = figs["front_end"]

    def um(v: float | None) -> str:
        return "-" if v is None else f"{v * 1e6:.4g}"

    noise = ("u noise not judged (open-loop drive)" if figs["u_noise_V"] is None else
             f"u noise {figs['u_noise_V'] * 1e3:.3f} mV rms (limit "
             f"{figs['u_noise_limit_V'] * 1e3:.4g} mV)")
    slew = figs["slew_limit_V_per_s"]
    return (f"{noise}, |du| p99 {figs['du_p99_V']:.3g} V per sample"
            + (f" (slew {slew * 1e-6:g} V/us)" if slew else "")
            + f"; peak tip {um(figs['peak_tip_m'])} um, charge {um(figs['peak_charge_C'])} uC, "
            f"current {um(figs['peak_current_A'])} uA ({fe['name']} front end "
            f"±{um(fe['tip_m'])} um, ±{um(fe['charge_c'])} uC, ±{um(fe['current_a'])} uA)"
            f"; flags: {', '.join(figs['flags']) or 'none'}")


def _record_verdict(path: Path, verdict, figs: dict[str, Any] | None = None) -> None:
    data = json.loads(path.read_text())
    if figs is not None:  # the flags' figures (noisy, out of range) beside the verdict
        data.update(figs, noisy="noisy" in figs["flags"],
                    out_of_range="out of range" in figs["flags"])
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
    s.add_argument("--front-end", choices=["host", "target"], default="host",
                   help="the ranges the out of range flag judges the tip, charge and current "
                   "against: host (the ranges a host run faults on; default) or target (the "
                   "board's ADC, +-25.6 um, +-10.24 uC, +-102.4 uA)")
    s.add_argument("--engine", choices=["c", "python"], default="c",
                   help="c: the whole loop in C (default); python: the Python reference loop")
    add_lab_options(s, "live view while it runs (default: a window with a display, else a "
                    "status line)")
    return s
