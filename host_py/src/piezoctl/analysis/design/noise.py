"""Noise gains of the observer-based loop on a bench: what the sensors' noise does to the
command, its per-sample change and the tip (issue 20 point 2).

The loop is linearized at the origin and sampled at ``Ts`` exactly as the bench runs it
(lockstep host loop, :func:`piezoctl.engines.runner.run_experiment`)::

    y_k    = Cm x_k + n_k                      tip, charge (gain error), current; n white
    x+_k   = x-_k + L (y_k - C x-_k)           the observer's correction (ObserverDesign.L)
    u_k    = Jx x+_k + Jz z_{k-1}              the C controller's Jacobian at the origin
    z_k    = z_{k-1} - Ts phi_l x+_k[0]
    w_k    = u_{k-d}                           the command delay d (0 lockstep, 1 real time)
    v_k    = a v_{k-1} + (1 - a) g w_k         the amplifier: first order, gain g
    x_k+1  = Ad x_k + Bd v_k                   the plant, ZOH (hysteresis slope folded in)
    x-_k+1 = Ao x+_k + Bo (u_k - h x+_k[2])    the observer's prediction, fhat slope h

The slew limit and the rails are left out (the loop is linear); the figures say whether
noise alone would reach them. Sensor noise per channel is white with the rms of the bench
(``DeviceConfig``) plus the quantisation ``resolution^2 / 12``. The steady covariance is the
discrete Lyapunov equation (:func:`scipy.linalg.solve_discrete_lyapunov`) of the loop,
solved in scaled coordinates; every output is ``Co xi_k + Do n_k``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.linalg as sla

from piezoctl.analysis.discrete import zoh as _zoh

#: Sensor channels, in the observer's order.
CHANNELS = ("tip", "charge", "current")
#: p99 of |X| for a zero-mean Gaussian X, in units of its rms.
P99_GAUSS = 2.5758293035489


@dataclass(frozen=True)
class FrontEnd:
    """The ± full scales of the measurement front end [SI] (the target board's:
    ``controller_c/firmware/board/frontend.h``, ``FrontEndConfig`` of the emulator)."""

    tip_m: float = 25.6e-6
    charge_c: float = 10.24e-6
    current_a: float = 102.4e-6

    @classmethod
    def target(cls) -> FrontEnd:
        """The target board's ranges (``piezoctl_emulator.frontend_bridge.FrontEndConfig``)."""
        from piezoctl_emulator.frontend_bridge import FrontEndConfig

        fe = FrontEndConfig()
        return cls(fe.tip_fs, fe.charge_fs, fe.current_fs)

    def as_dict(self) -> dict[str, float]:
        """``{"tip": m, "charge": C, "current": A}``."""
        return {"tip": self.tip_m, "charge": self.charge_c, "current": self.current_a}


@dataclass(frozen=True)
class DesignBench:
    """What the design knows of the bench: devices, front end, command delay.

    Attributes
    ----------
    devices : DeviceConfig
        The emulator's device parameters (``--bench ideal|realistic|FILE.toml``).
    front_end : FrontEnd
        Ranges of tip, charge and current.
    delay : int
        Whole periods between sampling and the command taking effect.
    label : str
        How it was given (``realistic``, a file name).
    """

    devices: Any
    front_end: FrontEnd = field(default_factory=FrontEnd.target)
    delay: int = 0
    label: str = "ideal"

    def slew_per_sample(self, Ts: float) -> float:
        """``amp_slew_v_per_s * Ts`` [V] (inf without a slew limit)."""
        return float(self.devices.amp_slew_v_per_s) * Ts

    def sensor_rms(self) -> dict[str, float]:
        """Per channel: ``sqrt(noise^2 + resolution^2 / 12)`` [SI]."""
        d = self.devices
        pairs = {"tip": (d.sensor_noise_m, d.sensor_resolution_m),
                 "charge": (d.charge_noise_c, d.charge_resolution_c),
                 "current": (d.current_noise_a, d.current_resolution_a)}
        return {k: math.sqrt(n * n + r * r / 12.0) for k, (n, r) in pairs.items()}

    @property
    def ideal(self) -> bool:
        """No noise, no amplifier dynamics: the noise gains are all zero."""
        return all(v == 0 for v in self.sensor_rms().values())


def load_bench(spec: str | None, loop: str = "lockstep", delay: int | None = None,
               rate_hz: float = 1e4) -> DesignBench:
    """The bench of ``design --bench`` / ``--loop``.

    Parameters
    ----------
    spec : str or None
        ``ideal`` (None), ``realistic`` or a ``[bench]`` TOML file, as the emulator and
        ``piezoctl run --bench`` take it (:func:`piezoctl_emulator.options.device_config`).
    loop : {"lockstep", "realtime", "target"}
        The command delay: 0 in lockstep, 1 period for a host in real time, the target's
        DAC timing (written a few us after the sample, within the period: 0) on the target.
    delay : int, optional
        An explicit ``--delay`` (overrides the loop's).
    rate_hz : float
        Control rate (for the target's DAC timing).

    Raises
    ------
    ValueError
        Unknown bench or loop; the message names the option.
    """
    from piezoctl_emulator.options import device_config

    devices = device_config(spec)
    if loop not in LOOP_DELAY:
        raise ValueError(f"--loop: must be one of {', '.join(LOOP_DELAY)}, got {loop!r}")
    d = LOOP_DELAY[loop] if delay is None else int(delay)
    return DesignBench(devices, FrontEnd.target(), d, spec or "ideal")


#: Whole periods of command delay per ``--loop``: the target's servo ISR writes the DAC a
#: few microseconds after the conversion (docs/firmware.md), well within the period.
LOOP_DELAY = {"lockstep": 0, "realtime": 1, "target": 0}


@dataclass(frozen=True)
class NoiseGains:
    """Steady rms figures of the linearized loop driven by the sensors' noise alone.

    ``per_channel[name]`` holds the same figures for one channel's noise alone; the
    totals add them in quadrature (the channels are independent).
    """

    u_rms_V: float
    du_rms_V: float
    tip_rms_m: float
    tip_meas_rms_m: float
    charge_rms_c: float
    current_rms_a: float
    spectral_radius: float
    per_channel: dict[str, dict[str, float]]
    sensor_rms: dict[str, float]

    @property
    def du_p99_V(self) -> float:
        """p99 of |u_k - u_{k-1}| for Gaussian noise [V]."""
        return P99_GAUSS * self.du_rms_V

    @property
    def tip_ratio(self) -> float:
        """Measured tip rms over the tip sensor's rms (1: the loop adds nothing)."""
        s = self.sensor_rms.get("tip", 0.0)
        return self.tip_meas_rms_m / s if s > 0 else math.nan

    def as_dict(self) -> dict[str, Any]:
        """Plain numbers (for ``[checked] noise`` and JSON)."""
        return {"u_rms_V": self.u_rms_V, "du_rms_V": self.du_rms_V,
                "du_p99_V": self.du_p99_V, "tip_rms_m": self.tip_rms_m,
                "tip_meas_rms_m": self.tip_meas_rms_m, "tip_ratio": self.tip_ratio,
                "charge_rms_c": self.charge_rms_c, "current_rms_a": self.current_rms_a,
                "spectral_radius": self.spectral_radius,
                "u_rms_per_channel_V": {k: v["u_rms_V"] for k, v in self.per_channel.items()}}


def loop_matrices(A: np.ndarray, B: np.ndarray, phi_l: float, Ts: float, Jx: np.ndarray,
                  Jz: float, obs: Any, obs_slope: float, devices: Any, delay: int = 0,
                  Cp: np.ndarray | None = None, sections: Any = None
                  ) -> tuple[np.ndarray, np.ndarray, dict[str, tuple[np.ndarray, np.ndarray]]]:
    """The sampled observer-based loop ``xi_{k+1} = F xi_k + G n_k`` and its outputs.

    State ``xi = [x (4), v_{k-1}, x-_k (4), z_{k-1}, u_{k-1}, ..., u_{k-d}, u_{k-1}]``
    (the last entry, the previous command, gives the per-sample change). ``A, B`` are the
    plant's continuous linear model (hysteresis slope folded in), ``obs`` an
    :class:`~piezoctl.observer.ObserverDesign`, ``obs_slope`` the slope of its fhat [V/C].

    Parameters
    ----------
    A, B : numpy.ndarray
        The plant's continuous linear model (4x4, 4), hysteresis slope folded in.
    phi_l : float
        Tip displacement per modal coordinate [m/m].
    Ts : float
        Control period [s].
    Jx : numpy.ndarray
        The controller's d u / d x, shape (4,).
    Jz : float
        The controller's d u / d z_prev (integral state).
    obs : ObserverDesign
        The observer.
    obs_slope : float
        Slope of the observer's fhat [V/C].
    devices : DeviceConfig
        The bench's devices (amplifier bandwidth, sensor noise).
    delay : int, optional
        Whole periods of command delay.
    Cp : numpy.ndarray, optional
        A plant of any order (a beam with higher modes,
        :func:`piezoctl_core.plant_model.modal_linear_model`; ``A, B`` its): 3 x n, the rows
        of the true tip, charge and current from its state (then ``x`` has n entries; None:
        the 4-state plant, the tip ``phi_l q``).
    sections : sequence of Section, optional
        The law's filter stage on the command (:mod:`piezoctl.laws.filters`): its states
        follow ``z_{k-1}``; the plant, the observer and ``u`` get the filtered command.

    Returns
    -------
    F, G : numpy.ndarray
    outputs : dict
        ``name -> (Co, Do)`` for ``u``, ``du``, ``tip`` (true), ``tip_meas``, ``charge``,
        ``current`` (true).
    """
    d = int(delay)
    Ad, Bd = _zoh(A, B, Ts)
    Bd = Bd[:, 0]
    bw, slew = float(devices.amp_bandwidth_hz), float(devices.amp_slew_v_per_s)
    del slew  # the slew limit is not linear: it is compared with the figures
    a = 0.0 if math.isinf(bw) else math.exp(-2 * math.pi * bw * Ts)
    g = float(devices.amp_gain)
    npl = A.shape[0]
    if Cp is None:
        Cm = np.zeros((3, 4))
        Cm[0, 0] = phi_l
        Cm[1, 2] = 1.0 + float(devices.charge_gain_error)
        Cm[2, 3] = 1.0
    else:
        Cm = np.array(Cp, dtype=float)
        Cm[1] *= 1.0 + float(devices.charge_gain_error)
    Lo, Co, Ao, Bo = obs.L, obs.C, obs.Ad, obs.Bd
    # x+ = P xm + Lo Cm x + Lo n
    P = np.eye(4) - Lo @ Co
    from piezoctl.analysis.robust import filter_state_space

    Af, Bf, Cf, Df = filter_state_space(sections or [])
    nf = Af.shape[0]
    n = npl + 1 + 4 + 1 + nf + d + 1
    ix, iv, ixm, iz = slice(0, npl), npl, slice(npl + 1, npl + 5), npl + 5
    iw = slice(npl + 6, npl + 6 + nf)   # the filter stage's states
    i0 = npl + 6 + nf
    iq = list(range(i0, i0 + d))  # u_{k-1} .. u_{k-d}
    iup = i0 + d                  # u_{k-1} for du
    # rows of x+ and u as maps of (xi, n)
    Xp_xi = np.zeros((4, n))
    Xp_xi[:, ix] = Lo @ Cm
    Xp_xi[:, ixm] = P
    Xp_n = Lo
    U_xi = Jx @ Xp_xi
    U_xi[iz] += Jz
    U_n = Jx @ Xp_n
    F = np.zeros((n, n))
    G = np.zeros((n, 3))
    if nf:  # the law's command through the stage: u = Cf w + Df u_law
        F[iw] = np.outer(Bf, U_xi)
        F[iw, iw] += Af
        G[iw] = np.outer(Bf, U_n)
        U_xi, U_n = Df * U_xi, Df * U_n
        U_xi[iw] += Cf
    # the command that acts: u_k (d = 0) or u_{k-d}
    if d == 0:
        W_xi, W_n = U_xi, U_n
    else:
        W_xi = np.zeros(n)
        W_xi[iq[-1]] = 1.0
        W_n = np.zeros(3)
    V_xi = (1 - a) * g * W_xi
    V_xi[iv] += a
    V_n = (1 - a) * g * W_n
    F[ix] = np.outer(Bd, V_xi)
    F[ix, ix] += Ad
    G[ix] = np.outer(Bd, V_n)
    F[iv], G[iv] = V_xi, V_n
    hrow = np.zeros(4)
    hrow[2] = obs_slope
    F[ixm] = Ao @ Xp_xi + np.outer(Bo, U_xi - hrow @ Xp_xi)
    G[ixm] = Ao @ Xp_n + np.outer(Bo, U_n - hrow @ Xp_n)
    F[iz] = -Ts * phi_l * Xp_xi[0]
    F[iz, iz] += 1.0
    G[iz] = -Ts * phi_l * Xp_n[0]
    if d:
        F[iq[0]], G[iq[0]] = U_xi, U_n
        for i in range(1, d):
            F[iq[i], iq[i - 1]] = 1.0
    F[iup], G[iup] = U_xi, U_n
    du_xi = U_xi.copy()
    du_xi[iup] -= 1.0
    if Cp is None:
        e = np.zeros((4, n))
        e[:, ix] = np.eye(4)
        tip, charge, current = phi_l * e[0], e[2], e[3]
    else:
        tip, charge, current = (np.zeros(n) for _ in range(3))
        tip[ix], charge[ix], current[ix] = Cp[0], Cp[1], Cp[2]
    outputs = {
        "u": (U_xi, U_n), "du": (du_xi, U_n),
        "tip": (tip, np.zeros(3)),
        "tip_meas": (tip, np.array([1.0, 0.0, 0.0])),
        "charge": (charge, np.zeros(3)), "current": (current, np.zeros(3)),
    }
    return F, G, outputs


def voltage_rejection(A: np.ndarray, B: np.ndarray, phi_l: float, Ts: float,
                      Jx: np.ndarray, Jz: float, obs: Any, obs_slope: float, devices: Any,
                      delay: int, freq_hz: float) -> float:
    """|tip / d| [m/V] at ``freq_hz`` for a voltage ``d`` added to the amplifier's output
    (what the loop leaves of an unmodelled hysteresis, a charge calibration error seen
    through the law's charge terms, a voltage offset): the lower, the stiffer the loop at
    that frequency. inf for an unstable loop.

    Parameters
    ----------
    A, B : numpy.ndarray
        The plant's continuous linear model (4x4, 4), hysteresis slope folded in.
    phi_l : float
        Tip displacement per modal coordinate [m/m].
    Ts : float
        Control period [s].
    Jx : numpy.ndarray
        The controller's d u / d x, shape (4,).
    Jz : float
        The controller's d u / d z_prev (integral state).
    obs : ObserverDesign
        The observer.
    obs_slope : float
        Slope of the observer's fhat [V/C].
    devices : DeviceConfig
        The bench's devices.
    delay : int
        Whole periods of command delay.
    freq_hz : float
        Frequency [Hz] of the voltage disturbance.
    """
    F, _, outs = loop_matrices(A, B, phi_l, Ts, np.asarray(Jx, float), float(Jz), obs,
                               obs_slope, devices, delay)
    if float(np.max(np.abs(np.linalg.eigvals(F)))) >= 1.0:
        return math.inf
    _, Bd = _zoh(A, B, Ts)
    Gd = np.zeros(F.shape[0])
    Gd[:4] = Bd[:, 0]
    z = np.exp(1j * 2 * math.pi * freq_hz * Ts)
    Cr = outs["tip"][0]
    h = Cr @ np.linalg.solve(z * np.eye(F.shape[0]) - F, Gd)
    return float(abs(h))


def _scale_vector(n: int, d: int, obs: Any) -> np.ndarray:
    """Scales of the loop state for a well-conditioned Lyapunov solve."""
    sx = np.asarray(obs.x_scale, float)
    return np.concatenate([sx, [10.0], sx, [1e-6], np.full(d + 1, 10.0)])[:n]


def noise_gains(A: np.ndarray, B: np.ndarray, phi_l: float, Ts: float, Jx: np.ndarray,
                Jz: float, obs: Any, obs_slope: float, bench: DesignBench,
                Cp: np.ndarray | None = None, sections: Any = None) -> NoiseGains:
    """The rms figures of :class:`NoiseGains` for the bench's sensor noise.

    An unstable loop gives infinite figures (and ``spectral_radius >= 1``).

    Parameters
    ----------
    A, B : numpy.ndarray
        The plant's continuous linear model (4x4, 4), hysteresis slope folded in.
    phi_l : float
        Tip displacement per modal coordinate [m/m].
    Ts : float
        Control period [s].
    Jx : numpy.ndarray
        The controller's d u / d x, shape (4,).
    Jz : float
        The controller's d u / d z_prev (integral state).
    obs : ObserverDesign
        The observer.
    obs_slope : float
        Slope of the observer's fhat [V/C].
    bench : DesignBench
        The bench (devices, front end, delay).
    Cp, sections : optional
        A plant with higher modes and the law's filter stage (:func:`loop_matrices`).
    """
    F, G, outs = loop_matrices(A, B, phi_l, Ts, np.asarray(Jx, float), float(Jz), obs,
                               obs_slope, bench.devices, bench.delay, Cp=Cp,
                               sections=sections)
    rho = float(np.max(np.abs(np.linalg.eigvals(F))))
    sig = bench.sensor_rms()
    names = ("u", "du", "tip", "tip_meas", "charge", "current")
    if rho >= 1.0:
        return NoiseGains(math.inf, math.inf, math.inf, math.inf, math.inf, math.inf, rho,
                          {c: {"u_rms_V": math.inf} for c in CHANNELS}, sig)
    if Cp is None and not sections:
        S = _scale_vector(F.shape[0], bench.delay, obs)
    else:  # modal q_i, q_i' as mode 1's, the filter's states in volts
        sx = np.asarray(obs.x_scale, float)
        nm = (A.shape[0] - 2) // 2
        nf = F.shape[0] - A.shape[0] - 7 - bench.delay
        S = np.concatenate([np.tile(sx[:2], nm), sx[2:], [10.0], sx, [1e-6],
                            np.full(nf + bench.delay + 1, 10.0)])
    Si = 1.0 / S
    Fs = (Si[:, None] * F) * S[None, :]
    var = dict.fromkeys(names, 0.0)
    per: dict[str, dict[str, float]] = {}
    for j, ch in enumerate(CHANNELS):
        s = sig[ch]
        gs = Si * G[:, j] * s
        Ps = sla.solve_discrete_lyapunov(Fs, np.outer(gs, gs))
        per[ch] = {}
        for nm in names:
            Cr, Dr = outs[nm]
            cs = Cr * S
            v = float(cs @ Ps @ cs) + (Dr[j] * s) ** 2
            var[nm] += v
            per[ch][f"{nm}_rms"] = math.sqrt(max(v, 0.0))
        per[ch]["u_rms_V"] = per[ch]["u_rms"]
    r = {k: math.sqrt(max(v, 0.0)) for k, v in var.items()}
    return NoiseGains(r["u"], r["du"], r["tip"], r["tip_meas"], r["charge"], r["current"],
                      rho, per, sig)


def obs_fhat_slope(obs: Any) -> float:
    """dfhat/dQ at the origin of the observer's MRC estimate [V/C] (0 without one):
    ``h_p * sum(beta of the finite elements) / area``."""
    mrc = getattr(obs, "mrc", None)
    if mrc is None:
        return 0.0
    return float(mrc.h_p * sum(b for b, e in zip(mrc.beta, mrc.e_rc, strict=True)
                               if math.isfinite(e)) / mrc.area)


def controller_noise_gains(ctrl_factory: Callable[[], Any], plant: str, Ts: float,
                           observer: str | Any, bench: DesignBench,
                           factors: Mapping[str, float] | None = None) -> NoiseGains:
    """:func:`noise_gains` for a controller (factory of the C controller), a plant preset
    or file (optionally a corner: ``factors`` per parameter), an observer preset (or an
    :class:`~piezoctl.observer.ObserverDesign`) and a bench.

    Parameters
    ----------
    ctrl_factory : callable
        ``ctrl_factory() -> controller``, a fresh C controller per evaluation.
    plant : str
        Plant preset or file.
    Ts : float
        Control period [s].
    observer : str or ObserverDesign
        Observer preset, or a design.
    bench : DesignBench
        The bench (devices, front end, delay).
    factors : mapping of str to float, optional
        A corner: factor of each nominal coefficient (``{"k": 1.1}``).
    """
    from dataclasses import replace

    from piezoctl_emulator.presets import load_plant

    from piezoctl.analysis.robust import controller_jacobian
    from piezoctl.observer import load_observer_design

    nominal, hyst = load_plant(plant)
    obs = load_observer_design(observer, Ts) if isinstance(observer, str) else observer
    slope = hyst.slope_at_origin() if hyst is not None else 0.0
    if nominal.modes:
        # the whole beam (the box on every mode), the law without its filter stage and
        # the stage in the loop, as piezoctl.analysis.robust.analyse
        from piezoctl_core.plant_model import modal_linear_model

        from piezoctl.analysis.robust import corner_plant

        p = corner_plant(nominal, factors or {})
        A, B, _, C = modal_linear_model(p, slope)
        Cp = np.vstack([C, np.eye(A.shape[0])[-1]])
        sections = ctrl_factory().u_filter

        def law() -> Any:
            c = ctrl_factory()
            c.set_u_filter(None)
            return c

        Jx, Jz = controller_jacobian(law)
        return noise_gains(A, B, p.phi_l, Ts, Jx, Jz, obs, obs_fhat_slope(obs), bench,
                           Cp=Cp, sections=sections)
    p = replace(nominal, **{k: getattr(nominal, k) * v for k, v in (factors or {}).items()})
    A, B, _ = p.linear_model(slope)
    Jx, Jz = controller_jacobian(ctrl_factory)
    return noise_gains(A, B, p.phi_l, Ts, Jx, Jz, obs, obs_fhat_slope(obs), bench)


def limits_text(g: NoiseGains, bench: DesignBench, Ts: float, u_noise_max: float
                ) -> list[str]:
    """Why a design's noise alone is not acceptable on the bench (empty: it is).

    Refused: u rms above ``u_noise_max``; 3x the rms of the per-sample change above the
    slew rate's change per period; 3x the rms of the current (or the charge) above the
    front end's range (noise alone would then trip it within seconds).

    Parameters
    ----------
    g : NoiseGains
        The design's noise figures (:func:`noise_gains`).
    bench : DesignBench
        The bench (slew rate, front-end ranges).
    Ts : float
        Control period [s].
    u_noise_max : float
        Largest accepted u rms [V].
    """
    out: list[str] = []
    if not math.isfinite(g.u_rms_V):
        return [f"the loop with the observer is unstable (spectral radius {g.spectral_radius:.6f})"]
    if g.u_rms_V > u_noise_max:
        out.append(f"sensor noise alone drives u to {g.u_rms_V * 1e3:.3g} mV rms "
                   f"(limit {u_noise_max * 1e3:.3g} mV, --noise-limit)")
    slew = bench.slew_per_sample(Ts)
    if 3 * g.du_rms_V > slew:
        out.append(f"sensor noise alone changes u by {g.du_rms_V:.3g} V rms per sample: "
                   f"3 sigma = {3 * g.du_rms_V:.3g} V > the slew rate's {slew:.3g} V per "
                   "period")
    fe = bench.front_end
    for name, v, lim, unit, sc in (("current", g.current_rms_a, fe.current_a, "uA", 1e6),
                                   ("charge", g.charge_rms_c, fe.charge_c, "nC", 1e9)):
        if 3 * v > lim:
            out.append(f"sensor noise alone drives the {name} to {v * sc:.3g} {unit} rms: "
                       f"3 sigma beyond the front end's ±{lim * sc:.4g} {unit}")
    return out
