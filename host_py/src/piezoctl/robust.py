"""Robust stability over the uncertainty box (Section 4.2: ±10 % on m, g, k, k1, L, R, k2, k3).

For every corner of the box:

* **linearized**: the discrete-time closed loop at the origin. The plant is the emulator's
  linearization (eq. 10, hysteresis slope folded in) discretised with a zero-order hold;
  the controller's Jacobian is taken by central differences of the *C controller itself*
  (so no control law is re-implemented here). State [x_k, z_{k-1}]; stable iff the spectral
  radius is < 1.
* **nonlinear**: an experiment (the CLI uses the paper's 10 um step, no disturbance) run
  on the perturbed plant; it counts as stable when, over the last 10 % of the run, the
  error stays below ``settle_tol`` times the reference amplitude and the voltage never
  touches the limit (an unstable corner limit-cycles at the rails instead).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
from piezoctl_core.experiment import Experiment
from scipy.linalg import expm
from threadpoolctl import threadpool_limits

from piezoctl.controller import Controller, load_controller
from piezoctl.verdict import NOT_SETTLED, OK, SATURATED, UNSTABLE, Verdict, corner_verdict

PARAMETERS = ("m", "g", "k", "k1", "L", "R", "k2", "k3")


@dataclass(frozen=True)
class Corner:
    """One corner: relative factors (1 ± rel) per parameter, and the results."""

    index: int
    factors: dict[str, float]
    spectral_radius: float
    slowest_pole_rad_s: float
    linear_stable: bool
    final_error_m: float = math.nan
    peak_abs_u_V: float = math.nan
    time_at_limit_end_s: float = math.nan
    nonlinear_stable: bool | None = None

    @property
    def stable(self) -> bool:
        """Linearized loop stable and the nonlinear run (if any) settled."""
        return self.linear_stable and self.nonlinear_stable is not False

    def label(self) -> str:
        """The corner as ``m+ g- ...`` (which parameters are up or down)."""
        return " ".join(f"{p}{'+' if f > 1 else '-'}" for p, f in self.factors.items()
                        if f != 1.0) or "nominal"


@dataclass
class RobustResult:
    """Every corner of the uncertainty box for one controller and plant."""

    controller: str
    plant: str
    rel: float
    corners: list[Corner] = field(default_factory=list)
    #: Length of the nonlinear runs [s] (None: linear analysis only).
    duration_s: float | None = None

    def verdict(self, c: Corner) -> Verdict:
        """Unstable, saturated, not settled or ok (:func:`piezoctl.verdict.corner_verdict`)."""
        return corner_verdict(c.linear_stable, c.spectral_radius, c.slowest_pole_rad_s,
                              c.nonlinear_stable, c.time_at_limit_end_s, self.duration_s)

    def counts(self) -> dict[str, int]:
        """Corners per verdict kind."""
        out = dict.fromkeys((OK, UNSTABLE, SATURATED, NOT_SETTLED), 0)
        for c in self.corners:
            out[self.verdict(c).kind] += 1
        return out

    @property
    def n_unstable(self) -> int:
        """Corners whose linearized loop is unstable (not those merely slow to settle)."""
        return sum(not c.linear_stable for c in self.corners)

    def summary(self) -> str:
        """``256 corners: 128 ok, 64 unstable, 0 saturated, 64 not settled``."""
        n = self.counts()
        return (f"{len(self.corners)} corners: {n[OK]} ok, {n[UNSTABLE]} unstable, "
                f"{n[SATURATED]} saturated, {n[NOT_SETTLED]} not settled")

    def table(self) -> str:
        """A text table of the corners and their verdicts."""
        lines = [f"robustness of {self.controller} on plant {self.plant}: ±{self.rel:.0%} box, "
                 f"{self.summary()}",
                 f"{'#':>3s}  {'corner':40s} {'rho':>9s} {'slow pole':>10s} {'lin':>4s} "
                 f"{'final err':>10s} {'peak|u|':>8s} {'nonlin':>6s} verdict"]
        for c in self.corners:
            nl = "-" if c.nonlinear_stable is None else ("ok" if c.nonlinear_stable else "FAIL")
            lines.append(f"{c.index:3d}  {c.label():40s} {c.spectral_radius:9.6f} "
                         f"{c.slowest_pole_rad_s:10.3f} {'ok' if c.linear_stable else 'FAIL':>4s} "
                         f"{c.final_error_m * 1e9:8.2f}nm {c.peak_abs_u_V:8.2f} {nl:>6s} "
                         f"{self.verdict(c).kind}")
        return "\n".join(lines)


def controller_jacobian(ctrl_factory: Callable[[], Controller], eps: Sequence[float] | None = None
                        ) -> tuple[np.ndarray, float]:
    """d u / d x (including the integral update inside the step) and d u / d z_prev at the
    origin with r = 0, by central differences of the controller's first step."""
    eps = eps or (1e-9, 1e-7, 1e-12, 1e-10)
    Jx = np.zeros(4)
    for i, h in enumerate(eps):
        x = [0.0] * 4
        up, um = ctrl_factory(), ctrl_factory()
        x[i] = h
        u_p = up.step(x, 0.0).u_unsat
        x[i] = -h
        u_m = um.step(x, 0.0).u_unsat
        Jx[i] = (u_p - u_m) / (2 * h)
    hz = 1e-12
    vals = []
    for sgn in (1, -1):
        c = ctrl_factory()
        c._inst.z_hi = sgn * hz  # the integral is caller-visible state in the C instance
        vals.append(c.step([0.0] * 4, 0.0).u_unsat)
    Jz = (vals[0] - vals[1]) / (2 * hz)
    return Jx, Jz


def closed_loop_matrix(A: np.ndarray, B: np.ndarray, Ts: float, phi_l: float,
                       Jx: np.ndarray, Jz: float) -> np.ndarray:
    """5x5 discrete closed loop in [x_k, z_{k-1}] with ZOH on u."""
    n = A.shape[0]
    M = np.zeros((n + 1, n + 1))
    M[:n, :n], M[:n, n:] = A, B
    E = expm(M * Ts)
    Ad, Bd = E[:n, :n], E[:n, n:]
    cl = np.zeros((n + 1, n + 1))
    cl[:n, :n] = Ad + Bd @ Jx[None, :]
    cl[:n, n] = (Bd * Jz)[:, 0]
    cl[n, 0] = -Ts * phi_l
    cl[n, n] = 1.0
    return cl


# 5x5 matrices: BLAS threads only cost (an expm took 13 ms on the loaded 2-core machine
# with OpenBLAS threads, 0.1 ms with one)
@threadpool_limits.wrap(limits=1)
def box_corners(rel: float | Mapping[str, float]) -> list[dict[str, float]]:
    """The corners of the box: per parameter of :data:`PARAMETERS` the factor 1 ± its
    relative range (``rel`` one number for all, or a mapping; a parameter absent from the
    mapping or at 0 stays nominal, and its duplicate corners are dropped)."""
    rels = ({p: float(rel) for p in PARAMETERS} if not isinstance(rel, Mapping)
            else {p: float(rel.get(p, 0.0)) for p in PARAMETERS})
    bad = sorted(set(rel) - set(PARAMETERS)) if isinstance(rel, Mapping) else []
    if bad:
        raise ValueError(f"unknown parameter(s) in the box: {', '.join(bad)} "
                         f"(allowed: {', '.join(PARAMETERS)})")
    choices = [(1 - r, 1 + r) if r > 0 else (1.0,) for r in rels.values()]
    return [dict(zip(PARAMETERS, f, strict=True)) for f in itertools.product(*choices)]


def analyse(controller: str | Path, plant_preset: str, rel: float | Mapping[str, float] = 0.10,
            rate_hz: float = 1e4,
            experiment: Experiment | None = None, nonlinear: bool = True,
            settle_tol: float = 0.02, progress: Callable[[int, int], None] | None = None,
            engine: str | None = None) -> RobustResult:
    """Linearized and (optionally) nonlinear stability at every corner of the ±rel box.

    ``engine`` is that of the nonlinear runs (:func:`piezoctl.sim.simulate`; None: its
    default, the C loop). ``rel`` is one relative range for every parameter or one per
    parameter (:func:`box_corners`)."""
    from piezoctl_emulator.presets import load_plant

    from piezoctl.sim import build_controller, simulate

    ctrl_cache: list[Controller] = []

    def reused(e: Experiment) -> Controller:  # one controller, reset per corner
        if not ctrl_cache:
            ctrl_cache.append(build_controller(e))
        ctrl_cache[0].reset()
        return ctrl_cache[0]

    Ts = 1.0 / rate_hz
    nominal, hyst = load_plant(plant_preset)
    Jx, Jz = controller_jacobian(lambda: load_controller(controller, Ts))
    res = RobustResult(str(controller), str(plant_preset),
                       max(rel.values(), default=0.0) if isinstance(rel, Mapping) else rel)
    corners = box_corners(rel)
    for idx, factors in enumerate(corners):
        params = replace(nominal, **{p: getattr(nominal, p) * f for p, f in factors.items()})
        A, B, _ = params.linear_model(hyst.slope_at_origin() if hyst is not None else 0.0)
        cl = closed_loop_matrix(A, B, Ts, params.phi_l, Jx, Jz)
        eig = np.linalg.eigvals(cl)
        rho = float(np.max(np.abs(eig)))
        slow = float(-np.log(rho) / Ts) if rho > 0 else math.inf
        corner = Corner(idx, factors, rho, slow, rho < 1.0)
        if nonlinear and experiment is not None:
            sim = simulate(replace(experiment, controller=str(controller), rate_hz=rate_hz),
                           plant=(params, hyst.copy() if hyst else None), engine=engine,
                           controller_factory=reused)
            log, m = sim.log, sim.metrics
            tail = log["t"] >= log["t"][-1] - 0.1 * experiment.duration
            at_lim = float(np.count_nonzero(np.abs(log["u"][tail]) >= 80 * (1 - 1e-6)) * Ts)
            final = float(np.max(np.abs((log["r"] - log["y"])[tail])))
            scale = max(float(np.max(np.abs(log["r"]))), 1e-12)
            corner = replace(corner, final_error_m=final, peak_abs_u_V=m["peak_abs_u_V"],
                             time_at_limit_end_s=at_lim,
                             nonlinear_stable=bool(final < settle_tol * scale and at_lim == 0.0))
        res.corners.append(corner)
        if progress:
            progress(idx + 1, len(corners))
    return res


def plot_robust(res: RobustResult, path: str | Path) -> Path:
    """``robust.png``: the corners against the parameters that matter
    (:func:`piezoctl.plots.robust_figure`)."""
    from piezoctl.plots import plot_robust as _plot

    return _plot(res, path)
