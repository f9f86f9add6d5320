"""``piezoctl robust CONTROLLER [--plant P]``: every corner of the uncertainty box, with
verdicts that tell unstable from slow."""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from piezoctl_core.config import ConfigError

from piezoctl.commands._common import add_command, setup_logging

#: The line of ``piezoctl --help`` and the text of ``piezoctl robust --help``.
HELP = "stability at every corner of the parameter uncertainty box"
DESCRIPTION = (
    "Closed-loop stability of CONTROLLER at all 2^8 corners of the box "
    "(m, g, k, k1, L, R, k2, k3 each at 1 +- REL): eigenvalues of the linearized "
    "discrete loop (the C controller's own Jacobian) and a nonlinear 10 um step run per "
    "corner. Each corner gets a verdict: unstable (a pole outside the unit circle), "
    "saturated (linearly stable, but the run ends at the voltage limit), not settled "
    "(stable, but the error is above --settle-tol at the end of the run: too slow for "
    "--duration) or ok. On a plant with [modes] the linearized loop has every mode "
    "(the law on the sensors, its [filter] stage) and a corner is also unstable when a "
    "higher mode spills over; the box scales every mode's m, g, k, k1, k3 as mode 1's. "
    "Writes corners.txt and robust.png; the exit code is the worst "
    "verdict present. With --bench and/or --observer, each corner runs through the chain "
    "instead (piezoctl.analysis.robust_chain): the C loop with the observer reading the bench's "
    "sensors (seeded noise, gain errors, drift, quantisation, as run --transport inproc "
    "--bench B) and the amplifier's bandwidth, slew rate and rails before the plant, plus "
    "the linearized chain (plant, observer, amplifier, command delay) at the origin and at "
    "+-the step; two more verdicts: noisy (u noise above 50 mV rms, exit 10) and out of "
    "range (the command slews beyond the amplifier on more than 1 %% of the samples, or a "
    "reading leaves the --front-end's range, exit 11). Precedence: unstable > noisy > out "
    "of range > saturated > not settled. Writes corners.txt and robust.json (every corner's "
    "figures)."
)

#: The rate the analysis runs at [Hz] (the paper's).
RATE_HZ = 1e4


def _check_args(args: argparse.Namespace) -> None:
    from piezoctl_core.experiment import STEPS_MAX

    if not (math.isfinite(args.rel) and 0 < args.rel < 1):
        raise ConfigError("--rel", None, f"must be in (0, 1), got {args.rel!r}")
    if not (math.isfinite(args.duration) and 0.01 <= args.duration <= STEPS_MAX / RATE_HZ):
        raise ConfigError("--duration", None, f"must be in 0.01..{STEPS_MAX / RATE_HZ:g} s, "
                          f"got {args.duration!r}")
    if not (math.isfinite(args.settle_tol) and args.settle_tol > 0):
        raise ConfigError("--settle-tol", None, f"must be > 0, got {args.settle_tol!r}")
    from piezoctl_core.experiment import COMMAND_DELAY_MAX

    if args.delay is not None and not 0 <= args.delay <= COMMAND_DELAY_MAX:
        raise ConfigError("--delay", None, f"must be 0..{COMMAND_DELAY_MAX} periods, got "
                          f"{args.delay!r}")


def cmd_robust(args: argparse.Namespace) -> int:
    """Run ``piezoctl robust``; returns the exit code (:mod:`piezoctl.exitcodes`): 0 all ok,
    6 a corner is linearly unstable, 7 a stable corner rides the rails, 8 stable corners do
    not settle within the run; through the chain (``--bench``/``--observer``) also 10
    noisy and 11 out of range (the worst present wins, :data:`piezoctl.logs.verdict.PRECEDENCE`)."""
    import json
    from dataclasses import replace

    from piezoctl.analysis.robust import analyse, plot_robust
    from piezoctl.cli_lab import load_experiment
    from piezoctl.engines.sim import Progress
    from piezoctl.logs.verdict import EXIT_CODES, worst
    from piezoctl.preflight import check_controller, check_plant

    _check_args(args)
    if args.bench is not None or args.observer is not None:
        return _robust_chain(args)
    # the nonlinear run: the paper's 10 um step without disturbance (--set changes it)
    base, overrides = load_experiment("paper_step_disturbance", args, base={
        "experiment.name": "robust_step", "experiment.duration": args.duration,
        "experiment.rate_hz": RATE_HZ, "disturbance": {"kind": "none"},
        "reference": {"kind": "step", "amplitude": 1e-5, "t0": 0.1}})
    rate_hz = base.rate_hz
    # every corner is simulated at rate_hz: the fastest corner must be resolved too
    check_plant(args.plant, 1.0 / rate_hz, base.substeps,
                margin=((1 + args.rel) / (1 - args.rel)) ** 2)
    check_controller(args.controller, 1.0 / rate_hz)
    exp = None if args.linear_only else replace(base, plant=args.plant)
    out = Path(args.out) if args.out else Path("runs") / f"robust_{Path(args.controller).stem}"
    setup_logging(out, args.verbose)
    bar = Progress("robust", 2 ** 8, enabled=not args.quiet)
    delay = base.command_delay if args.delay is None else args.delay
    amp = abs(float(base.reference.amplitude))
    # with a delay, each corner is also linearized at the rest states of +-the step
    res = analyse(args.controller, args.plant, rel=args.rel, rate_hz=rate_hz, experiment=exp,
                  nonlinear=exp is not None, settle_tol=args.settle_tol,
                  progress=lambda done, total: bar.update(done), engine=args.engine,
                  delay=delay, levels=(amp, -amp) if delay and amp else ())
    res.duration_s = exp.duration if exp is not None else None
    table = res.table()
    (out / "corners.txt").write_text(table + "\n")
    plot_robust(res, out / "robust.png")
    record = {
        "controller": str(args.controller), "plant": args.plant, "rel": args.rel,
        "rate_hz": rate_hz, "command_delay": res.delay, "summary": res.summary(),
        "overrides": overrides}
    wm = res.worst_modal()
    if wm is not None:  # a beam with higher modes: the loop with every mode (spillover)
        record["modes"] = {"n_modes": res.n_modes, "filter_sections": res.filter_sections,
                           "unstable_corners": sum(c.modal_spectral_radius >= 1.0
                                                   for c in res.corners),
                           "worst_spectral_radius": wm.modal_spectral_radius,
                           "worst_pole_hz": wm.worst_pole_hz, "worst_corner": wm.label()}
    (out / "robust.json").write_text(json.dumps(record, indent=2, default=str) + "\n")
    print("\n".join(table.splitlines()[:2]))
    verdicts = [res.verdict(c) for c in res.corners]
    for c, v in zip(res.corners, verdicts, strict=True):
        if v.kind != "ok":
            print(f"  {v.kind}: #{c.index} {c.label()} ({v.reason})")
    kind = worst(verdicts)
    print(f"verdict: {kind} ({res.summary()})")
    print(f"  table: {out / 'corners.txt'}\n  plot:  {out / 'robust.png'}")
    return EXIT_CODES[kind]


def _robust_chain(args: argparse.Namespace) -> int:
    """``robust CTRL --bench B --observer O``: :func:`piezoctl.analysis.robust_chain.check_chain`."""
    import json

    from piezoctl.analysis.robust_chain import check_chain
    from piezoctl.engines.sim import Progress
    from piezoctl.logs.verdict import EXIT_CODES, FrontEnd
    from piezoctl.observer import ObserverConfig
    from piezoctl.preflight import check_controller, check_plant

    if getattr(args, "overrides", None):
        raise ConfigError("--set", None, "not taken with --bench/--observer (the chain's run "
                          "is the paper's 10 um step; --rate, --duration, --delay, --rel set it)")
    if args.linear_only:
        raise ConfigError("--linear-only", None, "not taken with --bench/--observer (the "
                          "chain's check is its nonlinear runs and its linearization)")
    if args.engine != "c":
        raise ConfigError("--engine", None, f"{args.engine!r}: the chain runs in the C loop "
                          "only (its devices stage)")
    rate_hz = float(args.rate) if getattr(args, "rate", None) else RATE_HZ
    bench = args.bench or "realistic"
    observer = args.observer or "paper_kalman"
    from piezoctl_emulator.options import device_config

    try:
        device_config(bench, args.seed)
    except ValueError as exc:
        raise ConfigError("--bench", None, str(exc).removeprefix("--bench: ")) from None
    try:
        ObserverConfig.from_toml(observer)
    except ConfigError:
        raise
    except (FileNotFoundError, ValueError) as exc:
        raise ConfigError("--observer", None, f"{observer!r}: {exc}") from None
    check_plant(args.plant, 1.0 / rate_hz, 4, margin=((1 + args.rel) / (1 - args.rel)) ** 2)
    check_controller(args.controller, 1.0 / rate_hz)
    out = Path(args.out) if args.out else Path("runs") / f"robust_{Path(args.controller).stem}"
    setup_logging(out, args.verbose)
    bar = Progress("robust", 2 ** 8, enabled=not args.quiet)
    fe = FrontEnd.host() if args.front_end == "host" else FrontEnd.target()
    res = check_chain(args.controller, args.plant, bench=bench, observer=observer,
                      rel=args.rel, rate_hz=rate_hz, delay=args.delay or 0,
                      duration_s=args.duration, seed=args.seed, front_end=fe,
                      settle_tol=args.settle_tol, progress=lambda d, t: bar.update(d))
    table = res.table()
    (out / "corners.txt").write_text(table + "\n")
    (out / "robust.json").write_text(json.dumps(res.as_dict(), indent=2, default=str) + "\n")
    print("\n".join(table.splitlines()[:2]))
    shown = 0
    for c in res.corners:
        if c.verdict.kind != "ok" and shown < 20:
            print(f"  {c.verdict.kind}: #{c.index} {c.label()} ({c.verdict.reason})")
            shown += 1
    bad = sum(c.verdict.kind != "ok" for c in res.corners)
    if bad > shown:
        print(f"  ... and {bad - shown} more (corners.txt)")
    kind = res.worst()
    print(f"verdict: {kind} ({res.summary()}; {res.wall_time_s:.1f} s)")
    print(f"  table: {out / 'corners.txt'}\n  json:  {out / 'robust.json'}")
    return EXIT_CODES[kind]


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Register ``robust``."""
    r = add_command(subparsers, "robust", cmd_robust, help=HELP, description=DESCRIPTION)
    r.add_argument("controller", help="controller preset name or TOML file")
    r.add_argument("--plant", default="paper", help="plant preset (default paper)")
    r.add_argument("--rel", type=float, default=0.10, help="relative box size (default 0.10)")
    r.add_argument("--duration", type=float, default=2.0,
                   help="nonlinear run length in s (default 2.0)")
    r.add_argument("--settle-tol", type=float, default=0.02,
                   help="max |error| over the last 10%% of a run, as a fraction of the step")
    r.add_argument("--delay", type=int, default=None, metavar="N",
                   help="whole periods of command delay, in the linearized loop and the "
                   "nonlinear runs (default: the experiment's [emulator] command_delay, 0). "
                   "1 = a host-in-the-loop real-time bench (command k from the next period "
                   "boundary); see piezoctl design --help")
    r.add_argument("--linear-only", action="store_true", help="skip the nonlinear runs")
    r.add_argument("--bench", metavar="ideal|realistic|FILE.toml", default=None,
                   help="run every corner through the chain with these emulated devices (as "
                   "run --transport inproc --bench; default with --observer: realistic)")
    r.add_argument("--observer", default=None,
                   help="observer preset or file of the chain (default with --bench: "
                   "paper_kalman)")
    r.add_argument("--seed", type=int, default=None,
                   help="with --bench: the devices' noise seed (default: the bench's, 0)")
    r.add_argument("--front-end", choices=["target", "host"], default="target",
                   help="with --bench: the ranges the readings must stay in: target (the "
                   "board's ADC, +-25.6 um, +-10.24 uC, +-102.4 uA; default) or host (the "
                   "host run's plausibility ranges)")
    r.add_argument("--out", metavar="DIR", help="output directory (default runs/robust_<name>)")
    r.add_argument("--engine", choices=["c", "python"], default="c",
                   help="nonlinear runs: c (default) or the Python reference loop")
    from piezoctl import cli_lab

    cli_lab.add_experiment_options(r, duration=False)
    cli_lab.add_output_options(r)
    return r
