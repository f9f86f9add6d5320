"""``robust.png``: the corners of a robustness analysis (``piezoctl robust``) placed by the
two parameters that matter most, coloured by verdict (:func:`robust_figure`,
:func:`plot_robust`).

Matplotlib with the Agg backend only (headless benches, CI).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

__all__ = ["VERDICT_COLOURS", "corner_verdict", "parameter_influence", "plot_robust",
           "robust_figure"]

VERDICT_COLOURS = {"stable": "#2ca02c", "not settled": "#ff9f1a", "saturated": "#9467bd",
                   "unstable": "#d62728",
                   "stable (linear only)": "#9ecae1"}


def corner_verdict(c: Any, res: Any = None) -> str:
    """``stable`` / ``not settled`` / ``unstable`` (/ ``stable (linear only)``) of one corner.

    Uses the result's ``res.verdict(c).kind`` when it has one (``ok`` shown as
    ``stable``), else the corner's own ``verdict``; else: unstable when the linearized loop
    is or the nonlinear run ends at the rails, not settled when it ends off the rails with
    an error above the tolerance.

    Parameters
    ----------
    c : Corner or ChainCorner
        One corner of a robustness result.
    res : RobustResult or ChainResult, optional
        The result the corner belongs to (its ``verdict(c)``, when it has one).
    """
    judge = getattr(res, "verdict", None)
    if callable(judge):
        kind = getattr(judge(c), "kind", None)
        if isinstance(kind, str):
            return "stable" if kind == "ok" else kind
    v = getattr(c, "verdict", None)
    if isinstance(v, str) and v:
        return v.replace("_", " ")
    if not c.linear_stable:
        return "unstable"
    if c.nonlinear_stable is None:
        return "stable (linear only)"
    if c.nonlinear_stable:
        return "stable"
    at_lim = getattr(c, "time_at_limit_end_s", math.nan)
    return "unstable" if (math.isfinite(at_lim) and at_lim > 0) else "not settled"


def parameter_influence(corners: Sequence[Any], res: Any = None
                        ) -> dict[str, tuple[float, float]]:
    """Per parameter: (share of unstable corners at its −rel side minus at its +rel side,
    mean spectral radius at −rel minus at +rel). Large magnitudes: the parameter matters.

    Parameters
    ----------
    corners : sequence of Corner
        The corners of the ±rel box (each with its ``factors``).
    res : RobustResult, optional
        The result the corners belong to (its verdicts, when it has them).
    """
    unst = np.array([corner_verdict(c, res) == "unstable" for c in corners])
    rho = np.array([c.spectral_radius for c in corners])
    out = {}
    for p in corners[0].factors:
        lo = np.array([c.factors[p] < 1 for c in corners])
        if lo.any() and (~lo).any():
            out[p] = (float(np.mean(unst[lo]) - np.mean(unst[~lo])),
                      float(np.mean(rho[lo]) - np.mean(rho[~lo])))
        else:
            out[p] = (0.0, 0.0)
    return out


def robust_figure(res: Any, axes: Sequence[str] | None = None) -> Figure:
    """``robust.png``: every corner placed by the two parameters that matter most.

    Left: a 16 × 16 map of the 2⁸ corners; the big quadrants are the two chosen
    parameters at ±rel (``axes``, default the two with the largest
    :func:`parameter_influence`), the cells inside them the other six; colour = verdict
    (unstable and not settled told apart). Right: the spectral radius against the first
    parameter's factor, and the share of bad corners at −rel / +rel of each parameter.

    Parameters
    ----------
    res : RobustResult or ChainResult
        The analysis.
    axes : sequence of str, optional
        The two parameters of the map (default: the two with the largest
        :func:`parameter_influence`).
    """
    corners = res.corners
    params = list(corners[0].factors)
    infl = parameter_influence(corners, res)
    if axes is None:
        axes = sorted(params, key=lambda p: (-abs(infl[p][0]), -abs(infl[p][1])))[:2]
    px, py = axes
    others = [p for p in params if p not in (px, py)]
    half = len(others) // 2
    ox, oy = others[:half], others[half:]
    nx, ny = 2 ** (len(ox) + 1), 2 ** (len(oy) + 1)

    def code(c, outer, inner):
        bits = [c.factors[outer] > 1] + [c.factors[p] > 1 for p in inner]
        return sum(int(b) << (len(bits) - 1 - i) for i, b in enumerate(bits))

    grid = np.full((ny, nx, 3), 1.0)
    from matplotlib.colors import to_rgb

    verdicts = [corner_verdict(c, res) for c in corners]
    for c, v in zip(corners, verdicts, strict=True):
        grid[code(c, py, oy), code(c, px, ox)] = to_rgb(VERDICT_COLOURS.get(v, "#7f7f7f"))
    fig, ax = plt.subplots(1, 3, figsize=(15, 5), gridspec_kw={"width_ratios": (1.3, 1, 1)})
    am = ax[0]
    am.set_gid("corner_map")
    am.imshow(grid, origin="lower", interpolation="nearest", extent=(0, nx, 0, ny))
    am.axvline(nx / 2, color="k", lw=1.5)
    am.axhline(ny / 2, color="k", lw=1.5)
    rel = getattr(res, "rel", 0.1)
    am.set_xticks([nx / 4, 3 * nx / 4], [f"{px} −{rel:.0%}", f"{px} +{rel:.0%}"])
    am.set_yticks([ny / 4, 3 * ny / 4], [f"{py} −{rel:.0%}", f"{py} +{rel:.0%}"])
    am.set_xlabel(f"{px} (outer), then {', '.join(ox)} (inner, binary −/+)")
    am.set_ylabel(f"{py} (outer), then {', '.join(oy)} (inner, binary −/+)")
    from matplotlib.patches import Patch

    counts = {k: verdicts.count(k) for k in VERDICT_COLOURS if verdicts.count(k)}
    am.legend(handles=[Patch(color=VERDICT_COLOURS[k], label=f"{k} ({n})")
                       for k, n in counts.items()],
              loc="upper center", bbox_to_anchor=(0.5, -0.12), ncol=3, fontsize=8)
    # spectral radius against the first parameter, coloured by verdict
    ar = ax[1]
    rng = np.random.default_rng(0)  # jitter only: the plot is the same every time
    for v in counts:
        sel = [i for i, w in enumerate(verdicts) if w == v]
        xs = np.array([corners[i].factors[px] for i in sel]) + rng.uniform(-0.3, 0.3, len(sel)) * rel
        ar.scatter(xs, [corners[i].spectral_radius for i in sel], s=10,
                   c=VERDICT_COLOURS[v], label=v)
    ar.axhline(1.0, color="k", lw=0.8)
    ar.set_xticks([1 - rel, 1 + rel], [f"{px} −{rel:.0%}", f"{px} +{rel:.0%}"])
    ar.set_ylabel("spectral radius (linearized discrete loop)")
    ar.grid(True, alpha=0.3)
    # which parameters matter
    ab = ax[2]
    ab.set_gid("influence")
    xs = np.arange(len(params))
    for off, side, shade in ((-0.2, "−", 0.55), (0.2, "+", 1.0)):
        base = np.zeros(len(params))
        for v in ("unstable", "saturated", "not settled"):
            share = np.array([np.mean([w == v for c, w in zip(corners, verdicts, strict=True)
                                       if (c.factors[p] < 1) == (side == "−")])
                              for p in params])
            ab.bar(xs + off, share, 0.4, bottom=base, color=VERDICT_COLOURS[v], alpha=shade,
                   edgecolor="k", lw=0.5,
                   label=f"{v} at {side}{rel:.0%}" if share.any() else None)
            base += share
    ab.set_xticks(xs, params)
    ab.set_ylabel("share of the corners at −rel (left) / +rel (right)")
    if ab.get_legend_handles_labels()[0]:
        ab.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    ab.grid(True, axis="y", alpha=0.3)
    fig.suptitle(f"{Path(str(res.controller)).stem} on {res.plant}: ±{rel:.0%} box, "
                 + ", ".join(f"{n} {k}" for k, n in counts.items()))
    fig.tight_layout()
    return fig


def plot_robust(res: Any, path: str | Path, axes: Sequence[str] | None = None) -> Path:
    """Draw :func:`robust_figure` to ``path`` and close it.

    Parameters
    ----------
    res : RobustResult or ChainResult
        The analysis (:func:`piezoctl.analysis.robust.analyse`,
        :func:`piezoctl.analysis.robust_chain.check_chain`).
    path : str or Path
        The PNG to write.
    axes : sequence of str, optional
        The two parameters of the map (default: the two that matter most).
    """
    fig = robust_figure(res, axes)
    path = Path(path)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
