"""``piezoctl design --auto``: the sliding poles, lambda and delta chosen by optimisation.

Objective: the largest tracking bandwidth -- the slowest sliding pole ``w1`` [rad/s] --
such that

* every corner of the box is stable with a margin: spectral radius of the sampled
  closed loop <= 1 - eps (the linearized loop of :mod:`piezoctl.robust`, the C
  controller's own Jacobian, one per candidate);
* the peak voltage on the nominal plant for a stated reference (default a 10 um, 1 Hz
  sine) stays within ``u_frac`` of the limit, and the run does not ride the rails;
* the nominal 10 um step of the design check (:mod:`piezoctl.design.check`) settles
  without riding the rails (a fast design can be linearly stable at every corner and
  still lose the loop once a large step saturates the amplifier).

With ``delay`` (whole periods of command delay, a real-time bench over a wire) both the
corner loops (:func:`piezoctl.robust.closed_loop_matrix`) and the nonlinear runs
(``Experiment.command_delay``) have the delay in the loop, and each corner is also
linearized at the rest states of ± the reference amplitude
(:func:`piezoctl.robust.operating_jacobians`: the switching gain grows with the state).

The search is :func:`scipy.optimize.differential_evolution` over
``log10 w1, log10(w2/w1), log10 w3, log10 lambda, log10 delta`` (``w4 = 1.4 w3``),
with a fixed seed (deterministic), on a penalised objective. Every evaluated candidate
is kept: the trade-off table (bandwidth vs worst-corner margin vs peak voltage) is the
non-dominated set of the feasible ones.
"""

from __future__ import annotations

import itertools
import math
import tempfile
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

#: Search box: log10 of w1 [rad/s], w2/w1, w3 [rad/s], lambda, delta.
BOUNDS = ((0.0, 3.3), (0.05, 1.0), (2.7, 3.9), (-6.0, -3.0), (-2.0, 0.0))
#: w4 = W4_RATIO * w3 (distinct fast poles).
W4_RATIO = 1.4


@dataclass(frozen=True)
class Candidate:
    """One evaluated design."""

    poles: tuple[float, float, float, float]
    lam: float
    delta: float
    worst_rho: float
    peak_u_V: float
    peak_err_rel: float
    saturated: bool
    #: The check's nominal 10 um step settles without riding the rails (None: not run).
    step_ok: bool | None = None

    @property
    def bandwidth_rad_s(self) -> float:
        """The slowest sliding pole's magnitude [rad/s]."""
        return -max(self.poles)

    def margin(self) -> float:
        """``1 - worst spectral radius`` (< 0: a corner is unstable)."""
        return 1.0 - self.worst_rho


@dataclass
class AutoResult:
    """The chosen design, and every candidate the search evaluated."""

    best: Candidate | None
    candidates: list[Candidate] = field(default_factory=list)
    eps: float = 1e-4
    u_max_V: float = 76.0

    def feasible(self, c: Candidate) -> bool:
        """Within the margin and the voltage limit."""
        return (c.worst_rho <= 1.0 - self.eps and c.peak_u_V <= self.u_max_V
                and not c.saturated and c.step_ok is not False)

    def tradeoff(self, n: int = 12) -> list[Candidate]:
        """Non-dominated feasible candidates (bandwidth up, margin up, peak |u| down),
        by bandwidth, at most ``n`` spread over the range."""
        ok = [c for c in self.candidates if self.feasible(c)]
        front = [c for c in ok if not any(
            o.bandwidth_rad_s >= c.bandwidth_rad_s and o.margin() >= c.margin()
            and o.peak_u_V <= c.peak_u_V and o != c and (
                o.bandwidth_rad_s > c.bandwidth_rad_s or o.margin() > c.margin()
                or o.peak_u_V < c.peak_u_V) for o in ok)]
        front.sort(key=lambda c: c.bandwidth_rad_s)
        if len(front) > n:
            idx = np.unique(np.linspace(0, len(front) - 1, n).round().astype(int))
            front = [front[i] for i in idx]
        return front

    def table(self) -> str:
        """The trade-off as text."""
        rows = [f"{'bandwidth':>10s} {'poles [rad/s]':>32s} {'lambda':>9s} {'delta':>7s} "
                f"{'worst rho':>10s} {'margin':>9s} {'peak|u|':>8s} {'peak err':>9s}"]
        for c in self.tradeoff():
            mark = " <- chosen" if c == self.best else ""
            rows.append(f"{c.bandwidth_rad_s / (2 * math.pi):8.2f}Hz "
                        f"{','.join(f'{p:.4g}' for p in c.poles):>32s} {c.lam:9.2e} "
                        f"{c.delta:7.3f} {c.worst_rho:10.6f} {c.margin():9.2e} "
                        f"{c.peak_u_V:7.1f}V {c.peak_err_rel:8.2%}{mark}")
        return "\n".join(rows)


def _poles(x: np.ndarray) -> tuple[float, float, float, float]:
    w1 = 10 ** x[0]
    w2 = w1 * (1 + 10 ** x[1])
    w3 = max(10 ** x[2], 1.2 * w2)
    return (-w1, -w2, -w3, -W4_RATIO * w3)


class _Evaluator:
    """Scores candidates; reuses :mod:`piezoctl.robust` for the corners and
    :func:`piezoctl.sim.simulate` for the reference run."""

    def __init__(self, plant: str, rate_hz: float, box: float | Mapping[str, float],
                 reference: Any, duration: float, design_kw: Mapping[str, Any],
                 tmp: Path, u_max_V: float = 76.0, delay: int = 0) -> None:
        from piezoctl_emulator.presets import load_plant

        from piezoctl.robust import box_corners

        self.plant, self.rate_hz, self.Ts = plant, rate_hz, 1.0 / rate_hz
        self.reference, self.duration = reference, duration
        self.design_kw, self.tmp, self.u_max_V = dict(design_kw), tmp, u_max_V
        self.delay = int(delay)
        # with a delay the loop is also linearized at the rest states of +-the reference
        # amplitude, where the ICSMC's state-dependent switching gain is higher
        amp = abs(float(getattr(reference, "amplitude", 0.0)))
        self.levels = (amp, -amp) if self.delay and amp else ()
        nominal, self.hyst = load_plant(plant)
        slope = self.hyst.slope_at_origin() if self.hyst is not None else 0.0
        self.models = []
        for f in box_corners(box):
            p = replace(nominal, **{k: getattr(nominal, k) * v for k, v in f.items()})
            A, B, _ = p.linear_model(slope)
            self.models.append((A, B, p.phi_l))
        self.models.sort(key=lambda m: -float(np.max(np.abs(np.linalg.eigvals(m[0])))))
        self.seen: dict[tuple[float, ...], Candidate] = {}
        self.count = itertools.count()

    def design(self, poles, lam, delta) -> dict:
        from .icsmc import design_icsmc

        return design_icsmc(self.plant_params, poles, lam=lam, delta=delta, delta_d=delta,
                            **self.design_kw)

    @property
    def plant_params(self):
        from piezoctl_core.plant import PlantParams

        return PlantParams.from_preset(self.plant)

    def evaluate(self, poles, lam, delta, *, full: bool = False) -> Candidate:
        from piezoctl_core.experiment import Experiment

        from piezoctl.controller import load_controller
        from piezoctl.robust import closed_loop_matrix, operating_jacobians
        from piezoctl.sim import simulate

        from .icsmc import write_controller_toml

        path = write_controller_toml(self.tmp / f"cand{next(self.count)}.toml",
                                     self.design(poles, lam, delta))
        jacs = operating_jacobians(lambda: load_controller(path, self.Ts), self.plant_params,
                                   self.levels)
        worst = 0.0
        for A, B, phi_l in self.models:
            rho = max(float(np.max(np.abs(np.linalg.eigvals(
                closed_loop_matrix(A, B, self.Ts, phi_l, Jx, Jz, self.delay)))))
                for _, Jx, Jz in jacs)
            worst = max(worst, rho)
            if rho >= 1.0 and not full:
                break  # unstable: no need for the other corners
        peak_u, err, sat = math.inf, math.inf, True
        if worst < 1.0 or full:
            exp = Experiment(name="auto", plant=self.plant, controller=str(path),
                             duration=self.duration, rate_hz=self.rate_hz,
                             reference=self.reference, disturbance={"kind": "none"},
                             command_delay=self.delay)
            log = simulate(exp).log
            u = np.asarray(log["u"])
            if np.all(np.isfinite(u)) and np.all(np.isfinite(log["y"])):
                peak_u = float(np.max(np.abs(u)))
                period = 1.0 / getattr(self.reference, "frequency", 1.0)
                tail = np.asarray(log["t"]) >= log["t"][-1] - period
                amp = max(abs(self.reference.amplitude), 1e-12)
                err = float(np.max(np.abs((log["r"] - log["y"])[tail]))) / amp
                sat = bool(np.count_nonzero(np.abs(u[tail]) >= 80 * (1 - 1e-6)) > 0)
        step_ok = None
        if worst < 1.0 and not sat and peak_u <= self.u_max_V:
            step_ok = self._step_ok(path)
        path.unlink(missing_ok=True)
        return Candidate(tuple(float(p) for p in poles), float(lam), float(delta), worst,
                         peak_u, err, sat, step_ok)

    def _step_ok(self, path: Path) -> bool:
        """The nominal 10 um step of :mod:`piezoctl.design.check` passes (the same
        :func:`piezoctl.robust.analyse` run and verdict the check applies)."""
        from piezoctl_core.experiment import Experiment, Reference

        from piezoctl.robust import analyse

        from .check import STEP_AMPLITUDE_M, STEP_DURATION_S

        exp = Experiment(name="auto_step", plant=self.plant, controller=str(path),
                         duration=STEP_DURATION_S, rate_hz=self.rate_hz,
                         reference=Reference("step", STEP_AMPLITUDE_M, 0.1),
                         disturbance={"kind": "none"})
        res = analyse(path, self.plant, rel={}, rate_hz=self.rate_hz, experiment=exp,
                      delay=self.delay)
        res.duration_s = STEP_DURATION_S
        return res.verdict(res.corners[0]).kind == "ok"


def auto_design(plant: str, rate_hz: float = 1e4, box: float | Mapping[str, float] = 0.10,
                *, eps: float = 1e-4, u_frac: float = 0.95, u_limit: float = 80.0,
                reference: Any = None, duration: float = 2.0, seed: int = 0,
                maxiter: int = 8, popsize: int = 5,
                design_kw: Mapping[str, Any] | None = None, delay: int = 0) -> AutoResult:
    """Search the poles, lambda and delta (see the module docstring).

    Parameters
    ----------
    plant : str
        Plant preset or file.
    rate_hz : float
        Control rate [Hz] of the check.
    box : float or mapping
        Uncertainty box (:func:`piezoctl.robust.box_corners`).
    eps : float
        Margin: worst spectral radius <= 1 - eps.
    u_frac : float
        Peak |u| on the reference run <= u_frac * u_limit.
    u_limit : float
        Voltage limit [V].
    reference : Reference, optional
        The stated reference (default 10 um, 1 Hz sine).
    duration : float
        Length of the reference run [s].
    seed : int
        Seed of the differential evolution (same seed, same result).
    maxiter, popsize : int
        Differential-evolution budget.
    design_kw : mapping, optional
        Extra arguments of :func:`piezoctl.design.design_icsmc` (uncertainty, F_m_max...).
    delay : int
        Whole periods of command delay in the loop (corners, reference run and step).

    Returns
    -------
    AutoResult
    """
    from piezoctl_core.experiment import Reference
    from scipy.optimize import differential_evolution
    from threadpoolctl import threadpool_limits

    reference = reference or Reference("sine", 1e-5, 0.0, 1.0)
    res = AutoResult(None, eps=eps, u_max_V=u_frac * u_limit)
    with tempfile.TemporaryDirectory() as tmp, threadpool_limits(limits=1):
        ev = _Evaluator(plant, rate_hz, box, reference, duration,
                        {"u_limit": u_limit, **(design_kw or {})}, Path(tmp), res.u_max_V,
                        delay)

        def score(x: np.ndarray) -> float:
            c = ev.evaluate(_poles(x), 10 ** x[3], 10 ** x[4])
            res.candidates.append(c)
            pen = 0.0
            if c.worst_rho > 1 - eps:
                pen += 10 + min(c.worst_rho - (1 - eps), 10.0) / eps
            if not math.isfinite(c.peak_u_V):
                pen += 100
            else:
                pen += 10 * max(0.0, c.peak_u_V / res.u_max_V - 1) + (10 if c.saturated else 0)
                pen += 5 if c.step_ok is False else 0
            return -math.log10(c.bandwidth_rad_s) + pen

        differential_evolution(score, BOUNDS, seed=seed, maxiter=maxiter, popsize=popsize,
                               polish=False, tol=0, init="sobol", updating="immediate")
        ok = [c for c in res.candidates if res.feasible(c)]
        if ok:
            best = max(ok, key=lambda c: (c.bandwidth_rad_s, c.margin()))
            # the chosen one with every corner evaluated (the search stops at the first
            # unstable corner)
            res.best = ev.evaluate(best.poles, best.lam, best.delta, full=True)
    return res


def plot_tradeoff(res: AutoResult, path: str | Path) -> Path:
    """Bandwidth against worst-corner margin, coloured by the peak voltage."""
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
