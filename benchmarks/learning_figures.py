"""The learning feedforward's figures (issue 21, docs/learning.md) on the float32 twin of
the target's servo: peak error over the last period after <= 20 learning periods, for the
feedback alone, the feedforward alone and the feedforward with learning, on the design plant
and on plants +-10 % off it, with the bench's noise and quantisation.

    .venv/bin/python benchmarks/learning_figures.py [--bench realistic] [--out FILE.json]
        [--case NAME ...]

Minutes of CPU (a Python loop per sample); one case is one line of the table.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

from piezoctl.engines.learning_twin import loop_response, mismatched_plant, run_learning
from piezoctl.laws.learning import harmonics_for
from piezoctl_core.experiment import Experiment
from piezoctl_emulator.devices import DeviceConfig

SINE = "scan_sine_10hz_strong_learn"
TRI = "scan_triangle_10hz_strong_learn"
#: name -> (experiment, overrides, plant mismatch)
CASES = {
    "sine_1hz": (SINE, {"reference.frequency": 1.0, "learning.filter": 64.0}, 0.0),
    "sine_10hz": (SINE, {}, 0.0),
    "sine_50hz": (SINE, {"reference.frequency": 50.0, "learning.filter": 150.0}, 0.0),
    "triangle_10hz": (TRI, {}, 0.0),
    "sine_10hz_plant+10%": (SINE, {}, 0.1),
    "sine_10hz_plant-10%": (SINE, {}, -0.1),
    "triangle_10hz_plant+10%": (TRI, {}, 0.1),
    "triangle_10hz_plant-10%": (TRI, {}, -0.1),
}
FEEDBACK = "icsmc_bench_strong"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--bench", choices=["ideal", "realistic"], default="realistic")
    ap.add_argument("--observer", default="strong_kalman")
    ap.add_argument("--out", default=None)
    ap.add_argument("--case", action="append", choices=sorted(CASES))
    a = ap.parse_args(argv)
    dev = DeviceConfig.realistic() if a.bench == "realistic" else DeviceConfig.ideal()
    rows = {}
    for name in a.case or list(CASES):
        t = time.time()
        file, over, mis = CASES[name]
        exp = Experiment.load(file, over)
        world = mismatched_plant(exp, mis) if mis else None
        fb = exp.with_overrides({"experiment.controller": FEEDBACK})
        fb_world = mismatched_plant(fb, mis) if mis else None
        lr = exp.learning  # the design model's loop, once per case
        P = loop_response(exp, a.observer, harmonics_for(lr["filter"], lr["n"] / exp.rate_hz,
                                                          lr["n"]))
        row = {"n": exp.learning["n"]}
        for label, e, w, learn in (("feedback", fb, fb_world, False),
                                   ("feedforward", exp, world, False),
                                   ("ff+learning", exp, world, True)):
            run = run_learning(e, observer=a.observer, devices=dev, learn=learn, P_model=P,
                               plant_exp=w)
            row[label] = {**run.figures, "periods": run.per_period,
                          "frozen": run.ilc.frozen_why() if learn else "",
                          "updates": run.ilc.updates, "convergence": run.convergence}
        row["seconds"] = round(time.time() - t, 1)
        rows[name] = row
        figs = " ".join(f"{k}={row[k]['peak_pct']:.4f}%" + (
            f"/ramp {row[k]['ramp_pct']:.4f}%" if "ramp_pct" in row[k] else "")
            for k in ("feedback", "feedforward", "ff+learning"))
        print(f"{name}: {figs} ({row['ff+learning']['frozen']}, "
              f"conv {row['ff+learning']['convergence']:.3f}, {row['seconds']} s)", flush=True)
    if a.out:
        with open(a.out, "w") as f:
            json.dump({"bench": a.bench, "observer": a.observer, "cases": rows}, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
