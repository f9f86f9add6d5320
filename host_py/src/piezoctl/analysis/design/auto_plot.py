"""``tradeoff.png`` of ``piezoctl design --auto``: the candidates the search
(:func:`piezoctl.analysis.design.auto.auto_design`) evaluated, bandwidth against worst-corner
margin, coloured by the peak voltage."""

from __future__ import annotations

import math
from pathlib import Path

from piezoctl.analysis.design.auto import AutoResult

__all__ = ["plot_tradeoff"]


def plot_tradeoff(res: AutoResult, path: str | Path) -> Path:
    """Bandwidth against worst-corner margin, coloured by the peak voltage.

    Parameters
    ----------
    res : AutoResult
        The search (:func:`auto_design`).
    path : str or Path
        The PNG to write.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ok = [c for c in res.candidates if math.isfinite(c.peak_u_V) and c.worst_rho < 1]
    fig, ax = plt.subplots(figsize=(7, 4.5))
    if ok:
        sc = ax.scatter([c.bandwidth_rad_s / (2 * math.pi) for c in ok],
                        [c.margin() for c in ok], c=[c.peak_u_V for c in ok], cmap="viridis",
                        s=14)
        fig.colorbar(sc, ax=ax, label="peak |u| on the reference [V]")
    front = res.tradeoff()
    if front:
        ax.plot([c.bandwidth_rad_s / (2 * math.pi) for c in front],
                [c.margin() for c in front], "r.-", label="trade-off (feasible, non-dominated)")
    if res.best is not None:
        ax.plot(res.best.bandwidth_rad_s / (2 * math.pi), res.best.margin(), "r*", ms=14,
                label="chosen")
    ax.axhline(res.eps, color="k", ls="--", lw=0.8, label=f"margin eps = {res.eps:g}")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("bandwidth = slowest sliding pole [Hz]")
    ax.set_ylabel("worst-corner margin 1 - spectral radius")
    ax.set_title("piezoctl design --auto: candidates the search evaluated")
    ax.legend(fontsize=8, loc="lower left")
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
