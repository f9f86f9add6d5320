"""The learning's figures through ``piezoctl sim``'s C batch engine (issue 21,
docs/learning.md "Figures"): the rows of ``benchmarks/learning_figures.py`` (the float32
twin) run by :func:`piezoctl.engines.sim.simulate` with the bench's devices in the loop
(``run --transport inproc --bench B`` in lockstep, to the bit), so the paths can be
compared.

    .venv/bin/python benchmarks/learning_sim_figures.py [--bench realistic]
        [--precision f32] [--case NAME ...]

The same experiments, observer (``strong_kalman``), laws and learning filter (the design
model's loop measured on the twin) as the twin's figures; the run lasts the warm periods
plus ``[learning] periods`` + 1 (the last is measured: peak |true tip - r|, % of the
amplitude; the triangle also over the central 80 % of each ramp, % of peak-to-peak). The
bench's noise is sim's own draw (``piezoctl.engines.batch.device_noise``), not the twin's.
Seconds per case.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time

from piezoctl.engines.learning_twin import mismatched_plant, tracking_figures, warm_periods
from piezoctl.engines.sim import simulate
from piezoctl.setup import resolve
from piezoctl_core.experiment import Experiment
from piezoctl_emulator.devices import DeviceConfig
from piezoctl_emulator.presets import load_plant

SINE = "scan_sine_10hz_strong_learn"
TRI = "scan_triangle_10hz_strong_learn"
#: name -> (experiment, plant mismatch), as benchmarks/learning_figures.py
CASES = {
    "sine_10hz": (SINE, 0.0),
    "triangle_10hz": (TRI, 0.0),
    "sine_10hz_plant+10%": (SINE, 0.1),
    "sine_10hz_plant-10%": (SINE, -0.1),
    "triangle_10hz_plant+10%": (TRI, 0.1),
    "triangle_10hz_plant-10%": (TRI, -0.1),
}
FEEDBACK = "icsmc_bench_strong"


def main(argv: list[str] | None = None) -> int:
    """Print one line per case: feedback, feedforward, feedforward + learning."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--bench", choices=["ideal", "realistic"], default="realistic")
    ap.add_argument("--observer", default="strong_kalman")
    ap.add_argument("--precision", choices=["f64", "f32"], default="f32")
    ap.add_argument("--case", action="append", choices=sorted(CASES))
    a = ap.parse_args(argv)
    for name in a.case or list(CASES):
        t = time.time()
        file, mis = CASES[name]
        exp = Experiment.load(file)
        n = exp.learning["n"]
        dur = (warm_periods(exp) + exp.learning["periods"] + 1) * n / exp.rate_hz
        plant = load_plant(mismatched_plant(exp, mis).plant) if mis else None
        figs, note = {}, ""
        for label, over in (
                ("feedback", {"experiment.controller": FEEDBACK}),
                ("feedforward", {}),
                ("ff+learning", {})):
            e = Experiment.load(file, {"experiment.duration": dur, **over})
            if label != "ff+learning":  # the same run without [learning]
                e = dataclasses.replace(e, learning=None)
            dev = DeviceConfig.realistic() if a.bench == "realistic" else DeviceConfig.ideal()
            setup = resolve(e, bench=dev, observer=a.observer, loop="c",
                            precision=a.precision, plant=plant, strict=False)
            res = simulate(setup)
            r, y = res.log["r"], res.log["y"]  # y: the true tip
            figs[label] = tracking_figures(e, r[-n:], y[-n:])
            lr = res.metrics.get("learning")
            if lr:
                note = f"{lr.get('updates')} updates, {lr.get('frozen')}"
        line = " ".join(f"{k}={v['peak_pct']:.4f}%" + (
            f"/ramp {v['ramp_pct']:.4f}%" if "ramp_pct" in v else "") for k, v in figs.items())
        print(f"{name}: {line} ({note}, {time.time() - t:.1f} s)", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
