"""Robustness through the chain: every corner of the uncertainty box with the observer and
the bench's devices in the loop (issue 20, point 3: one check that ``design``, ``robust``,
``sim`` and ``run`` share).

For every corner of the ±rel box (:func:`piezoctl.analysis.robust.box_corners`) of a plant:

* **linearized**: the discrete closed loop with the observer and the amplifier, at the
  origin and at the rest states of ±the reference (:func:`chain_matrix`): state
  ``[x_k, z_{k-1}, xm_k, v_{k-1}, u_{k-1} .. u_{k-d}]`` (plant, the controller's
  integral, the observer's prior, the amplifier's output, the commands in flight). The
  controller's Jacobian is the C controller's own (:func:`piezoctl.analysis.robust.controller_jacobian`),
  the observer's the C observer's (:func:`observer_jacobian`, central differences of one
  correct + predict), the amplifier its first-order bandwidth and gain (the slew rate is
  not linear: the nonlinear runs judge it). Stable iff the spectral radius is < 1.
* **nonlinear**: the step experiment (the CLI's: the paper's 10 um step, no disturbance)
  in C (:func:`piezoctl.engines.batch.run_batch` with ``devices``): the observer reads the
  bench's sensors (seeded noise, gain error, drift, quantisation: the same readings as
  ``piezoctl run --transport inproc --bench B`` in lockstep, to the bit) and the plant gets
  the amplifier's output (bandwidth, slew rate, rails). A feedforward law (``icsmc_ff``)
  follows the run's reference as ``sim`` and ``run`` give it: the step smoothed over its
  ``[feedforward] smooth_s``, with the derivatives and the nominal inverse
  (:meth:`piezoctl.laws.icsmc_ff.IcsmcFf.set_reference`).

Each corner gets one verdict (:data:`piezoctl.logs.verdict.PRECEDENCE`): unstable (a pole
outside the unit circle), noisy (:func:`piezoctl.logs.verdict.noise_verdict`: u noise above
:data:`~piezoctl.logs.verdict.U_NOISE_LIMIT_V`), out of range
(:func:`piezoctl.logs.verdict.range_verdict`: the command slews beyond the amplifier, or the
tip, charge or current read beyond ``front_end``'s ranges), saturated, not settled, ok.

Entry point: :func:`check_chain` (``piezoctl robust CTRL --bench B --observer O``; the
design tool calls it so that it writes only what this passes).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from threadpoolctl import threadpool_limits

from piezoctl.analysis.chain_linear import _operating_points, chain_matrix, observer_jacobian
from piezoctl.logs.verdict import (
    NOISY,
    NOT_SETTLED,
    OK,
    OUT_OF_RANGE,
    PRECEDENCE,
    SATURATED,
    UNSTABLE,
    FrontEnd,
    Verdict,
    corner_verdict,
    noise_verdict,
    range_verdict,
    u_noise_rms,
    with_flags,
    worst,
)

__all__ = ["ChainCorner", "ChainResult", "chain_matrix", "check_chain", "design_check",
           "observer_jacobian", "step_experiment"]

#: Reference step of the nonlinear runs [m] (the paper's) and its onset [s].
STEP_M, STEP_T0_S = 1e-5, 0.1


@dataclass(frozen=True)
class ChainCorner:
    """One corner through the chain: the factors, the figures and the verdict.

    Attributes
    ----------
    index : int
    factors : dict
        Per parameter the factor 1 ± rel.
    spectral_radius : float
        Of the linearized chain, the largest over the operating points.
    worst_level_m : float
        The reference level of that operating point (0: origin).
    final_error_m : float
        Max |r - y| (true tip) over the last 10 % of the run.
    peak_abs_u_V, time_at_limit_end_s : float
        Peak command, time at the limit over the last 10 %.
    u_noise_V : float
        :func:`piezoctl.logs.verdict.u_noise_rms` of the command [V rms], off the rails (the
        samples before it first reaches the limit).
    du_p99_V : float
        99th percentile of |u_k - u_{k-1}| [V per sample].
    peak_tip_m, peak_charge_C, peak_current_A : float
        Largest readings of the measured channels.
    verdict : Verdict
    """

    index: int
    factors: dict[str, float]
    spectral_radius: float
    worst_level_m: float
    final_error_m: float
    peak_abs_u_V: float
    time_at_limit_end_s: float
    u_noise_V: float
    du_p99_V: float
    peak_tip_m: float
    peak_charge_C: float
    peak_current_A: float
    verdict: Verdict

    def label(self) -> str:
        """The corner as ``m+ g- ...``."""
        return " ".join(f"{p}{'+' if f > 1 else '-'}" for p, f in self.factors.items()
                        if f != 1.0) or "nominal"

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready: the fields, ``verdict`` and ``reason``."""
        d = asdict(self)
        d["verdict"], d["reason"] = self.verdict.kind, self.verdict.reason
        return d


@dataclass
class ChainResult:
    """Every corner of the box through the chain, and how it was run."""

    controller: str
    plant: str
    bench: str
    observer: str
    rel: float
    rate_hz: float
    delay: int
    duration_s: float
    front_end: FrontEnd
    seed: int
    corners: list[ChainCorner] = field(default_factory=list)
    wall_time_s: float = math.nan

    def counts(self) -> dict[str, int]:
        """Corners per verdict kind (every kind of :data:`PRECEDENCE` but degraded)."""
        out = {k: 0 for k in PRECEDENCE[::-1] if k != "degraded"}
        for c in self.corners:
            out[c.verdict.kind] = out.get(c.verdict.kind, 0) + 1
        return out

    def worst(self) -> str:
        """The worst verdict present (:func:`piezoctl.logs.verdict.worst`)."""
        return worst([c.verdict for c in self.corners])

    @property
    def passed(self) -> bool:
        """Every corner ok."""
        return all(c.verdict.kind == OK for c in self.corners)

    def summary(self) -> str:
        """``256 corners: 250 ok, 0 unstable, 0 noisy, 6 out of range, 0 saturated, ...``."""
        n = self.counts()
        order = (OK, UNSTABLE, NOISY, OUT_OF_RANGE, SATURATED, NOT_SETTLED)
        return f"{len(self.corners)} corners: " + ", ".join(f"{n.get(k, 0)} {k}" for k in order)

    def figures(self) -> dict[str, float]:
        """The worst figure of each kind over the corners."""
        cs = self.corners

        def top(name: str) -> float:
            return float(max((getattr(c, name) for c in cs), default=math.nan))

        return {"spectral_radius": top("spectral_radius"), "u_noise_V": top("u_noise_V"),
                "du_p99_V": top("du_p99_V"), "peak_abs_u_V": top("peak_abs_u_V"),
                "final_error_m": top("final_error_m"), "peak_tip_m": top("peak_tip_m"),
                "peak_charge_C": top("peak_charge_C"), "peak_current_A": top("peak_current_A")}

    def refusals(self) -> list[str]:
        """One line per verdict kind other than ok present, worst first: how many corners,
        the first of them and its reason (empty: every corner ok). What ``design`` prints
        when it refuses a candidate."""
        out = []
        for kind in PRECEDENCE:
            bad = [c for c in self.corners if c.verdict.kind == kind and kind != OK]
            if bad:
                c = bad[0]
                out.append(f"{len(bad)} of {len(self.corners)} corners {kind} through the chain "
                           f"(bench {self.bench}, observer {self.observer}), e.g. #{c.index} "
                           f"{c.label()}: {c.verdict.reason}")
        return out

    def table(self) -> str:
        """A text table of the corners, their figures and verdicts."""
        fe = self.front_end
        lines = [f"robustness of {self.controller} on plant {self.plant} through the chain: "
                 f"bench {self.bench}, observer {self.observer}, ±{self.rel:.0%} box, "
                 f"{self.rate_hz:g} Hz, {self.delay}-period command delay, {self.front_end.name}"
                 f" front end (±{fe.tip_m * 1e6:.4g} um, ±{fe.charge_c * 1e6:.4g} uC, "
                 f"±{fe.current_a * 1e6:.4g} uA), seed {self.seed}: {self.summary()}",
                 f"{'#':>3s}  {'corner':40s} {'rho':>9s} {'final err':>10s} {'peak|u|':>8s} "
                 f"{'u noise':>9s} {'|du|p99':>8s} {'peak I':>9s} verdict"]
        for c in self.corners:
            lines.append(f"{c.index:3d}  {c.label():40s} {c.spectral_radius:9.6f} "
                         f"{c.final_error_m * 1e9:8.2f}nm {c.peak_abs_u_V:8.2f} "
                         f"{c.u_noise_V * 1e3:7.2f}mV {c.du_p99_V:8.3f} "
                         f"{c.peak_current_A * 1e6:7.2f}uA {c.verdict.kind}")
        return "\n".join(lines)

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready: the set-up, the summary, the worst figures and every corner."""
        return {"controller": self.controller, "plant": self.plant, "bench": self.bench,
                "observer": self.observer, "rel": self.rel, "rate_hz": self.rate_hz,
                "command_delay": self.delay, "duration_s": self.duration_s,
                "front_end": asdict(self.front_end), "seed": self.seed,
                "summary": self.summary(), "verdict": self.worst(), "counts": self.counts(),
                "worst_figures": self.figures(), "wall_time_s": self.wall_time_s,
                "corners": [c.as_dict() for c in self.corners]}


def step_experiment(plant: str, rate_hz: float = 1e4, duration_s: float = 1.0,
                    delay: int = 0, observer: str = "paper_kalman") -> Any:
    """The nonlinear run of every corner: the paper's 10 um step at 0.1 s, no disturbance
    (``paper_step_disturbance`` with the disturbance off, as ``piezoctl robust``).

    Parameters
    ----------
    plant : str
        Plant preset (or file) of the run.
    rate_hz : float, optional
        Control rate [Hz].
    duration_s : float, optional
        Run length [s].
    delay : int, optional
        Whole periods of command delay (``[emulator] command_delay``).
    observer : str, optional
        Observer preset of the run.
    """
    from piezoctl_core.experiment import Experiment

    return Experiment.load("paper_step_disturbance", {
        "experiment.name": "robust_chain_step", "experiment.duration": duration_s,
        "experiment.rate_hz": rate_hz, "experiment.plant": plant,
        "experiment.observer": observer, "disturbance": {"kind": "none"},
        "reference": {"kind": "step", "amplitude": STEP_M, "t0": STEP_T0_S},
        "emulator.command_delay": int(delay)})


@dataclass(frozen=True)
class _Job:
    """What a worker needs to run corners (plain data: it is pickled to the workers)."""

    controller: str
    plant: str
    observer: str
    devices: Any
    rel: Any
    rate_hz: float
    delay: int
    duration_s: float
    settle_tol: float
    front_end: FrontEnd
    u_noise_limit: float


def _run_corners(job: _Job, indices: Sequence[int]) -> list[ChainCorner]:
    """The corners ``indices`` of the box (in a worker, or in this process)."""
    with threadpool_limits(limits=1):  # small matrices: BLAS threads only cost
        return _run_corners_1(job, indices)


def _run_corners_1(job: _Job, indices: Sequence[int]) -> list[ChainCorner]:
    from piezoctl_core.plant_model import modal_linear_model, residual_design_params
    from piezoctl_emulator.presets import load_plant

    from piezoctl.analysis.robust import box_corners, corner_plant
    from piezoctl.engines.batch import disturbance_series, reference_series, run_batch
    from piezoctl.laws.controller import load_controller
    from piezoctl.observer import load_observer

    Ts = 1.0 / job.rate_hz
    dev = job.devices
    nominal, hyst = load_plant(job.plant)
    exp = step_experiment(job.plant, job.rate_hz, job.duration_s, job.delay, job.observer)
    n = exp.n_steps
    r = reference_series(exp.reference, n, Ts)
    f_m = disturbance_series(_no_disturbance(), n, Ts)

    def ctrl_factory() -> Any:
        return load_controller(job.controller, Ts)

    def obs_factory() -> Any:
        o = load_observer(job.observer, Ts)
        o.reset()
        return o

    Cm = np.zeros((3, 4))
    Cm[0, 0], Cm[1, 2], Cm[2, 3] = nominal.phi_l, 1.0 + dev.charge_gain_error, 1.0
    modal = bool(nominal.modes)
    sections = None
    if modal:
        # the beam with every mode (issue 22.3): the law without its filter stage, the
        # stage as states of the chain, the rest states of the beam's static gains
        sections = ctrl_factory().u_filter

        def law_factory() -> Any:
            c = ctrl_factory()
            c.set_u_filter(None)
            return c

        ops = _operating_points(law_factory, obs_factory, residual_design_params(nominal),
                                Cm, (STEP_M, -STEP_M))
    else:
        ops = _operating_points(ctrl_factory, obs_factory, nominal, Cm, (STEP_M, -STEP_M))
    bw = dev.amp_bandwidth_hz
    amp_a = 0.0 if math.isinf(bw) else math.exp(-2.0 * math.pi * bw * Ts)
    ctrl, obs = ctrl_factory(), obs_factory()
    u_limit = float(ctrl.params.u_limit)
    # icsmc_ff: r_f and its derivatives 1..4 along the smoothed step ([feedforward]
    # smooth_s), the table sim and run give it (piezoctl.laws.ffref.feedforward_series)
    bind_ref = hasattr(ctrl, "set_reference")
    corners = box_corners(job.rel)
    out = []
    for idx in indices:
        factors = corners[idx]
        if modal:
            params = corner_plant(nominal, factors)
            A, B, _, Cb = modal_linear_model(
                params, hyst.slope_at_origin() if hyst is not None else 0.0)
            Cm_c = np.vstack([Cb[0], Cb[1] * (1.0 + dev.charge_gain_error),
                              np.eye(A.shape[0])[-1]])
        else:
            params = replace(nominal, **{p: getattr(nominal, p) * f
                                         for p, f in factors.items()})
            A, B, _ = params.linear_model(hyst.slope_at_origin() if hyst is not None else 0.0)
            Cm_c = Cm.copy()
            Cm_c[0, 0] = params.phi_l
        rho, r_worst = max((float(np.max(np.abs(np.linalg.eigvals(chain_matrix(
            A, B, Ts, params.phi_l, Cm_c, Jx, Jz, oj, amp_a, dev.amp_gain, job.delay,
            sections))))), lv) for lv, Jx, Jz, oj in ops)
        ctrl.reset()
        if bind_ref:  # a feedforward law follows the run's reference as sim and run feed it
            ctrl.set_reference(exp.reference)
        obs.reset()
        run = run_batch(ctrl, obs, params, hyst.copy() if hyst else None, Ts=Ts, n=n,
                        substeps=exp.substeps, x0=exp.x0, r=r, f_m=f_m, timing=False,
                        command_delay=job.delay, devices=dev)
        log = run.log()
        u, y = log["u"], log["y"]
        tail = slice(n - max(1, int(math.ceil(0.1 * n))), n)
        finite = bool(np.all(np.isfinite(u)) and np.all(np.isfinite(y)))
        final = float(np.max(np.abs((r - y)[tail]))) if finite else math.inf
        at_lim = float(np.count_nonzero(np.abs(u[tail]) >= u_limit * (1 - 1e-6)) * Ts)
        settled = finite and final < job.settle_tol * STEP_M and at_lim == 0.0
        slow = float(-np.log(rho) / Ts) if 0 < rho < 1 else 0.0
        law = corner_verdict(rho < 1.0, rho, slow, settled, at_lim, job.duration_s)
        meas = run.meas
        chans = {"tip": meas[:, 0], "charge": meas[:, 1], "current": meas[:, 2]}
        flags = (noise_verdict(u, Ts, 0.0, job.u_noise_limit, u_limit),
                 range_verdict(u, Ts, dev.amp_slew_v_per_s, chans, job.front_end))
        du = np.abs(np.diff(u))
        out.append(ChainCorner(
            idx, factors, rho, r_worst, final, float(np.max(np.abs(u))), at_lim,
            u_noise_rms(u, Ts, 0.0, u_limit), float(np.percentile(du, 99)) if du.size else 0.0,
            float(np.max(np.abs(meas[:, 0]))), float(np.max(np.abs(meas[:, 1]))),
            float(np.max(np.abs(meas[:, 2]))), with_flags(law, *flags)))
    return out


def _no_disturbance() -> Any:
    from piezoctl_emulator.disturbance import NoDisturbance

    return NoDisturbance()


def check_chain(controller: str | Path, plant: str, *, bench: str | Any = "realistic",
                observer: str = "paper_kalman", rel: Any = 0.10, rate_hz: float = 1e4,
                delay: int = 0, duration_s: float = 1.0, seed: int | None = None,
                front_end: FrontEnd | None = None, settle_tol: float = 0.02,
                u_noise_limit: float | None = None, workers: int | None = None,
                progress: Callable[[int, int], None] | None = None) -> ChainResult:
    """Every corner of the ±``rel`` box of ``plant`` through ``observer`` and ``bench``.

    Parameters
    ----------
    controller : str or Path
        Controller preset name or TOML file.
    plant : str
        Plant preset (or file) whose box is checked.
    bench : str or DeviceConfig, optional
        ``"ideal"``, ``"realistic"`` (default), a ``[bench]`` FILE.toml (as ``--bench`` of
        ``run`` and the emulator), or a :class:`~piezoctl_emulator.devices.DeviceConfig`.
    observer : str, optional
        Observer preset or file (default ``paper_kalman``).
    rel : float or mapping, optional
        The box (:func:`piezoctl.analysis.robust.box_corners`), default ±10 % on all 8 parameters.
    rate_hz : float, optional
        Control rate [Hz].
    delay : int, optional
        Whole periods of command delay (0 in lockstep, 1 for a host in real time).
    duration_s : float, optional
        Length of each corner's step run [s] (the step is at 0.1 s).
    seed : int, optional
        The devices' noise seed (the same noise in every corner); None: the bench's own.
    front_end : FrontEnd, optional
        The ranges the readings must stay in; default :meth:`FrontEnd.target` (the target
        board's ADC ranges, the narrowest the project runs on).
    settle_tol : float, optional
        Max |error| over the last 10 % of a run, as a fraction of the step.
    u_noise_limit : float, optional
        [V rms]; default :data:`piezoctl.logs.verdict.U_NOISE_LIMIT_V`.
    workers : int, optional
        Processes (fork) the corners are spread over; None: 1 (256 corners of 2 s runs take
        4 s in one process here; two workers were slower on the shared 2-core machine).
    progress : callable, optional
        ``progress(done, total)`` after each batch of corners.

    Returns
    -------
    ChainResult
        Per corner the figures and the verdict; ``passed`` when every corner is ok.

    Raises
    ------
    ValueError
        An unknown bench, observer, controller or plant (the message names it).
    """
    from piezoctl_emulator.devices import DeviceConfig
    from piezoctl_emulator.options import device_config

    from piezoctl.analysis.robust import box_corners
    from piezoctl.logs.verdict import U_NOISE_LIMIT_V

    t0 = time.monotonic()
    if isinstance(bench, DeviceConfig):
        dev, bench_name = bench, "custom"
        if seed is not None:
            dev = replace(dev, seed=int(seed))
    else:
        dev, bench_name = device_config(str(bench), seed), str(bench)
    fe = front_end if front_end is not None else FrontEnd.target()
    job = _Job(str(controller), str(plant), str(observer), dev, rel, float(rate_hz),
               int(delay), float(duration_s), float(settle_tol), fe,
               U_NOISE_LIMIT_V if u_noise_limit is None else float(u_noise_limit))
    total = len(box_corners(rel))
    res = ChainResult(str(controller), str(plant), bench_name, str(observer),
                      max(rel.values(), default=0.0) if isinstance(rel, dict) else float(rel),
                      float(rate_hz), int(delay), float(duration_s), fe, int(dev.seed))
    nw = 1 if workers is None else max(1, int(workers))
    nw = min(nw, total)
    if nw <= 1:
        step = max(1, total // 16)
        for k0 in range(0, total, step):
            res.corners += _run_corners(job, range(k0, min(total, k0 + step)))
            if progress:
                progress(len(res.corners), total)
    else:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor, as_completed

        chunks = [list(range(i, total, nw * 4)) for i in range(nw * 4)]
        chunks = [c for c in chunks if c]
        done: list[ChainCorner] = []
        with ProcessPoolExecutor(nw, mp_context=mp.get_context("fork")) as pool:
            futs = [pool.submit(_run_corners, job, c) for c in chunks]
            for f in as_completed(futs):
                done += f.result()
                if progress:
                    progress(len(done), total)
        res.corners = sorted(done, key=lambda c: c.index)
    res.wall_time_s = time.monotonic() - t0
    return res


def design_check(controller: str | Path, plant: str, *, rate_hz: float, box: Any,
                 bench: Any = "realistic", observer: str | None = None, delay: int = 0,
                 **kwargs: Any) -> ChainResult:
    """The check ``piezoctl design`` makes before it writes a file: :func:`check_chain`
    on the same box, rate, bench, observer and delay (``robust CTRL --bench B --observer O
    --rel ... --delay N`` makes the same); the design is written only when the result's
    :meth:`ChainResult.refusals` is empty.

    Parameters
    ----------
    controller : str or Path
        The candidate controller file.
    plant : str
        The plant it is designed for.
    rate_hz : float
    box : float or mapping
        As ``rel`` of :func:`check_chain`.
    bench : str or DeviceConfig, optional
    observer : str, optional
        None: ``paper_kalman``.
    delay : int, optional
    **kwargs
        Passed on to :func:`check_chain` (``duration_s``, ``front_end``, ``seed``, ...).

    Returns
    -------
    ChainResult
    """
    return check_chain(controller, plant, bench=bench, observer=observer or "paper_kalman",
                       rel=box, rate_hz=rate_hz, delay=delay, **kwargs)
