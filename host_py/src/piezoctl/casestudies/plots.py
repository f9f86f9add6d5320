"""The case-study figures (matplotlib, Agg).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from .bode import plot_bode
from .evaluate import FIG05_KEYS
from .signals import hysteresis_voltage, window


def _plot_fig05(res: dict[str, Any], path: Path) -> Path:
    plt = _plt()
    fig, ax = plt.subplots(1, 4, figsize=(16, 4))
    for i, key in enumerate(FIG05_KEYS):
        r = res[key]
        Q = r.log["Q"]
        f = hysteresis_voltage(r.experiment.plant, Q)
        ax[i].plot(Q * 1e6, f * 1e3, "C0-", lw=0.8)
        ax[i].set_xlabel("Q [µC]")
        ax[i].set_ylabel("f(Q) [mV]")
        ax[i].set_title(f"{r.experiment.plant}, q'0 = {r.experiment.x0[1]:g} m/s", fontsize=9)
        ax[i].grid(True, alpha=0.3)
        ax[3].plot(r.log["t"], r.log["y"] / np.max(np.abs(r.log["y"])), lw=0.8,
                   label=f"{r.experiment.plant}, q'0 = {r.experiment.x0[1]:g}")
    ax[3].set_xlabel("t [s]")
    ax[3].set_ylabel("tip y / max|y|")
    ax[3].legend(fontsize=7)
    ax[3].grid(True, alpha=0.3)
    fig.suptitle("Fig. 5: free vibration, u = 0, F_m = 0, initial tip velocity: f(Q) vs Q")
    return _save(fig, path)


def _plot_fig07(res: dict[str, Any], path: Path) -> Path:
    return plot_bode(res["bode"], path, "Fig. 7: sliding dynamics eq. (30), Table 5 manifold")


def _plot_robust(res: dict[str, Any], path: Path) -> Path:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(9, 4))
    for c, st in (("icsmc_paper", "C3o"), ("icsmc_robust", "C0."), ):
        rho = [k.spectral_radius for k in res[c].corners]
        ax.plot(range(len(rho)), rho, st, ms=3, label=c)
    ax.axhline(1.0, color="k", lw=1)
    ax.set_xlabel("corner #")
    ax.set_ylabel("spectral radius")
    ax.legend()
    ax.grid(True, alpha=0.3)
    ax.set_title("Robustness over the ±10 % box (linearized, 10 kHz)")
    return _save(fig, path)


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    _plt().close(fig)
    return Path(path)


def plot_runs(res: dict[str, Any], path: Path, title: str, xlim: tuple[float, float] | None = None
              ) -> Path:
    """Reference + tip, voltage and error of every run of a case, one colour per run."""
    from piezoctl.plots import voltage_axis

    plt = _plt()
    runs = {k: v for k, v in res.items() if hasattr(v, "log")}
    fig, ax = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
    first = next(iter(runs.values()))
    ax[0].plot(first.log["t"], first.log["r"] * 1e6, "k-", lw=1, label="reference")
    for i, (k, r) in enumerate(runs.items()):
        st = ["C0--", "C1-", "C2-.", "C3:", "C4-", "C5--"][i % 6]
        ax[0].plot(r.log["t"], r.log["y"] * 1e6, st, lw=1, label=k)
        ax[1].plot(r.log["t"], r.log["u"], st, lw=1, label=k)
        ax[2].plot(r.log["t"], (r.log["r"] - r.log["y"]) * 1e6, st, lw=1, label=k)
    ax[0].set_ylabel("tip y [µm]")
    voltage_axis(ax[1], [r.log["t"] for r in runs.values()], [r.log["u"] for r in runs.values()])
    ax[1].set_ylabel("u [V]")
    ax[2].set_ylabel("error r − y [µm]")
    ax[2].set_xlabel("t [s]")
    for a in ax:
        a.grid(True, alpha=0.3)
        a.legend(loc="best", fontsize=8)
        if xlim:
            a.set_xlim(*xlim)
    fig.suptitle(title)
    return _save(fig, path)


def _plot_fig11(res: dict[str, Any], path: Path) -> Path:
    plt = _plt()
    fig, ax = plt.subplots(2, 2, figsize=(11, 7))
    for key, st in (("ivsc", "C1-"), ("icsmc", "C0--")):
        log = res[key].log
        ax[0, 0].plot(log["t"], log["y"] * 1e6, st, lw=1, label=key)
        ax[0, 1].plot(log["t"], log["u"], st, lw=1, label=key)
        sel = window(log, 0.09, 0.13)
        ax[1, 0].plot(log["t"][sel], log["u"][sel], st, lw=1, label=key)
        sel = window(log, 2.49, 2.6)
        ax[1, 1].plot(log["t"][sel], log["u"][sel], st, lw=1, label=key)
    ax[0, 0].plot(log["t"], log["r"] * 1e6, "k-", lw=0.8, label="reference")
    ax[0, 0].set_ylabel("tip [µm]")
    ax[0, 1].set_ylabel("u [V]")
    ax[1, 0].set_title("u near the reference step (0.1 s)")
    ax[1, 1].set_title("u near the disturbance step (2.5 s)")
    for a in ax.ravel():
        a.grid(True, alpha=0.3)
        a.legend(fontsize=8)
        a.set_xlabel("t [s]")
    fig.suptitle("Figs. 11-12: IVSC (Table 4) vs ICSMC (Table 5)")
    return _save(fig, path)


def _plot_hyst(res: dict[str, Any], path: Path) -> Path:
    plt = _plt()
    fig, ax = plt.subplots(2, 1, figsize=(9, 7), sharex=True)
    for i, pl in enumerate(("paper", "strong")):
        for c, st in (("icsmc", "C0-"), ("icsmc_nofhat", "C1--"), ("lqr", "C2-.")):
            log = res[f"{pl}_{c}"].log
            ax[i].plot(log["t"], (log["r"] - log["y"]) * 1e6, st, lw=1, label=c)
        lab = "paper (table1)" if pl == "paper" else "paper_strong (strong_pzt)"
        ax[i].set_title(f"tracking error, plant {lab}")
        ax[i].set_ylabel("r − y [µm]")
        ax[i].grid(True, alpha=0.3)
        ax[i].legend(fontsize=8)
    ax[1].set_xlabel("t [s]")
    fig.suptitle("Hysteresis compensation: ICSMC with / without fhat, LQR; 5 µm 1 Hz sine")
    return _save(fig, path)


def _plot_generic(title: str, xlim: tuple[float, float] | None = None):
    return lambda res, path: plot_runs(res, path, title, xlim)
