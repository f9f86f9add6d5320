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
#: The feedforward design and the baselines it is compared with at equal peak voltage.
FF_CONTROLLER = "icsmc_auto_strong_ff"
BASELINES = ("icsmc_strong", "lqr_paper")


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

    from piezoctl.engines.sim import simulate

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
          "last period of the reference; feedback only and NOT at equal peak voltage (that "
          "comparison, with the feedforward, follows).",
          "",
          "| experiment | controller | peak abs(e) / amplitude | RMS e [µm] | peak abs(u) [V] |",
          "|---|---|---|---|---|"]
    for r in rows:
        md.append(f"| {r.experiment} | {r.controller} | {r.peak_error_rel:.2%} | "
                  f"{r.rms_error_m * 1e6:.3f} | {r.peak_abs_u_V:.1f} |")
    return md + [""]


@dataclass(frozen=True)
class EqualVoltageRow:
    """One run of the equal-peak-voltage comparison: the gain factor applied to the
    baseline (1 for the feedforward design) and what it gave."""

    frequency_hz: float
    controller: str
    gain_factor: float
    peak_error_rel: float
    rms_error_m: float
    peak_abs_u_V: float


def _measure(exp, factory) -> tuple[float, float, float]:
    from piezoctl.engines.sim import simulate

    log = simulate(exp, controller_factory=factory).log
    e = np.asarray(log["r"]) - np.asarray(log["y"])
    f = exp.reference.frequency
    tail = np.asarray(log["t"]) >= log["t"][-1] - 1.0 / f
    return (float(np.max(np.abs(e[tail]))) / exp.reference.amplitude,
            float(np.sqrt(np.mean(e[tail] ** 2))), float(np.max(np.abs(log["u"]))))


def _scaled_factory(name: str, kappa: float, Ts: float):
    """The baseline with its feedback gain times kappa: the LQR's K (all five gains), the
    ICSMC's switching gain by lambda / kappa (w = (...) CB / lambda)."""
    from piezoctl.laws.baselines import Lqr, LqrParams
    from piezoctl.laws.controller import Icsmc, IcsmcParams

    if name.startswith("lqr"):
        p = LqrParams.from_toml(name, Ts)
        return lambda e: Lqr(p.with_(k=tuple(kappa * v for v in p.k)), e.precision)
    q = IcsmcParams.from_toml(name, Ts)
    return lambda e: Icsmc(q.with_(lam=q.lam / kappa), e.precision)


def equal_voltage_rows(iterations: int = 18) -> list[EqualVoltageRow]:
    """The feedforward design and :data:`BASELINES` at the same peak |u|.

    Per experiment of :data:`EXPERIMENTS`: the peak |u| of :data:`FF_CONTROLLER` is the
    target; each baseline's feedback gain is multiplied by a factor kappa (LQR: K; ICSMC:
    lambda / kappa) found by bisection on log kappa in [1e-3, 1e3] so that its peak |u|
    over the run equals the target (assumes peak |u| grows with kappa; the row keeps the
    peak it reached, so a miss is visible).
    """
    from piezoctl_core.experiment import Experiment

    from piezoctl.engines.sim import build_controller

    rows = []
    for name, f in EXPERIMENTS:
        exp = replace(Experiment.load(name), controller=FF_CONTROLLER)
        e_ff, rms_ff, u_ff = _measure(exp, build_controller)
        rows.append(EqualVoltageRow(f, FF_CONTROLLER, 1.0, e_ff, rms_ff, u_ff))
        for base in BASELINES:
            lo, hi = -3.0, 3.0
            best = None
            for _ in range(iterations):
                mid = 0.5 * (lo + hi)
                m = _measure(exp, _scaled_factory(base, 10.0**mid, exp.Ts))
                if best is None or abs(m[2] - u_ff) < abs(best[1][2] - u_ff):
                    best = (10.0**mid, m)
                if m[2] < u_ff:
                    lo = mid
                else:
                    hi = mid
            assert best is not None
            rows.append(EqualVoltageRow(f, base, best[0], *best[1]))
    return rows


def equal_voltage_markdown(rows: list[EqualVoltageRow], figure: str | None = None
                           ) -> list[str]:
    """The equal-peak-voltage table (and the figure's link) as markdown lines.

    Parameters
    ----------
    rows : list of EqualVoltageRow
        The table's rows.
    figure : str, optional
        Relative path of the figure to link.
    """
    md = ["### At equal peak voltage, with the reference feedforward", "",
          f"`{FF_CONTROLLER}` is the `--auto` feedback with the plant inverse of the nominal "
          "model along the (20 ms smoothed) reference and the MRC estimate (kind `icsmc_ff`, "
          "docs/design.md). Each baseline's feedback gain is scaled by the factor kappa "
          "(LQR: K times kappa; ICSMC with the paper's poles: lambda / kappa) found by "
          "bisection so that its peak abs(u) over the run equals the feedforward design's.",
          "", "| f [Hz] | controller | kappa | peak abs(e) / amplitude | RMS e [µm] | "
          "peak abs(u) [V] |", "|---|---|---|---|---|---|"]
    for r in rows:
        md.append(f"| {r.frequency_hz:g} | {r.controller} | {r.gain_factor:.3g} | "
                  f"{r.peak_error_rel:.3%} | {r.rms_error_m * 1e6:.4f} | "
                  f"{r.peak_abs_u_V:.2f} |")
    if figure:
        md += ["", f"![tracking at equal peak voltage]({figure})"]
    return md + [""]


def plot_equal_voltage(rows: list[EqualVoltageRow], path) -> None:
    """Bar chart of the peak error per controller at each frequency (log scale).

    Parameters
    ----------
    rows : list of EqualVoltageRow
        The rows drawn.
    path : str or Path
        The PNG to write.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    freqs = sorted({r.frequency_hz for r in rows})
    names = [FF_CONTROLLER, *BASELINES]
    fig, ax = plt.subplots(figsize=(7, 4))
    width = 0.8 / len(names)
    for i, n in enumerate(names):
        vals = [next(r.peak_error_rel for r in rows if r.controller == n and r.frequency_hz == f)
                for f in freqs]
        ax.bar(np.arange(len(freqs)) + i * width, np.asarray(vals) * 100, width, label=n)
    ax.set_xticks(np.arange(len(freqs)) + width * (len(names) - 1) / 2,
                  [f"{f:g} Hz" for f in freqs])
    ax.set_yscale("log")
    ax.set_ylabel("peak |e| over the last period [% of 10 um]")
    ax.set_title("10 um sines on paper_strong at equal peak |u|")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
