"""Robust stability over the uncertainty box (Section 4.2: ±10 % on m, g, k, k1, L, R, k2, k3).

For every corner of the box:

* **linearized**: the discrete-time closed loop at the origin. The plant is the emulator's
  linearization (eq. 10, hysteresis slope folded in) discretised with a zero-order hold;
  the controller's Jacobian is taken by central differences of the *C controller itself*
  (so no control law is re-implemented here). State [x_k, z_{k-1}]; stable iff the spectral
  radius is < 1. With a command delay of d periods (a bench that applies command k from
  a later period boundary) the state grows by the d commands in flight,
  [x_k, z_{k-1}, u_{k-1}, ..., u_{k-d}], and the plant is driven by u_{k-d}.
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
from typing import Any

import numpy as np
from piezoctl_core.experiment import Experiment
from scipy.linalg import expm
from threadpoolctl import threadpool_limits

from piezoctl.laws.controller import Controller, load_controller
from piezoctl.logs.verdict import NOT_SETTLED, OK, SATURATED, UNSTABLE, Verdict, corner_verdict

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
    #: The reference level [m] whose operating point gave ``spectral_radius`` (0: origin).
    worst_level_m: float = 0.0
    #: A beam with higher modes: the spectral radius of the loop with every mode (the law
    #: on the sensors, its filter stage; :func:`modal_closed_loop_matrix`), which must be
    #: < 1 (spillover); ``spectral_radius`` stays mode 1's, the margin's. NaN: one mode.
    modal_spectral_radius: float = math.nan
    #: Frequency [Hz] of the largest pole of that loop, ``|angle| / (2 pi Ts)`` (near a
    #: mode's frequency when that mode spills over; NaN: one mode).
    worst_pole_hz: float = math.nan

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
    #: Whole periods of command delay in the loop (0: the command acts in its period).
    delay: int = 0
    #: Bending modes of the plant in the linearized loop (1: the single-mode model).
    n_modes: int = 1
    #: Sections of the law's filter stage in the linearized loop (a beam with modes only).
    filter_sections: int = 0

    def worst_modal(self) -> Corner | None:
        """The corner whose loop with every mode has the largest spectral radius (None:
        one mode, or no corners)."""
        if self.n_modes <= 1 or not self.corners:
            return None
        return max(self.corners, key=lambda c: c.modal_spectral_radius)

    def modal_text(self) -> str:
        """``""`` for a single-mode plant; else ``the beam's 3 modes and the 2-section
        filter stage in the linearized loop``."""
        if self.n_modes <= 1:
            return ""
        filt = (f" and the {self.filter_sections}-section filter stage"
                if self.filter_sections else ", no filter stage,")
        return f"the beam's {self.n_modes} modes{filt} in the linearized loop"

    def verdict(self, c: Corner) -> Verdict:
        """Unstable, saturated, not settled or ok (:func:`piezoctl.logs.verdict.corner_verdict`)."""
        rho = c.modal_spectral_radius if c.modal_spectral_radius >= 1.0 else c.spectral_radius
        return corner_verdict(c.linear_stable, rho, c.slowest_pole_rad_s,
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
        dly = f", {self.delay}-period command delay" if self.delay else ""
        if self.n_modes > 1:
            w = self.worst_modal()
            dly += f", {self.modal_text()}" + (
                f" (worst: spectral radius {w.modal_spectral_radius:.6f}, pole at "
                f"{w.worst_pole_hz:.4g} Hz, {w.label()})" if w is not None else "")
        lines = [f"robustness of {self.controller} on plant {self.plant}: ±{self.rel:.0%} box"
                 f"{dly}, {self.summary()}",
                 f"{'#':>3s}  {'corner':40s} {'rho':>9s} {'slow pole':>10s} {'lin':>4s} "
                 f"{'final err':>10s} {'peak|u|':>8s} {'nonlin':>6s} verdict"
                 + (f" {'rho modes':>9s} {'at Hz':>7s}" if self.n_modes > 1 else "")]
        for c in self.corners:
            nl = "-" if c.nonlinear_stable is None else ("ok" if c.nonlinear_stable else "FAIL")
            modal = (f" {c.modal_spectral_radius:9.6f} {c.worst_pole_hz:7.1f}"
                     if self.n_modes > 1 else "")
            lines.append(f"{c.index:3d}  {c.label():40s} {c.spectral_radius:9.6f} "
                         f"{c.slowest_pole_rad_s:10.3f} {'ok' if c.linear_stable else 'FAIL':>4s} "
                         f"{c.final_error_m * 1e9:8.2f}nm {c.peak_abs_u_V:8.2f} {nl:>6s} "
                         f"{self.verdict(c).kind}{modal}")
        return "\n".join(lines)


def controller_jacobian(ctrl_factory: Callable[[], Controller], eps: Sequence[float] | None = None,
                        x_op: Sequence[float] | None = None, r_op: float = 0.0
                        ) -> tuple[np.ndarray, float]:
    """d u / d x (including the integral update inside the step) and d u / d z_prev, by
    central differences of the controller's first step: at the origin with r = 0, or at the
    operating point ``x_op`` with the reference ``r_op`` (the integral there: on the
    manifold, s = 0, for a controller with 5 manifold coefficients ``params.c``; else 0).

    The ICSMC's switching gain grows with the state and the reference (eqs. 22-24:
    ``k_i x_i^2 + ... + g_r r``), so its loop gain at a tracking operating point is higher
    than at the origin.

    Parameters
    ----------
    ctrl_factory : callable
        ``ctrl_factory() -> Controller``, a fresh controller per evaluation.
    eps : sequence of float, optional
        Central-difference steps of the four states [m, m/s, C, A]; default
        ``(1e-9, 1e-7, 1e-12, 1e-10)``.
    x_op : sequence of float, optional
        Operating state (default the origin).
    r_op : float, optional
        Reference at the operating point [m].
    """
    eps = eps or (1e-9, 1e-7, 1e-12, 1e-10)
    x_op = [0.0] * 4 if x_op is None else [float(v) for v in x_op]
    z_op = 0.0
    if any(x_op) or r_op:
        c = getattr(ctrl_factory().params, "c", None)
        if c is not None and len(c) == 5 and c[4] != 0:
            z_op = -sum(float(c[i]) * x_op[i] for i in range(4)) / float(c[4])

    def u_at(x: list[float], z: float) -> float:
        ctrl = ctrl_factory()
        ctrl._inst.z_hi = z  # the integral is caller-visible state in the C instance
        return ctrl.step(x, r_op).u_unsat

    Jx = np.zeros(4)
    for i, h in enumerate(eps):
        xp, xm = list(x_op), list(x_op)
        xp[i] += h
        xm[i] -= h
        Jx[i] = (u_at(xp, z_op) - u_at(xm, z_op)) / (2 * h)
    hz = 1e-12
    Jz = (u_at(x_op, z_op + hz) - u_at(x_op, z_op - hz)) / (2 * hz)
    return Jx, Jz


def equilibrium_state(params: Any, r: float) -> list[float]:
    """The plant's rest state with the tip at ``r`` (eq. 8a at rest, hysteresis left out):
    ``q = r / phi_l``, ``Q = -k q / k1``, no velocity, no current.

    Parameters
    ----------
    params : PlantParams
        The plant (``phi_l``, ``k``, ``k1``).
    r : float
        Tip position [m].
    """
    q = r / params.phi_l
    return [q, 0.0, -params.k * q / params.k1, 0.0]


def operating_jacobians(ctrl_factory: Callable[[], Controller], params: Any,
                        levels: Sequence[float] = ()) -> list[tuple[float, np.ndarray, float]]:
    """``(r, Jx, Jz)`` at the origin and at the rest state of each reference level in
    ``levels`` (:func:`equilibrium_state` of ``params``, the nominal plant).

    Parameters
    ----------
    ctrl_factory : callable
        ``ctrl_factory() -> Controller``, a fresh controller per evaluation.
    params : PlantParams
        The nominal plant of the rest states.
    levels : sequence of float, optional
        Reference levels [m] besides the origin.
    """
    out = [(0.0, *controller_jacobian(ctrl_factory))]
    for r in levels:
        if r:
            out.append((float(r), *controller_jacobian(
                ctrl_factory, x_op=equilibrium_state(params, float(r)), r_op=float(r))))
    return out


def closed_loop_matrix(A: np.ndarray, B: np.ndarray, Ts: float, phi_l: float,
                       Jx: np.ndarray, Jz: float, delay: int = 0) -> np.ndarray:
    """Discrete closed loop with ZOH on u: 5x5 in [x_k, z_{k-1}] when the command acts in
    its own period (``delay`` 0); with a command delay of ``delay`` whole periods,
    (5 + delay) square in [x_k, z_{k-1}, u_{k-1}, ..., u_{k-delay}], the plant driven by
    u_{k-delay} and u_k = Jx x_k + Jz z_{k-1} entering the queue.

    Parameters
    ----------
    A, B : ndarray
        Continuous plant matrices (4x4, 4) of eq. (10) in x = [q, qdot, Q, Qdot].
    Ts : float
        Control period [s] (zero-order hold on u).
    phi_l : float
        Tip displacement per modal coordinate, y = phi_l q [m/m].
    Jx : ndarray
        d u / d x of the controller, shape (4,) [V per state unit].
    Jz : float
        d u / d z_prev, the integral state's gain.
    delay : int, optional
        Whole periods of command delay.
    """
    n = A.shape[0]
    d = int(delay)
    if d < 0:
        raise ValueError(f"delay: must be >= 0 periods, got {delay!r}")
    M = np.zeros((n + 1, n + 1))
    M[:n, :n], M[:n, n:] = A, B
    E = expm(M * Ts)
    Ad, Bd = E[:n, :n], E[:n, n:]
    cl = np.zeros((n + 1 + d, n + 1 + d))
    cl[n, 0] = -Ts * phi_l
    cl[n, n] = 1.0
    if d == 0:
        cl[:n, :n] = Ad + Bd @ Jx[None, :]
        cl[:n, n] = (Bd * Jz)[:, 0]
        return cl
    cl[:n, :n] = Ad
    cl[:n, n + d] = Bd[:, 0]          # the plant gets u_{k-d}
    cl[n + 1, :n] = Jx                # u_k enters the queue
    cl[n + 1, n] = Jz
    for i in range(1, d):             # u_{k-i} -> u_{k-i-1}
        cl[n + 1 + i, n + i] = 1.0
    return cl


#: The fields of a higher mode the box scales, each by its corner's factor of the same
#: mode-1 parameter: ``k`` and ``m`` (every mode's frequency moves with mode 1's: the
#: beam's stiffness and mass are uncertain as a whole, the ratios of the modes fixed),
#: ``g``, ``k1``, ``k3``; ``phi_l`` (the mode shape) is not in the box.
MODE_SCALED = ("m", "g", "k", "k1", "k3")


def corner_plant(nominal: Any, factors: Mapping[str, float]) -> Any:
    """The plant at one corner: every parameter of ``factors`` scaled, and, on a beam with
    higher modes, each mode's fields of :data:`MODE_SCALED` by the same factors (a ±10 %
    box moves every mode's frequency sqrt(k_i/m_i) as mode 1's).

    Parameters
    ----------
    nominal : PlantParams
        The nominal plant.
    factors : mapping of str to float
        Relative factor per parameter of :data:`PARAMETERS`.
    """
    params = replace(nominal, **{p: getattr(nominal, p) * f for p, f in factors.items()})
    modes = getattr(nominal, "modes", ())
    if modes:
        params = replace(params, modes=tuple(
            replace(md, **{p: getattr(md, p) * factors[p] for p in MODE_SCALED if p in factors})
            for md in modes))
    return params


def filter_state_space(sections: Sequence[Sequence[float]]
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """The discrete state space ``(Af, Bf, Cf, Df)`` of a biquad chain
    (:mod:`piezoctl.laws.filters`, transposed direct form II, ``a0 = 1``), section 1 first:
    ``w_{k+1} = Af w_k + Bf x_k``, ``y_k = Cf w_k + Df x_k``.

    Parameters
    ----------
    sections : sequence of (b0, b1, b2, a1, a2)
        The chain.
    """
    Af = np.zeros((0, 0))
    Bf = np.zeros(0)
    Cf = np.zeros(0)
    Df = 1.0
    for b0, b1, b2, a1, a2 in sections:
        As = np.array([[-a1, 1.0], [-a2, 0.0]])
        Bs = np.array([b1 - a1 * b0, b2 - a2 * b0])
        Cs = np.array([1.0, 0.0])
        n = Af.shape[0]
        A2 = np.zeros((n + 2, n + 2))
        A2[:n, :n] = Af
        A2[n:, :n] = np.outer(Bs, Cf)
        A2[n:, n:] = As
        Af, Bf = A2, np.concatenate([Bf, Bs * Df])
        Cf, Df = np.concatenate([b0 * Cf, Cs]), b0 * Df
    return Af, Bf, Cf, float(Df)


def modal_closed_loop_matrix(A: np.ndarray, B: np.ndarray, Ts: float, Cm: np.ndarray,
                             phi_l: float, Jx: np.ndarray, Jz: float, delay: int = 0,
                             sections: Sequence[Sequence[float]] | None = None) -> np.ndarray:
    """The discrete closed loop of a law designed on one mode with a plant of any order
    (the whole beam, :func:`piezoctl_core.plant_model.modal_linear_model`): the law sees
    the sensors' state ``Cm x`` (``q = tip/phi_1``, ``q' = tip'/phi_1``, ``Q``, ``Q'``),
    its command goes through the filter stage ``sections`` (None: none) and ``delay``
    whole periods. State ``[x_k, z_{k-1}, w_k, u_{k-1}, ..., u_{k-delay}]`` (``w`` the
    filter's). With the 4-state plant, ``Cm = I`` and no filter it is
    :func:`closed_loop_matrix`.

    Parameters
    ----------
    A, B : ndarray
        Continuous plant (n x n, n x 1).
    Ts : float
        Control period [s] (zero-order hold).
    Cm : ndarray
        4 x n: the law's state from the plant's.
    phi_l : float
        Mode 1's tip per modal coordinate (the integral sees ``phi_l * (Cm x)[0]``, the tip).
    Jx, Jz : ndarray, float
        The law's Jacobian (without the filter stage).
    delay : int, optional
        Whole periods of command delay.
    sections : sequence of Section, optional
        The filter stage on the command.
    """
    from piezoctl.analysis.discrete import zoh as _zoh  # cached: the same corners again and again

    n = A.shape[0]
    d = int(delay)
    if d < 0:
        raise ValueError(f"delay: must be >= 0 periods, got {delay!r}")
    Ad, Bd = _zoh(A, np.reshape(B, (n, 1)), Ts)
    Bd = Bd[:, 0]
    Af, Bf, Cf, Df = filter_state_space(sections or [])
    nf = Af.shape[0]
    iz, iw = n, n + 1
    N = n + 1 + nf + d
    cl = np.zeros((N, N))
    # u_law = K [x; z];  u = Cf w + Df u_law
    K = np.zeros(N)
    K[:n] = Jx @ Cm
    K[iz] = Jz
    u = Df * K
    u[iw:iw + nf] += Cf
    cl[iz, :n] = -Ts * phi_l * Cm[0]
    cl[iz, iz] = 1.0
    if nf:
        cl[iw:iw + nf, :] = np.outer(Bf, K)
        cl[iw:iw + nf, iw:iw + nf] += Af
    cl[:n, :n] = Ad
    if d == 0:
        cl[:n, :] += np.outer(Bd, u)
        return cl
    iu = iw + nf
    cl[:n, iu + d - 1] += Bd          # the plant gets u_{k-d}
    cl[iu, :] = u                     # u_k enters the queue
    for i in range(1, d):             # u_{k-i} -> u_{k-i-1}
        cl[iu + i, iu + i - 1] = 1.0
    return cl


def sensor_matrix(params: Any) -> np.ndarray:
    """4 x (2N+2): the sensors' state ``[tip/phi_1, tip'/phi_1, Q, Q']`` from the modal
    state of :func:`piezoctl_core.plant_model.modal_linear_model`."""
    phis = [params.phi_l, *(md.phi_l for md in params.modes)]
    n = len(phis)
    Cm = np.zeros((4, 2 * n + 2))
    for i, ph in enumerate(phis):
        Cm[0, 2 * i] = Cm[1, 2 * i + 1] = ph / params.phi_l
    Cm[2, 2 * n] = Cm[3, 2 * n + 1] = 1.0
    return Cm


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


def _worst(mats: Sequence[tuple[np.ndarray, float]], Ts: float) -> tuple[float, float, float]:
    """``(rho, r, f)``: the largest spectral radius over the loops ``(cl, r)`` (ties: the
    larger level, as ``max`` of ``(rho, r)``), its level and its pole's frequency [Hz]."""
    best: tuple[tuple[float, float], float] | None = None
    for cl, r in mats:
        ev = np.linalg.eigvals(cl)
        i = int(np.argmax(np.abs(ev)))
        key = (float(np.abs(ev[i])), r)
        if best is None or key > best[0]:
            best = (key, float(abs(np.angle(ev[i])) / (2 * math.pi * Ts)))
    assert best is not None
    return best[0][0], best[0][1], best[1]


def analyse(controller: str | Path, plant_preset: str, rel: float | Mapping[str, float] = 0.10,
            rate_hz: float = 1e4,
            experiment: Experiment | None = None, nonlinear: bool = True,
            settle_tol: float = 0.02, progress: Callable[[int, int], None] | None = None,
            engine: str | None = None, delay: int = 0,
            levels: Sequence[float] = ()) -> RobustResult:
    """Linearized and (optionally) nonlinear stability at every corner of the ±rel box.

    ``engine`` is that of the nonlinear runs (:func:`piezoctl.engines.sim.simulate`; None: its
    default, the C loop). ``rel`` is one relative range for every parameter or one per
    parameter (:func:`box_corners`). ``delay``: whole periods of command delay, in the
    linearized loop (:func:`closed_loop_matrix`) and in the nonlinear runs (the
    experiment's ``command_delay``). ``levels``: reference levels [m] at whose rest state
    (of the nominal plant) the controller is linearized too, besides the origin
    (:func:`operating_jacobians`); a corner's spectral radius is the largest over them.

    Parameters
    ----------
    controller : str or Path
        Controller preset name or TOML file.
    plant_preset : str
        Plant preset (or file) whose coefficients span the box.
    rel : float or mapping of str to float, optional
        Relative half-width of the box: one for every coefficient (0.10: ±10 %) or one per
        coefficient name (``{"k": 0.1}``; the others fixed), :func:`box_corners`.
    rate_hz : float, optional
        Control rate [Hz] of the linearized loop and the runs.
    experiment : Experiment, optional
        The nonlinear run of every corner; default the paper's 10 um step
        (:func:`piezoctl.analysis.robust_chain.step_experiment`).
    nonlinear : bool, optional
        Also simulate every corner (stable, saturated, settled); False: the linearized
        spectral radius only.
    settle_tol : float, optional
        Settled: max |r - y| over the last 10 % of the run below this fraction of the step.
    progress : callable, optional
        ``progress(done, total)`` after each corner.
    engine : {"c", "python"}, optional
        Engine of the nonlinear runs (:func:`piezoctl.engines.sim.simulate`; None: its default, C).
    delay : int, optional
        Whole periods of command delay, in the linearized loop (:func:`closed_loop_matrix`)
        and in the nonlinear runs (the experiment's ``command_delay``).
    levels : sequence of float, optional
        Reference levels [m] at whose rest state (of the nominal plant) the controller is
        linearized too, besides the origin (:func:`operating_jacobians`); a corner's
        spectral radius is the largest over them.
    """
    from piezoctl_emulator.presets import load_plant

    from piezoctl.engines.sim import build_controller, simulate

    ctrl_cache: list[Controller] = []

    def reused(e: Experiment) -> Controller:  # one controller, reset per corner
        if not ctrl_cache:
            ctrl_cache.append(build_controller(e))
        ctrl_cache[0].reset()
        return ctrl_cache[0]

    from piezoctl_core.plant_model import modal_linear_model, residual_design_params

    Ts = 1.0 / rate_hz
    nominal, hyst = load_plant(plant_preset)
    slope = hyst.slope_at_origin() if hyst is not None else 0.0
    modal = bool(getattr(nominal, "modes", ()))
    sections = None
    jacs = operating_jacobians(lambda: load_controller(controller, Ts), nominal, levels)
    if modal:
        # the whole beam: the law's own Jacobian (its filter stage taken off), the filter
        # as states of the loop, the rest states of the beam's static tip per charge
        sections = load_controller(controller, Ts).u_filter

        def law() -> Controller:
            c = load_controller(controller, Ts)
            c.set_u_filter(None)
            return c

        mjacs = operating_jacobians(law, residual_design_params(nominal), levels)
    res = RobustResult(str(controller), str(plant_preset),
                       max(rel.values(), default=0.0) if isinstance(rel, Mapping) else rel,
                       delay=int(delay), n_modes=int(nominal.n_modes) if modal else 1,
                       filter_sections=len(sections or ()))
    corners = box_corners(rel)
    for idx, factors in enumerate(corners):
        params = corner_plant(nominal, factors)
        A, B, _ = params.linear_model(slope)
        rho, r_worst = max((float(np.max(np.abs(np.linalg.eigvals(closed_loop_matrix(
            A, B, Ts, params.phi_l, Jx, Jz, delay))))), r) for r, Jx, Jz in jacs)
        slow = float(-np.log(rho) / Ts) if rho > 0 else math.inf
        corner = Corner(idx, factors, rho, slow, rho < 1.0, worst_level_m=r_worst)
        if modal:
            Am, Bm, _, _ = modal_linear_model(params, slope)
            Cm = sensor_matrix(params)
            mrho, _, f_worst = _worst([(modal_closed_loop_matrix(
                Am, Bm, Ts, Cm, params.phi_l, Jx, Jz, delay, sections), r)
                for r, Jx, Jz in mjacs], Ts)
            corner = replace(corner, modal_spectral_radius=mrho, worst_pole_hz=f_worst,
                             linear_stable=rho < 1.0 and mrho < 1.0)
        if nonlinear and experiment is not None:
            sim = simulate(replace(experiment, controller=str(controller), rate_hz=rate_hz,
                                   command_delay=int(delay)),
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
    (:func:`piezoctl.logs.plots.robust_figure`).

    Parameters
    ----------
    res : RobustResult
        The analysis (:func:`analyse`).
    path : str or Path
        The PNG to write.
    """
    from piezoctl.logs.robust_plot import plot_robust as _plot

    return _plot(res, path)
