"""``piezoctl design --auto``: the sliding poles, lambda and delta chosen by optimisation.

Objective: the largest tracking bandwidth -- the slowest sliding pole ``w1`` [rad/s] --
such that

* every corner of the box is stable with a margin: spectral radius of the sampled
  closed loop <= 1 - eps (the linearized loop of :mod:`piezoctl.analysis.robust`, the C
  controller's own Jacobian, one per candidate);
* the peak voltage on the nominal plant for a stated reference (default a 10 um, 1 Hz
  sine) stays within ``u_frac`` of the limit, and the run does not ride the rails;
* the nominal 10 um step of the design check (:mod:`piezoctl.analysis.design.check`) settles
  without riding the rails (a fast design can be linearly stable at every corner and
  still lose the loop once a large step saturates the amplifier).

On a beam with higher modes (a plant with ``[modes]``) the law is designed on the beam's
design model, mode 1 with the residual (quasi-static) compliance of the higher modes
(:func:`piezoctl_core.plant_model.residual_design_params`), and every corner is also
closed with the whole beam, linearized at the origin and at the rest states of ± the
reference amplitude and ± the check's 10 um step: the loop with every mode and the law's filter
stage (:func:`piezoctl.analysis.robust.modal_closed_loop_matrix`; on a bench the loop
with the observer and the amplifier, :func:`piezoctl.analysis.design.noise.loop_matrices`
with the modes), the box scaling every mode (:func:`piezoctl.analysis.robust.corner_plant`)
as ``robust`` and the design check do. A candidate whose loop with the modes has a
spectral radius >= 1 at a corner (spillover) is infeasible; the margin stays mode 1's
(a higher mode barely damped by the loop has its own damping's radius).

With ``delay`` (whole periods of command delay, a real-time bench over a wire) both the
corner loops (:func:`piezoctl.analysis.robust.closed_loop_matrix`) and the nonlinear runs
(``Experiment.command_delay``) have the delay in the loop, and each corner is also
linearized at the rest states of ± the reference amplitude
(:func:`piezoctl.analysis.robust.operating_jacobians`: the switching gain grows with the state).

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
#: On a beam with higher modes (ideal bench): the fast pair from 100 rad/s. A fast pair
#: above ~500 rad/s drives the velocity of mode 2 through q' = tip'/phi_1 and spills over
#: on euler_bernoulli_3modes at every pole set of :data:`BOUNDS` (docs/design.md).
MODAL_BOUNDS = ((0.0, 3.3), (0.05, 1.0), (2.0, 3.9), (-6.0, -3.0), (-2.0, 0.0))
#: w4 = W4_RATIO * w3 (distinct fast poles).
W4_RATIO = 1.4
#: On a bench: the nominal 10 um step's peak current within this fraction of the front
#: end's current range (the chain check's step: hard for a feedback law, smoothed over
#: ``[feedforward] smooth_s`` for the feedforward law ``design --feedforward`` writes).
STEP_CURRENT_FRAC = 0.9
#: Search box on a bench (``bench`` given): log10 of w1 [rad/s], of the natural frequency
#: of a complex pole pair [rad/s], its damping ratio, log10 of w4 [rad/s], lambda, delta.
#: A damped pair for the mechanical mode costs far less gain (and noise) than pulling the
#: 36.7 Hz mode apart onto the real axis (docs/design.md, "Designing for the bench").
BENCH_BOUNDS = ((1.0, 2.7), (2.2, 3.0), (0.15, 0.9), (2.3, 3.0), (-6.5, -4.0), (-2.0, 0.0))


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
    #: Noise gains on the bench (:class:`piezoctl.analysis.design.noise.NoiseGains`; None: no bench).
    noise: Any = None
    #: Why the noise alone is not acceptable on the bench (empty: it is).
    noise_refusals: tuple[str, ...] = ()
    #: On a bench: |tip / voltage disturbance| [m/V], geometric mean at the reference
    #: frequency and a tenth of it: the loop's stiffness against what the model misses
    #: (hysteresis error, a charge calibration error through the law's charge terms); the
    #: objective on a bench.
    rejection_m_per_V: float = math.nan
    #: On a plant with higher modes: the worst spectral radius over the corners of the
    #: loop with every mode and the filter stage (must be < 1; NaN: one mode, or not
    #: evaluated because mode 1's loop already failed).
    modal_rho: float = math.nan

    @property
    def bandwidth_rad_s(self) -> float:
        """The slowest sliding pole's magnitude [rad/s] (its real part for a pair)."""
        return -max(complex(p).real for p in self.poles)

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
        """Within the margin, the voltage limit and (on a bench) the noise limits."""
        return (c.worst_rho <= 1.0 - self.eps and c.peak_u_V <= self.u_max_V
                and not c.saturated and c.step_ok is not False and not c.noise_refusals
                and not c.modal_rho >= 1.0)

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
        bench = any(c.noise is not None for c in self.candidates)
        modal = any(math.isfinite(c.modal_rho) for c in self.candidates)
        rows = [f"{'bandwidth':>10s} {'poles [rad/s]':>40s} {'lambda':>9s} {'delta':>7s} "
                f"{'worst rho':>10s} {'margin':>9s} {'peak|u|':>8s} {'peak err':>9s}"
                + (f" {'rho modes':>10s}" if modal else "")
                + (f" {'u noise':>9s} {'du p99':>7s} {'tip/sn':>6s} {'I noise':>8s} "
                   f"{'tip/V':>9s}" if bench else "")]
        for c in self.tradeoff():
            mark = " <- chosen" if self.best is not None and c.poles == self.best.poles \
                and c.lam == self.best.lam else ""
            row = (f"{c.bandwidth_rad_s / (2 * math.pi):8.2f}Hz "
                   f"{','.join(_fmt_pole(p) for p in c.poles):>40s} {c.lam:9.2e} "
                   f"{c.delta:7.3f} {c.worst_rho:10.6f} {c.margin():9.2e} "
                   f"{c.peak_u_V:7.1f}V {c.peak_err_rel:8.2%}")
            if modal:
                row += f" {c.modal_rho:10.6f}"
            if bench and c.noise is not None:
                g = c.noise
                row += (f" {g.u_rms_V * 1e3:7.1f}mV {g.du_p99_V:6.3f}V {g.tip_ratio:6.3f} "
                        f"{g.current_rms_a * 1e6:6.2f}uA {c.rejection_m_per_V * 1e9:6.1f}nm")
            rows.append(row + mark)
        return "\n".join(rows)


@dataclass(frozen=True)
class ChainSpec:
    """The bench and observer a design is made for (``design --bench``, ``--observer``).

    Attributes
    ----------
    bench : DesignBench
        Devices, front end and command delay (:func:`piezoctl.analysis.design.noise.load_bench`).
    observer : ObserverDesign
        The observer at the design's rate.
    obs_slope : float
        Slope of the observer's fhat at the origin [V/C].
    u_noise_max : float
        Refuse a design whose sensor noise alone drives u above this rms [V].
    tip_ratio_max : float
        Refuse a design whose measured tip rms exceeds this many times the tip sensor's
        (0: no limit).
    """

    bench: Any
    observer: Any
    obs_slope: float
    u_noise_max: float = 0.05
    tip_ratio_max: float = 0.0


def _fmt_pole(p: complex) -> str:
    p = complex(p)
    return f"{p.real:.4g}" if p.imag == 0 else f"{p.real:.4g}{p.imag:+.4g}j"


def _bench_poles(x: np.ndarray) -> tuple[complex, complex, complex, complex]:
    """w1, a damped pair (natural frequency, damping ratio) and w4 (see BENCH_BOUNDS)."""
    w1, wn, zeta, w4 = 10 ** x[0], 10 ** x[1], float(x[2]), 10 ** x[3]
    pc = complex(-zeta * wn, wn * math.sqrt(max(1 - zeta * zeta, 0.0)))
    return (-w1, pc, pc.conjugate(), -max(w4, 1.05 * w1))


def _poles(x: np.ndarray) -> tuple[float, float, float, float]:
    w1 = 10 ** x[0]
    w2 = w1 * (1 + 10 ** x[1])
    w3 = max(10 ** x[2], 1.2 * w2)
    return (-w1, -w2, -w3, -W4_RATIO * w3)


class _Evaluator:
    """Scores candidates; reuses :mod:`piezoctl.analysis.robust` for the corners and
    :func:`piezoctl.engines.sim.simulate` for the reference run."""

    def __init__(self, plant: str, rate_hz: float, box: float | Mapping[str, float],
                 reference: Any, duration: float, design_kw: Mapping[str, Any],
                 tmp: Path, u_max_V: float = 76.0, delay: int = 0,
                 chain: ChainSpec | None = None, ff_smooth: float | None = None,
                 sections: Any = None) -> None:
        from piezoctl_core.plant import PlantParams
        from piezoctl_core.plant_model import modal_linear_model, residual_design_params
        from piezoctl_emulator.presets import load_plant

        from piezoctl.analysis.robust import box_corners, corner_plant, sensor_matrix

        self.plant, self.rate_hz, self.Ts = plant, rate_hz, 1.0 / rate_hz
        self.reference, self.duration = reference, duration
        self.design_kw, self.tmp, self.u_max_V = dict(design_kw), tmp, u_max_V
        self.delay = int(delay)
        self.chain = chain
        self.ff_smooth = ff_smooth
        self._last_design: dict = {}  # the tables of the candidate evaluate() wrote last
        # with a delay the loop is also linearized at the rest states of +-the reference
        # amplitude, where the ICSMC's state-dependent switching gain is higher
        amp = abs(float(getattr(reference, "amplitude", 0.0)))
        self.levels = (amp, -amp) if self.delay and amp else ()
        nominal, self.hyst = load_plant(plant)
        # the law's model: the plant, or on a beam with higher modes its design model
        # (mode 1 with the residual modes' static compliance; a one-mode plant unchanged)
        self._design_params = residual_design_params(PlantParams.from_preset(plant))
        slope = self.hyst.slope_at_origin() if self.hyst is not None else 0.0
        self.models = []
        #: on a beam with higher modes, per corner (A, B, Cm, phi_l) of the whole beam:
        #: Cm the sensors' state (ideal bench) or the rows of tip, charge, current (bench)
        self.modal_models: list[tuple[np.ndarray, np.ndarray, np.ndarray, float]] = []
        self.sections = list(sections) if sections else None
        modal = bool(getattr(nominal, "modes", ()))
        if modal:
            # on a beam with higher modes also at the rest states of +-the reference and
            # +-the check's 10 um step: the switching gain grows with the state, and a loop
            # stable at the origin can spill over there (euler_bernoulli_3modes: 0.9998 at
            # the origin, 1.0055 at 10 um; the nonlinear step then rides the rails)
            from .check import STEP_AMPLITUDE_M

            lv = sorted({a for a in (amp, STEP_AMPLITUDE_M) if a}, reverse=True)
            self.levels = tuple(x for a in lv for x in (a, -a))
        for f in box_corners(box):
            p = replace(nominal, **{k: getattr(nominal, k) * v for k, v in f.items()})
            A, B, _ = p.linear_model(slope)
            self.models.append((A, B, p.phi_l))
            if modal:
                pc = corner_plant(nominal, f)
                Am, Bm, _, Cb = modal_linear_model(pc, slope)
                Cm = (sensor_matrix(pc) if chain is None
                      else np.vstack([Cb, np.eye(Am.shape[0])[-1]]))
                self.modal_models.append((Am, Bm, Cm, pc.phi_l))
        dp = self._design_params if modal else nominal  # one mode: as before, to the bit
        self.nominal_model = dp.linear_model(slope)[:2] + (dp.phi_l,)
        #: the nominal plant of the noise gains: the whole beam on a plant with modes (as
        #: design's noise figures, :func:`piezoctl.analysis.design.noise.controller_noise_gains`)
        self.noise_model: tuple[Any, ...] | None = None
        if modal and chain is not None:
            Am, Bm, _, Cb = modal_linear_model(nominal, slope)
            self.noise_model = (Am, Bm, nominal.phi_l, np.vstack([Cb, np.eye(Am.shape[0])[-1]]))
        self.models.sort(key=lambda m: -float(np.max(np.abs(np.linalg.eigvals(m[0])))))
        # the corners most likely to spill over first (the search stops at an unstable one)
        self.modal_models.sort(key=lambda m: -float(np.max(np.abs(np.linalg.eigvals(m[0])))))
        self.seen: dict[tuple[float, ...], Candidate] = {}
        self.count = itertools.count()

    def design(self, poles, lam, delta) -> dict:
        from .icsmc import design_icsmc

        return design_icsmc(self.plant_params, poles, lam=lam, delta=delta, delta_d=delta,
                            **self.design_kw)

    @property
    def plant_params(self):
        """The law's design model (:func:`piezoctl_core.plant_model.residual_design_params`
        of the plant: the plant itself when it has one mode)."""
        return self._design_params

    def evaluate(self, poles, lam, delta, *, full: bool = False) -> Candidate:
        from piezoctl_core.experiment import Experiment

        from piezoctl.analysis.robust import closed_loop_matrix, operating_jacobians
        from piezoctl.engines.sim import simulate
        from piezoctl.laws.controller import load_controller

        from .icsmc import write_controller_toml

        self._last_design = self.design(poles, lam, delta)
        path = write_controller_toml(self.tmp / f"cand{next(self.count)}.toml",
                                     self._last_design)
        jacs = operating_jacobians(lambda: load_controller(path, self.Ts), self.plant_params,
                                   self.levels)
        worst = 0.0
        noise, refusals, rejection = None, (), math.nan
        if self.chain is not None:
            from .noise import limits_text, noise_gains

            ch = self.chain
            A, B, phi_l = self.nominal_model
            _, Jx0, Jz0 = jacs[0]
            if self.noise_model is not None:  # the whole beam, the law's filter stage
                An, Bn, phin, Cpn = self.noise_model
                noise = noise_gains(An, Bn, phin, self.Ts, Jx0, Jz0, ch.observer,
                                    ch.obs_slope, ch.bench, Cp=Cpn, sections=self.sections)
            else:
                noise = noise_gains(A, B, phi_l, self.Ts, Jx0, Jz0, ch.observer,
                                    ch.obs_slope, ch.bench)
            refusals = tuple(limits_text(noise, ch.bench, self.Ts, ch.u_noise_max))
            from .noise import voltage_rejection

            f_ref = float(getattr(self.reference, "frequency", 1.0))
            # the stiffness over the band: the geometric mean at f_ref and f_ref / 10
            rejection = math.sqrt(
                voltage_rejection(A, B, phi_l, self.Ts, Jx0, Jz0, ch.observer, ch.obs_slope,
                                  ch.bench.devices, self.delay, f_ref)
                * voltage_rejection(A, B, phi_l, self.Ts, Jx0, Jz0, ch.observer,
                                    ch.obs_slope, ch.bench.devices, self.delay, f_ref / 10))
            if ch.tip_ratio_max and noise.tip_ratio > ch.tip_ratio_max:
                refusals += (f"tip rms {noise.tip_ratio:.3g}x the sensor noise (limit "
                             f"{ch.tip_ratio_max:g}x)",)

        def loop_rho(A, B, phi_l, Jx, Jz) -> float:
            if self.chain is None:
                M = closed_loop_matrix(A, B, self.Ts, phi_l, Jx, Jz, self.delay)
            else:
                from .noise import loop_matrices

                M = loop_matrices(A, B, phi_l, self.Ts, Jx, Jz, self.chain.observer,
                                  self.chain.obs_slope, self.chain.bench.devices,
                                  self.delay)[0]
            return float(np.max(np.abs(np.linalg.eigvals(M))))

        for A, B, phi_l in self.models:
            rho = max(loop_rho(A, B, phi_l, Jx, Jz) for _, Jx, Jz in jacs)
            worst = max(worst, rho)
            if rho >= 1.0 and not full:
                break  # unstable: no need for the other corners
        modal_rho = math.nan
        if self.modal_models and (worst < 1.0 or full):
            modal_rho = self._modal_rho(jacs, full)
        stable = worst < 1.0 and not modal_rho >= 1.0
        peak_u, err, sat = math.inf, math.inf, True
        if stable or full:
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
        if stable and not sat and peak_u <= self.u_max_V and not refusals:
            step_ok = self._step_ok(path)
            if step_ok and self.chain is not None:
                refusals += self._step_current(path)
        path.unlink(missing_ok=True)
        return Candidate(tuple(complex(p) if complex(p).imag else float(complex(p).real)
                               for p in poles), float(lam), float(delta), worst,
                         peak_u, err, sat, step_ok, noise, refusals, rejection, modal_rho)

    def _modal_rho(self, jacs, full: bool) -> float:
        """The worst spectral radius over the corners of the loop with every mode of the
        beam and the filter stage (:func:`piezoctl.analysis.robust.modal_closed_loop_matrix`;
        on a bench :func:`piezoctl.analysis.design.noise.loop_matrices` with ``Cp``), as
        :func:`piezoctl.analysis.robust.analyse` and the chain check take it; stops at the
        first corner >= 1 unless ``full``. ``jacs``: the law's Jacobians (the candidate has
        no filter stage of its own: :attr:`sections` is the one the design writes)."""
        from piezoctl.analysis.robust import modal_closed_loop_matrix

        worst = 0.0
        for A, B, Cm, phi_l in self.modal_models:
            for _, Jx, Jz in jacs:
                if self.chain is None:
                    M = modal_closed_loop_matrix(A, B, self.Ts, Cm, phi_l, Jx, Jz, self.delay,
                                                 self.sections)
                else:
                    from .noise import loop_matrices

                    M = loop_matrices(A, B, phi_l, self.Ts, Jx, Jz, self.chain.observer,
                                      self.chain.obs_slope, self.chain.bench.devices,
                                      self.delay, Cp=Cm, sections=self.sections)[0]
                worst = max(worst, float(np.max(np.abs(np.linalg.eigvals(M)))))
            if worst >= 1.0 and not full:
                break
        return worst

    def _step_current(self, path: Path) -> tuple[str, ...]:
        """On a bench: the nominal 10 um step's peak current (the state, full-state run of
        0.5 s) must stay within ``STEP_CURRENT_FRAC`` of the front end's current range, as
        the chain check's step through the devices needs (the firmware faults on the first
        step otherwise). With ``ff_smooth`` (``design --feedforward``) the law run is the
        feedforward ICSMC the design writes, its step smoothed over ``ff_smooth`` as sim,
        run and the chain check give it; else the feedback's hard step."""
        from piezoctl_core.experiment import Experiment, Reference

        from piezoctl.engines.sim import simulate

        from .check import STEP_AMPLITUDE_M

        if self.ff_smooth is not None:
            from .icsmc import write_controller_toml

            ff = {k: dict(v) for k, v in self._last_design.items()}
            ff["controller"]["kind"] = "icsmc_ff"
            ff["feedforward"] = {"model": self.plant, "smooth_s": float(self.ff_smooth)}
            path = write_controller_toml(path.with_name(path.stem + "_ff.toml"), ff,
                                         overwrite=True)
        exp = Experiment(name="auto_step_current", plant=self.plant, controller=str(path),
                         duration=0.5, rate_hz=self.rate_hz,
                         reference=Reference("step", STEP_AMPLITUDE_M, 0.1),
                         disturbance={"kind": "none"}, command_delay=self.delay)
        peak = float(np.max(np.abs(simulate(exp).log["Qdot"])))
        if self.ff_smooth is not None:
            path.unlink(missing_ok=True)
        lim = STEP_CURRENT_FRAC * self.chain.bench.front_end.current_a
        if not peak <= lim:
            what = "feedforward's smoothed" if self.ff_smooth is not None else "hard"
            return (f"the nominal {what} 10 um step peaks the current at {peak * 1e6:.3g} uA "
                    f"(limit {lim * 1e6:.3g} uA = {STEP_CURRENT_FRAC:g} x the front end's)",)
        return ()

    def _step_ok(self, path: Path) -> bool:
        """The nominal 10 um step of :mod:`piezoctl.analysis.design.check` passes (the same
        :func:`piezoctl.analysis.robust.analyse` run and verdict the check applies)."""
        from piezoctl_core.experiment import Experiment, Reference

        from piezoctl.analysis.robust import analyse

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
                design_kw: Mapping[str, Any] | None = None, delay: int = 0,
                chain: ChainSpec | None = None, popsize_override: int | None = None,
                ff_smooth: float | None = None, sections: Any = None) -> AutoResult:
    """Search the poles, lambda and delta (see the module docstring).

    Parameters
    ----------
    plant : str
        Plant preset or file.
    rate_hz : float
        Control rate [Hz] of the check.
    box : float or mapping
        Uncertainty box (:func:`piezoctl.analysis.robust.box_corners`).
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
        Extra arguments of :func:`piezoctl.analysis.design.design_icsmc` (uncertainty, F_m_max...).
    delay : int
        Whole periods of command delay in the loop (corners, reference run and step).
    chain : ChainSpec, optional
        Design for this bench and observer: the corners are the loop with the observer
        and the amplifier (:func:`piezoctl.analysis.design.noise.loop_matrices`), the search space
        has a damped pole pair (:data:`BENCH_BOUNDS`), and a candidate whose noise gains
        break the limits is infeasible.
    popsize_override : int, optional
        Population size per parameter of the differential evolution (default 5).
    ff_smooth : float, optional
        ``design --feedforward``'s ``--ff-smooth`` [s]: on a bench the step-current limit
        judges the feedforward law along its smoothed step (what the chain check runs);
        None: the feedback along the hard step.
    sections : sequence of Section, optional
        The filter stage the design will have (``design --notch-from``): in the loop with
        every mode on a plant with higher modes (ignored on a one-mode plant, as the check).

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
                        delay, chain, ff_smooth, sections)
        to_poles, bounds = (_poles, MODAL_BOUNDS if ev.modal_models else BOUNDS) \
            if chain is None else (_bench_poles, BENCH_BOUNDS)
        n_lam = len(bounds) - 2

        def score(x: np.ndarray) -> float:
            c = ev.evaluate(to_poles(x), 10 ** x[n_lam], 10 ** x[n_lam + 1])
            res.candidates.append(c)
            pen = 0.0
            if c.worst_rho > 1 - eps:
                pen += 10 + min(c.worst_rho - (1 - eps), 10.0) / eps
            if c.modal_rho >= 1.0:  # a higher mode spills over
                pen += 10 + min(c.modal_rho - (1 - eps), 10.0) / eps
            if not math.isfinite(c.peak_u_V):
                pen += 100
            else:
                pen += 10 * max(0.0, c.peak_u_V / res.u_max_V - 1) + (10 if c.saturated else 0)
                pen += 5 if c.step_ok is False else 0
            if c.noise is not None and c.noise_refusals:
                g, lim = c.noise, chain.u_noise_max if chain else 0.05
                pen += 10 + (math.log10(max(g.u_rms_V / lim, 1.0)) if math.isfinite(
                    g.u_rms_V) else 10.0)
                if chain and chain.tip_ratio_max and math.isfinite(g.tip_ratio):
                    pen += max(0.0, g.tip_ratio - chain.tip_ratio_max)
            if chain is not None:  # on a bench: the stiffest loop at the reference frequency
                rej = c.rejection_m_per_V
                return (math.log10(rej) if math.isfinite(rej) and rej > 0 else 3.0) + pen
            return -math.log10(c.bandwidth_rad_s) + pen

        if popsize_override:
            popsize = popsize_override
        differential_evolution(score, bounds, seed=seed, maxiter=maxiter, popsize=popsize,
                               polish=False, tol=0, init="sobol", updating="immediate")
        ok = [c for c in res.candidates if res.feasible(c)]
        if ok:
            best = (max(ok, key=lambda c: (c.bandwidth_rad_s, c.margin())) if chain is None
                    else min(ok, key=lambda c: (c.rejection_m_per_V, -c.margin())))
            # the chosen one with every corner evaluated (the search stops at the first
            # unstable corner)
            res.best = ev.evaluate(best.poles, best.lam, best.delta, full=True)
    return res

