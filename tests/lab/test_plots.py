"""plot.png and robust.png: the elements a reader looks for are there (headless, Agg)."""

from __future__ import annotations

import math

import matplotlib
import numpy as np
import pytest
from piezoctl.analysis.robust import PARAMETERS, Corner, RobustResult
from piezoctl.logs.plots import corner_verdict, robust_figure, run_figure


def synthetic_log(peak_u: float, spike_at: float | None = None, with_fm: bool = True):
    """A step at 0.1 s, a disturbance at 0.5 s, voltage around ``peak_u``."""
    t = np.arange(0, 1.0, 1e-4)
    r = np.where(t >= 0.1, 1e-5, 0.0)
    y = r * (1 - np.exp(-(t - 0.1).clip(0) * 40))
    u = peak_u * (1 - np.exp(-(t - 0.1).clip(0) * 40)) * (t >= 0.1)
    if spike_at is not None:
        u[np.searchsorted(t, spike_at)] = 80.0
    fm = np.where(t >= 0.5, 1e-5, 0.0) if with_fm else np.full_like(t, math.nan)
    return {"t": t, "r": r, "y": y, "u": u, "F_m": fm}


def gids(fig, kind: str = "lines"):
    return [a.get_gid() for ax in fig.axes for a in getattr(ax, kind) if a.get_gid()]


def test_limit_lines_only_when_the_signal_is_near():
    small = run_figure(synthetic_log(8.0), "small", u_limit=80.0)
    assert "u_limit" not in gids(small)
    # the voltage axis is scaled to the 8 V signal, not to the ±80 V limit
    ax_u = next(a for a in small.axes if a.get_ylabel() == "voltage u [V]")
    lo, hi = ax_u.get_ylim()
    assert hi < 12 and lo > -3
    near = run_figure(synthetic_log(8.0, spike_at=0.2), "spike", u_limit=80.0)
    ax_u = next(a for a in near.axes if a.get_ylabel() == "voltage u [V]")
    assert [line.get_gid() for line in ax_u.lines].count("u_limit") == 1  # +80 V only
    assert ax_u.get_ylim()[1] >= 80.0
    assert ax_u.get_ylim()[0] > -10  # only the side the signal comes near
    # the one-sample 80 V spike is marked
    peak = next(line for line in ax_u.lines if line.get_gid() == "u_peak")
    assert peak.get_ydata()[0] == pytest.approx(80.0)
    for f in (small, near):
        matplotlib.pyplot.close(f)


def test_disturbance_panel_with_onset_and_zooms():
    fig = run_figure(synthetic_log(8.0), "x", u_limit=80.0,
                     metrics={"peak_abs_u_V": 8.0, "rms_error_m": 1e-6})
    axes = {a.get_gid(): a for a in fig.axes if a.get_gid()}
    assert {"F_m", "zoom_step", "zoom_disturbance", "metrics"} <= set(axes)
    onset = [line for line in axes["F_m"].lines if line.get_gid() == "onset"]
    assert onset and onset[0].get_xdata()[0] == pytest.approx(0.5, abs=2e-4)
    z = axes["zoom_disturbance"].get_xlim()
    assert z[0] < 0.5 < z[1] and z[1] - z[0] < 0.6
    assert axes["zoom_step"].get_xlim()[0] < 0.1 < axes["zoom_step"].get_xlim()[1]
    assert "peak |u|" in axes["metrics"].texts[0].get_text()
    matplotlib.pyplot.close(fig)


def test_no_disturbance_no_fm_panel():
    log = synthetic_log(8.0)
    log["F_m"] = np.zeros_like(log["t"])
    fig = run_figure(log, "x", u_limit=80.0)
    assert "F_m" not in [a.get_gid() for a in fig.axes]
    assert "zoom_disturbance" not in [a.get_gid() for a in fig.axes]
    matplotlib.pyplot.close(fig)


def _corner(i, factors, rho, nl, at_lim=0.0):
    return Corner(i, factors, rho, 1.0, rho < 1, 1e-9, 5.0, at_lim, nl)


def test_robust_map_against_the_parameters_that_matter():
    import itertools

    corners = []
    for i, signs in enumerate(itertools.product((0.9, 1.1), repeat=len(PARAMETERS))):
        f = dict(zip(PARAMETERS, signs, strict=True))
        bad = f["k"] < 1 and f["k1"] > 1  # unstable only at k -10 % with k1 +10 %
        slow = f["R"] > 1 and not bad  # "not settled" off the rails
        corners.append(_corner(i, f, 1.01 if bad else 0.999, None if bad else not slow))
    res = RobustResult("ctrl", "paper", 0.1, corners)
    verdicts = [corner_verdict(c) for c in corners]
    assert verdicts.count("unstable") == 64 and verdicts.count("not settled") == 96
    fig = robust_figure(res)
    m = next(a for a in fig.axes if a.get_gid() == "corner_map")
    labels = [t.get_text() for t in m.get_xticklabels() + m.get_yticklabels()]
    assert any(lbl.startswith("k ") for lbl in labels) and any(lbl.startswith("k1 ") for lbl in
                                                               labels)
    img = m.images[0].get_array()
    reds = np.all(np.isclose(img, matplotlib.colors.to_rgb("#d62728")), axis=-1)
    oranges = np.all(np.isclose(img, matplotlib.colors.to_rgb("#ff9f1a")), axis=-1)
    assert reds.sum() == 64 and oranges.sum() == 96
    # the unstable corners fill one quadrant: k -10 % (left half) x k1 +10 % (upper half)
    assert reds[8:, :8].all()
    assert "64 unstable" in fig._suptitle.get_text()
    matplotlib.pyplot.close(fig)


def test_robust_map_uses_the_results_own_verdicts():
    """A result with ``verdict(corner).kind`` (ok / unstable / saturated / not settled)
    is drawn with those verdicts."""
    import itertools
    from types import SimpleNamespace

    class Judged(RobustResult):
        def verdict(self, c):
            return SimpleNamespace(kind="saturated" if c.factors["R"] > 1 else "ok")

    corners = [_corner(i, dict(zip(PARAMETERS, s, strict=True)), 0.999, True)
               for i, s in enumerate(itertools.product((0.9, 1.1), repeat=len(PARAMETERS)))]
    fig = robust_figure(Judged("ctrl", "paper", 0.1, corners))
    img = next(a for a in fig.axes if a.get_gid() == "corner_map").images[0].get_array()
    purple = np.all(np.isclose(img, matplotlib.colors.to_rgb("#9467bd")), axis=-1)
    green = np.all(np.isclose(img, matplotlib.colors.to_rgb("#2ca02c")), axis=-1)
    assert purple.sum() == 128 and green.sum() == 128
    matplotlib.pyplot.close(fig)


def test_wire_run_title_names_transport_bench_observer_clock():
    from piezoctl.logs.plots import wire_subtitle

    sub = wire_subtitle("serial:/dev/pts/7", "emulator realistic", "paper_kalman", "lockstep")
    fig = run_figure(synthetic_log(8.0, with_fm=False), "exp: icsmc_paper on plant paper",
                     80.0, subtitle=sub)
    title = fig._suptitle.get_text()
    for part in ("via serial:/dev/pts/7", "bench emulator realistic", "observer paper_kalman",
                 "clock lockstep"):
        assert part in title
    matplotlib.pyplot.close(fig)


def test_a_run_that_stopped_before_the_disturbance_has_no_disturbance_zoom():
    log = {k: v[:3000] for k, v in synthetic_log(8.0, with_fm=False).items()}  # 0.3 s
    from types import SimpleNamespace

    from piezoctl_core.experiment import Reference

    exp = SimpleNamespace(reference=Reference("step", 1e-5, 0.1),
                          disturbance={"kind": "step", "t0": 0.5, "amplitude": 1e-5})
    fig = run_figure(log, "x", 80.0, exp=exp)
    gids_ = [a.get_gid() for a in fig.axes]
    assert "zoom_step" in gids_ and "zoom_disturbance" not in gids_
    assert fig.axes[0].get_xlim()[1] < 0.4
    matplotlib.pyplot.close(fig)
