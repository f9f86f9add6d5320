"""Figures people would rather look at than read."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # headless: benches, CI
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def plot_run(log: Mapping[str, np.ndarray], path: str | Path, title: str = "",
             u_limit: float | None = None) -> Path:
    """Reference and tip [µm], voltage [V] and tracking error [µm] over time."""
    t = log["t"]
    fig, ax = plt.subplots(3, 1, figsize=(8, 7.5), sharex=True)
    ax[0].plot(t, log["r"] * 1e6, "k-", lw=1, label="reference r")
    ax[0].plot(t, log["y"] * 1e6, "C0--", lw=1.2, label="tip y")
    ax[0].set_ylabel("displacement [µm]")
    ax[0].legend(loc="best")
    ax[1].plot(t, log["u"], "C1-", lw=1)
    if u_limit is not None:
        for sgn in (1, -1):
            ax[1].axhline(sgn * u_limit, color="0.6", ls=":", lw=1)
    ax[1].set_ylabel("voltage u [V]")
    ax[2].plot(t, (log["r"] - log["y"]) * 1e6, "C3-", lw=1)
    ax[2].set_ylabel("error r - y [µm]")
    ax[2].set_xlabel("time [s]")
    for a in ax:
        a.grid(True, alpha=0.3)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_observer(log: Mapping[str, np.ndarray], x_true: np.ndarray, path: str | Path,
                  title: str = "") -> Path:
    """Estimated vs true state and the estimation error, per state."""
    t = log["t"]
    names = (("q", "q [m]"), ("qdot", "dq/dt [m/s]"), ("Q", "Q [C]"), ("Qdot", "dQ/dt [A]"))
    fig, ax = plt.subplots(4, 2, figsize=(11, 9), sharex=True)
    for i, (col, label) in enumerate(names):
        ax[i, 0].plot(t, x_true[:, i], "k-", lw=1, label="true")
        ax[i, 0].plot(t, log[col], "C0--", lw=1, label="estimate")
        ax[i, 0].set_ylabel(label)
        ax[i, 1].plot(t, log[col] - x_true[:, i], "C3-", lw=0.8)
        ax[i, 1].set_ylabel("error")
        for a in ax[i]:
            a.grid(True, alpha=0.3)
    ax[0, 0].legend(loc="best")
    ax[-1, 0].set_xlabel("time [s]")
    ax[-1, 1].set_xlabel("time [s]")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
