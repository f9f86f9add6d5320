"""``piezoctl learn EXPERIMENT``: the learning feedforward's convergence check and a
learning run on the float32 twin of the target's servo (issue 21, docs/learning.md)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from piezoctl_core.config import ConfigError

from piezoctl.commands._common import add_command

#: The line of ``piezoctl --help``.
HELP = "learning feedforward (ILC over one period): convergence check and a learning run"
DESCRIPTION = (
    "For an EXPERIMENT with a [learning] table (kind = \"ilc\", docs/learning.md): measure "
    "the loop the learning acts on (correction added to the reference -> tip) at the "
    "harmonics of the period on the float32 twin of the target's servo (the design model, "
    "and the plants ±[learning] robust off it), build the learning filter, and print the "
    "monotone-convergence condition max_h |Q_h (1 - L_h P_h)| for each (< 1: converges). "
    "Then, unless --check, run [learning] periods learning periods on the twin (--bench "
    "devices through --observer; the first whole periods of the feedforward's smoothed "
    "start are not learned from) and print the peak error of every period, the last "
    "period's figures and why the learning froze. Writes DIR/learning_table.csv (the "
    "learned table, one row per sample of the period; [learning] table = DIR starts a "
    "later run from it) and DIR/learning.json. Exit 0; 6 when the model's condition is "
    "not met (nothing run)."
)


def cmd_learn(args: argparse.Namespace) -> int:
    """Run ``piezoctl learn``; returns the exit code (:mod:`piezoctl.exitcodes`)."""
    from piezoctl_core.experiment import Experiment
    from piezoctl_core.overrides import parse_overrides
    from piezoctl_emulator.options import device_config

    from piezoctl.engines.learning_twin import (
        learning_params,
        loop_response,
        mismatched_plant,
        run_learning,
    )
    from piezoctl.exitcodes import EXIT_OK, EXIT_UNSTABLE
    from piezoctl.laws.learning import convergence, harmonics_for, save_table

    overrides = parse_overrides(args.overrides)
    exp = Experiment.load(args.experiment, overrides)
    if exp.learning is None:
        raise ConfigError(exp.source, "learning.kind", 'no learning: the experiment needs a '
                          '[learning] table with kind = "ilc" (docs/learning.md)')
    try:
        devices = device_config(args.bench, args.seed)
    except ValueError as exc:
        raise ConfigError("--bench", None, str(exc)) from None
    lr = exp.learning
    H = harmonics_for(lr["filter"], lr["n"] / exp.rate_hz, lr["n"])
    P = loop_response(exp, args.observer, H)
    rob = lr["robust"] if lr["inverse"] else 0.0
    corners = {f"{s:+.0%}": loop_response(mismatched_plant(exp, s), args.observer, H)
               for s in ((rob, -rob) if rob > 0 else ())}
    params, _ = learning_params(exp, args.observer, P, list(corners.values()) or None)
    L, Q = np.array(params.L), np.array(params.Q)
    conv = {"model": float(convergence(P, L, Q).max())}
    conv.update({f"plant {k}": float(convergence(Pc, L, Q).max()) for k, Pc in corners.items()})
    learned = int(np.sum(Q > 0))
    print(f"{exp.name}: period {lr['n']} samples, harmonics 0..{H} ({learned} learned), "
          f"gain {lr['gain']:g}")
    print("convergence max_h |Q (1 - L P)|: " + ", ".join(f"{k} {v:.3f}" for k, v in conv.items())
          + (" (every harmonic < 1: converges)" if max(conv.values()) < 1 else ""))
    if conv["model"] >= 1:
        print("the model's condition is not met: lower [learning] gain or filter")
        return EXIT_UNSTABLE
    if args.check:
        return EXIT_OK
    out = Path(args.out or f"runs/{exp.name}_learn")
    out.mkdir(parents=True, exist_ok=True)
    run = run_learning(exp, observer=args.observer, devices=devices, P_model=P,
                       periods=args.periods)
    print("peak |error| per period [% of amplitude]: "
          + " ".join(f"{v:.3g}" for v in run.per_period))
    figs = ", ".join(f"{k} {v:.4g}" for k, v in run.figures.items() if k.endswith("_pct"))
    why = run.ilc.frozen_why() or "still learning"
    print(f"last period: {figs} %; {run.ilc.updates} updates, learning {why}")
    table = save_table(out, run.ilc.table(), exp.rate_hz)
    (out / "learning.json").write_text(json.dumps({
        "experiment": exp.name, "bench": args.bench or "ideal", "observer": args.observer,
        "n": lr["n"], "harmonics": H, "learned_harmonics": learned, "convergence": conv,
        "per_period_pct": run.per_period, "last_period": run.figures,
        "updates": run.ilc.updates, "frozen": why}, indent=1) + "\n")
    print(f"wrote {table} and {out / 'learning.json'}")
    return EXIT_OK


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Register ``learn``."""
    p = add_command(subparsers, "learn", cmd_learn, help=HELP, description=DESCRIPTION)
    p.add_argument("experiment", help="experiment TOML file or preset name with a "
                   "[learning] table, e.g. scan_sine_10hz_strong_learn")
    p.add_argument("--out", metavar="DIR", help="output directory (default runs/<name>_learn)")
    p.add_argument("--bench", metavar="ideal|realistic|FILE.toml",
                   help="the twin's devices (default ideal; the model is always ideal)")
    p.add_argument("--seed", type=int, default=None, help="the devices' noise seed")
    p.add_argument("--observer", default="strong_kalman",
                   help="observer preset (default strong_kalman)")
    p.add_argument("--periods", type=int, default=None, metavar="N",
                   help="periods to run after the warm ones (default [learning] periods + 1)")
    p.add_argument("--check", action="store_true",
                   help="the convergence check only (no run, nothing written)")
    p.add_argument("--set", dest="overrides", action="append", default=[],
                   metavar="KEY=VALUE", help="override a field, e.g. learning.gain=0.5")
    return p
