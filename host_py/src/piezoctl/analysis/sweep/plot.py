"""``histograms.png`` and ``unstable.png`` of a sweep."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from piezoctl.analysis.sweep.results import separating_pair
from piezoctl.analysis.sweep.spec import SweepSpec


def plot_sweep(rows: Sequence[Mapping[str, Any]], spec: SweepSpec, out: Path) -> list[Path]:
    """``histograms.png`` (metrics) and ``unstable.png`` (the separating pair).

    Parameters
    ----------
    rows : sequence of mapping
        The sweep's rows (one per point, ``results.parquet``).
    spec : SweepSpec
        The sweep.
    out : Path
        The folder the PNGs are written to.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    metrics = [("spectral_radius", "spectral radius", 1.0), ("peak_abs_u_V", "peak |u| [V]", 1.0),
               ("rms_error_m", "RMS error [um]", 1e6), ("tail_max_error_m",
                                                       "max |e| last 10 % [nm]", 1e9),
               ("deviation_after_disturbance_m", "deviation after disturbance [um]", 1e6),
               ("time_at_limit_s", "time at limit [s]", 1.0)]
    fig, axes = plt.subplots(2, 3, figsize=(13, 7))
    for ax, (col, label, scale) in zip(axes.ravel(), metrics, strict=True):
        v = np.array([r[col] for r in rows], dtype=float) * scale
        v = v[np.isfinite(v)]
        if v.size:
            ax.hist(v, bins=min(50, max(5, int(math.sqrt(v.size)))), color="C0")
        ax.set_xlabel(label)
        ax.set_ylabel("points")
    n_uns = sum(r["status"] == "unstable" for r in rows)
    fig.suptitle(f"{spec.name}: {len(rows)} points, {n_uns} unstable")
    fig.tight_layout()
    p = out / "histograms.png"
    fig.savefig(p, dpi=100)
    plt.close(fig)
    paths.append(p)
    varied = [f"factor_{r.name}" for r in spec.random] + [k for k, _ in spec.grid]
    pair = separating_pair(rows, varied)
    fig, ax = plt.subplots(figsize=(6.5, 5.5))
    if pair is None:
        ax.text(0.5, 0.5, "fewer than two varied parameters", ha="center",
                transform=ax.transAxes)
    else:
        a, b = pair
        for status, color, size in (("stable", "C2", 6), ("not_settled", "C1", 10),
                                    ("unstable", "C3", 10), ("invalid", "k", 10)):
            sel = [r for r in rows if r["status"] == status]
            if sel:
                ax.scatter([r[a] for r in sel], [r[b] for r in sel], s=size, c=color,
                           label=f"{status} ({len(sel)})", alpha=0.7)
        ax.set_xlabel(a)
        ax.set_ylabel(b)
        ax.legend()
    ax.set_title(f"{spec.name}:\nthe two parameters that separate unstable points best",
                 fontsize=10)
    fig.tight_layout()
    p = out / "unstable.png"
    fig.savefig(p, dpi=100)
    plt.close(fig)
    paths.append(p)
    return paths
