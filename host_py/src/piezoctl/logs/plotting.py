"""Figures people would rather look at than read."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # headless: benches, CI
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from piezoctl.logs.plots import plot_run  # noqa: E402,F401  (plot.png: see piezoctl.logs.plots)


def plot_observer(log: Mapping[str, np.ndarray], x_true: np.ndarray, path: str | Path,
                  title: str = "") -> Path:
    """Estimated vs true state and the estimation error, per state.

    Parameters
    ----------
    log : mapping of str to numpy.ndarray
        The run's log (``t`` [s] and the estimates ``q, qdot, Q, Qdot``).
    x_true : numpy.ndarray
        The true state per sample, shape (n, 4).
    path : str or Path
        The PNG to write.
    title : str, optional
        Figure title.
    """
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
