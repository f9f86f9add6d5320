"""The report's "tracking beyond the paper" section (issue 15.3): 10 um sines at 1 and 5 Hz
on ``paper_strong`` by the ``--auto`` design, the paper's poles and the LQR.

Each run is an experiment file (``config/experiments/track_sine_{1,5}hz_strong.toml``)
with its controller swapped; the error is taken over the last period of the reference.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

#: (experiment, frequency [Hz]) of the section.
EXPERIMENTS = (("track_sine_1hz_strong", 1.0), ("track_sine_5hz_strong", 5.0))
#: The controllers compared: the --auto design, the paper's poles on paper_strong, the LQR.
CONTROLLERS = ("icsmc_auto_strong", "icsmc_strong", "lqr_paper")


@dataclass(frozen=True)
class TrackingRow:
    """One run: peak and RMS error over the last period, peak |u| over the run."""

    experiment: str
    frequency_hz: float
    controller: str
    peak_error_rel: float
    rms_error_m: float
    peak_abs_u_V: float


def tracking_rows() -> list[TrackingRow]:
    """Run every experiment of :data:`EXPERIMENTS` with every controller of
    :data:`CONTROLLERS` (C batch loop) and measure the tracking."""
    from piezoctl_core.experiment import Experiment

    from piezoctl.sim import simulate

    rows = []
    for name, f in EXPERIMENTS:
        base = Experiment.load(name)
        for ctrl in CONTROLLERS:
            log = simulate(replace(base, controller=ctrl)).log
            e = np.asarray(log["r"]) - np.asarray(log["y"])
            tail = np.asarray(log["t"]) >= log["t"][-1] - 1.0 / f
            rows.append(TrackingRow(name, f, ctrl,
                                    float(np.max(np.abs(e[tail]))) / base.reference.amplitude,
                                    float(np.sqrt(np.mean(e[tail] ** 2))),
                                    float(np.max(np.abs(log["u"])))))
    return rows


def tracking_markdown(rows: list[TrackingRow]) -> list[str]:
    """The report section as markdown lines."""
    md = ["## Tracking beyond the paper: 10 µm sines on `paper_strong`", "",
          "The paper claims ICSMC 10 % vs LQR 25 % peak error on a sine; with its −4 rad/s "
          "sliding pole the ICSMC cannot track 1 Hz. `icsmc_auto_strong` is "
          "`piezoctl design --auto --plant paper_strong` (docs/design.md). Error over the "
          "last period of the reference; feedback only (the model feedforward of issue 15.3 "
          "is not implemented), and the controllers are NOT scaled to equal peak voltage.",
          "",
          "| experiment | controller | peak abs(e) / amplitude | RMS e [µm] | peak abs(u) [V] |",
          "|---|---|---|---|---|"]
    for r in rows:
        md.append(f"| {r.experiment} | {r.controller} | {r.peak_error_rel:.2%} | "
                  f"{r.rms_error_m * 1e6:.3f} | {r.peak_abs_u_V:.1f} |")
    return md + [""]
