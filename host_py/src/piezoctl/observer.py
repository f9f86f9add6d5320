"""State observer for the bench: design (offline, numpy/scipy) and the C observer (cffi).

The DAQ measures the tip ``y = phi_l q``, the charge ``Q`` and the current ``Q'``; the
ICSMC needs ``x = [q, q', Q, Q']``. :func:`design_observer` discretises the linear part of
eq. (8) with a zero-order hold (``scipy.linalg.expm``) and computes the steady-state
Kalman gain (``scipy.linalg.solve_discrete_are``) or a pole-placement gain
(``scipy.signal.place_poles``); :class:`Observer` runs ``controller_c/src/pz_observer.c``.

The hysteresis is a known input from the MRC estimate, ``fhat = MRC(Q)``, so the model
uses the plant's ``k2`` (which already holds the linear MRC element, see
``config/hysteresis/table1.toml``), not ``k2 + dF/dQ`` of ``Plant.linearized``.

Timing (one control period, sample k)::

    out = obs.correct([tip_k, Q_k, dQ_k])   # x+_k  = x-_k + L (y_k - C x-_k)
    u   = ctrl.step(out.x, r_k).u
    obs.predict(u)                          # x-_k+1 = Ad x+_k + Bd (u_k - fhat_k)

Scaling: the C code works on ``xs = x / x_scale`` and ``ys = y / y_scale`` with
power-of-two scales (exact in binary), and stores ``Ad - I`` rather than ``Ad``; see
``docs/decisions/006-observer.md``. The design itself is also solved in those scaled
coordinates: the Riccati equation in SI units is too ill-conditioned for the QZ solver
(states span 1e-6 C to 1e-2 m/s).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import scipy.linalg as sla
import scipy.signal as sig
from piezoctl_core.config import Table, load_toml, resolve_preset
from piezoctl_core.plant import PlantParams
from piezoctl_core.plant_model import linear_model

from piezoctl.cstruct import pack
from piezoctl.laws.controller import MrcParams, backend

#: Measurement channels, in the order of ``pz_observer_meas_t.y`` and the mask bits.
CHANNELS: tuple[str, str, str] = ("tip", "charge", "current")
#: Process-noise inputs: generalised force F_m [N/sqrt(Hz)] and shunt voltage [V/sqrt(Hz)].
PROCESS_INPUTS: tuple[str, str] = ("force", "voltage")
NX, NY = 4, 3


def _plant_matrices(pp: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A, B (voltage), D (force), C of eq. (8) in SI units, hysteresis left out (k2 only)."""
    A, B, D = linear_model(pp)
    B, D = B[:, 0], D[:, 0]
    C = np.array([[pp.phi_l, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]])
    return A, B, D, C


def _pow2(v: np.ndarray) -> np.ndarray:
    return 2.0 ** np.round(np.log2(np.abs(v)))


def default_x_scale(pp: Any, y_nominal: float = 1e-5) -> np.ndarray:
    """Power-of-two state scales for a nominal tip amplitude ``y_nominal`` [m].

    ``q0 = y_nominal / phi_l``, ``q'0 = w_n q0``, ``Q0 = k q0 / |k1|`` (the static charge
    that holds q0), ``Q'0 = w_n Q0``, with ``w_n = sqrt(k/m)``.

    Parameters
    ----------
    pp : PlantParams
        The plant (``phi_l, k, k1, m``).
    y_nominal : float, optional
        Nominal tip amplitude [m].
    """
    wn = math.sqrt(pp.k / pp.m)
    q0 = abs(y_nominal / pp.phi_l)
    Q0 = q0 * pp.k / abs(pp.k1) if pp.k1 != 0 else q0
    return _pow2(np.array([q0, wn * q0, Q0, wn * Q0]))


def _channel_list(channels: Sequence[str] | int) -> list[int]:
    if isinstance(channels, int):
        idx = [j for j in range(NY) if channels & (1 << j)]
    else:
        unknown = [c for c in channels if c not in CHANNELS]
        if unknown:
            raise ValueError(f"unknown channel(s) {unknown} (allowed: {', '.join(CHANNELS)})")
        idx = sorted({CHANNELS.index(c) for c in channels})
    if not idx:
        raise ValueError("at least one measurement channel is needed")
    return idx


def _vector(name: str, v: Mapping[str, float] | Sequence[float], keys: Sequence[str]) -> np.ndarray:
    if isinstance(v, Mapping):
        unknown = set(v) - set(keys)
        if unknown:
            raise ValueError(f"{name}: unknown key(s) {sorted(unknown)} (allowed: {', '.join(keys)})")
        out = np.array([float(v.get(k, 0.0)) for k in keys])
    else:
        out = np.asarray(v, dtype=float).reshape(-1)
        if out.size != len(keys):
            raise ValueError(f"{name}: need {len(keys)} values ({', '.join(keys)}), got {out.size}")
    if not np.all(np.isfinite(out)) or np.any(out < 0):
        raise ValueError(f"{name}: values must be finite and >= 0, got {out.tolist()}")
    return out


def _zoh(A: np.ndarray, G: np.ndarray, Ts: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Ad, Ad - I and Gd = int_0^Ts e^{A t} dt G, from one matrix exponential."""
    n, m = A.shape[0], G.shape[1]
    M = np.zeros((n + m, n + m))
    M[:n, :n], M[:n, n:] = A * Ts, G * Ts
    E = sla.expm(M)
    Ad = E[:n, :n]
    # Ad - I in float64 keeps ~12 significant digits of the 1e-4-sized entries; the C
    # float32 build then stores it with full float32 relative precision.
    return Ad, Ad - np.eye(n), E[:n, n:]


def _van_loan(A: np.ndarray, W: np.ndarray, Ts: float) -> np.ndarray:
    """Discrete process-noise covariance int_0^Ts e^{A t} W e^{A^T t} dt (Van Loan)."""
    n = A.shape[0]
    M = np.zeros((2 * n, 2 * n))
    M[:n, :n], M[:n, n:], M[n:, n:] = -A * Ts, W * Ts, A.T * Ts
    E = sla.expm(M)
    Qd = E[n:, n:].T @ E[:n, n:]
    return 0.5 * (Qd + Qd.T)


@dataclass(frozen=True)
class ObserverDesign:
    """A fixed-gain observer for the 4-state model, SI units unless named ``*_s``.

    ``L`` is the filter-form gain (``x+ = x- + L (y - C x-)``), shape (4, 3), with zero
    columns for unused channels. ``eigenvalues`` are those of the prior error dynamics
    ``e-_{k+1} = Ad (I - L C) e-_k`` (the same as those of ``(I - L C) Ad``). For a Kalman
    design ``P_prior``/``P_post`` are the steady-state covariances of the estimation
    error; for a pole-placement design they are None.
    """

    Ts: float
    A: np.ndarray
    Ad: np.ndarray
    Bd: np.ndarray          # (4,) voltage input
    Bd_force: np.ndarray    # (4,) generalised force (not known to the observer)
    C: np.ndarray           # (3, 4)
    L: np.ndarray           # (4, 3)
    channel_mask: int
    x_scale: np.ndarray
    y_scale: np.ndarray
    eigenvalues: np.ndarray
    Ad_minus_I: np.ndarray
    R: np.ndarray           # (3, 3) sensor noise covariance per sample
    Qd: np.ndarray | None = None
    P_prior: np.ndarray | None = None
    P_post: np.ndarray | None = None
    mrc: MrcParams | None = None
    kind: str = "kalman"
    name: str = "observer"
    source: str = field(default="", compare=False)

    # ------------------------------------------------------------------ analysis
    @property
    def sigma_post(self) -> np.ndarray:
        """1-sigma of the corrected estimate per state (Kalman designs)."""
        if self.P_post is None:
            raise ValueError("not a Kalman design: no error covariance")
        return np.sqrt(np.diag(self.P_post))

    @property
    def time_constant(self) -> float:
        """Slowest observer error time constant [s]."""
        return -self.Ts / math.log(float(np.max(np.abs(self.eigenvalues))))

    def sensor_noise_covariance(self, R: np.ndarray | None = None) -> np.ndarray:
        """Steady covariance of the corrected error from sensor noise alone (no process
        noise, exact model), for any gain: the discrete Lyapunov equation of
        ``e+_{k+1} = (I - L C) Ad e+_k - L v_{k+1}``. Solved in scaled coordinates."""
        R = self.R if R is None else R
        S, Sy = np.diag(self.x_scale), np.diag(self.y_scale)
        Si, Syi = np.diag(1 / self.x_scale), np.diag(1 / self.y_scale)
        Ls, Cs, Ads = Si @ self.L @ Sy, Syi @ self.C @ S, Si @ self.Ad @ S
        F = (np.eye(NX) - Ls @ Cs) @ Ads
        Ps = sla.solve_discrete_lyapunov(F, Ls @ (Syi @ R @ Syi) @ Ls.T)
        return S @ Ps @ S

    # ------------------------------------------------------------------ C params
    def scaled(self) -> dict[str, np.ndarray]:
        """The matrices as the C code uses them (scaled coordinates, float64)."""
        Si, S = np.diag(1 / self.x_scale), np.diag(self.x_scale)
        Syi, Sy = np.diag(1 / self.y_scale), np.diag(self.y_scale)
        return {
            "ad_delta": Si @ self.Ad_minus_I @ S,
            "bd": Si @ self.Bd,
            "c": Syi @ self.C @ S,
            "l": Si @ self.L @ Sy,
        }

    def to_c(self, ffi) -> Any:
        """The ``pz_observer_params_t *`` for ``ffi`` (:func:`piezoctl.cstruct.pack`)."""
        return pack(ffi, "pz_observer_params_t", self, **self.scaled(),
                    use_mrc=self.mrc is not None)

    def multiply_adds_per_step(self) -> dict[str, int]:
        """Multiply-adds of one correct + predict (matrix products; MRC not included)."""
        ny = bin(self.channel_mask).count("1")
        return {"innovation": ny * NX, "correction": NX * ny, "prediction": NX * NX + NX,
                "scaling": ny + NX,
                "total": ny * NX + NX * ny + NX * NX + NX + ny + NX}


def design_observer(
    plant_params: Any,
    Ts: float,
    sensor_noise: Mapping[str, float] | Sequence[float],
    process_noise: Mapping[str, float] | Sequence[float] | None = None,
    *,
    poles: Sequence[complex] | None = None,
    channels: Sequence[str] | int = CHANNELS,
    mrc: MrcParams | None = None,
    x_scale: Sequence[float] | None = None,
    y_nominal: float = 1e-5,
    name: str = "observer",
    source: str = "",
) -> ObserverDesign:
    """Design a fixed-gain predictor-corrector observer for eq. (8).

    Parameters
    ----------
    plant_params
        Anything with ``m, g, k, k1, k2, k3, L, R, phi_l`` (e.g. the emulator's
        ``PlantParams``). ``k2`` must not include the hysteresis (it is the input fhat).
    Ts : float
        Sample time [s].
    sensor_noise
        RMS noise per sample, ``{"tip": m, "charge": C, "current": A}`` or 3 values.
    process_noise
        Continuous white-noise densities ``{"force": N/sqrt(Hz), "voltage": V/sqrt(Hz)}``
        (E[w(t) w(s)] = density^2 delta(t - s)); gives the steady-state Kalman gain.
    poles
        Instead of ``process_noise``: continuous-time poles [rad/s] of the observer error
        (mapped with z = exp(s Ts)); gives a pole-placement (Luenberger) gain.
    channels
        Measurements used (names from :data:`CHANNELS`, or a mask).
    mrc
        Hysteresis estimator for fhat (None: linear model, fhat = 0).
    x_scale
        State scales (default :func:`default_x_scale`, power-of-two).
    y_nominal : float, optional
        Nominal tip amplitude [m] of :func:`default_x_scale`.
    name : str, optional
        Name of the design (shown in logs and errors).
    source : str, optional
        The file it came from, if any.

    Raises
    ------
    ValueError
        Bad arguments, or the design has an observer pole on/outside the unit circle.
    """
    if not (isinstance(Ts, (int, float)) and math.isfinite(Ts) and Ts > 0):
        raise ValueError(f"Ts must be a positive finite number, got {Ts!r}")
    if (process_noise is None) == (poles is None):
        raise ValueError("give exactly one of process_noise (Kalman) or poles (Luenberger)")
    used = _channel_list(channels)
    mask = sum(1 << j for j in used)
    sigma = _vector("sensor_noise", sensor_noise, CHANNELS)
    if process_noise is not None and np.any(sigma[used] <= 0):
        raise ValueError("sensor_noise must be > 0 on every used channel for a Kalman design")
    A, B, D, C = _plant_matrices(plant_params)
    sx = default_x_scale(plant_params, y_nominal) if x_scale is None else np.asarray(
        x_scale, dtype=float)
    if sx.shape != (NX,) or not np.all(np.isfinite(sx)) or np.any(sx <= 0):
        raise ValueError(f"x_scale must be 4 positive finite numbers, got {sx!r}")
    sy = _pow2(C @ sx)  # measurement scales matching the states (power of two too)
    S, Si, Syi = np.diag(sx), np.diag(1 / sx), np.diag(1 / sy)

    As = Si @ A @ S
    Gs = Si @ np.column_stack([B, D])
    Ad_s, AdmI_s, Gd_s = _zoh(As, Gs, Ts)
    Cs = Syi @ C @ S
    Cu = Cs[used]
    R = np.diag(sigma**2)
    Rs_u = (Syi @ R @ Syi)[np.ix_(used, used)]

    Qd = P_prior = P_post = None
    if process_noise is not None:
        w = _vector("process_noise", process_noise, PROCESS_INPUTS)
        Gw = np.column_stack([Gs[:, 1], Gs[:, 0]])  # force, voltage
        Qd_s = _van_loan(As, Gw @ np.diag(w**2) @ Gw.T, Ts)
        try:
            Pm_s = sla.solve_discrete_are(Ad_s.T, Cu.T, Qd_s, Rs_u)
        except (ValueError, np.linalg.LinAlgError) as exc:
            raise ValueError(f"Kalman design failed (detectability of the channels "
                             f"{[CHANNELS[j] for j in used]}?): {exc}") from None
        Lu = np.linalg.solve(Cu @ Pm_s @ Cu.T + Rs_u, Cu @ Pm_s).T
        Pp_s = (np.eye(NX) - Lu @ Cu) @ Pm_s
        Qd, P_prior, P_post = S @ Qd_s @ S, S @ Pm_s @ S, S @ (0.5 * (Pp_s + Pp_s.T)) @ S
        kind = "kalman"
    else:
        z = np.exp(np.asarray(poles, dtype=complex) * Ts)
        if z.size != NX:
            raise ValueError(f"poles: need {NX}, got {z.size}")
        # e-_{k+1} = (Ad - K C) e-_k with K = Ad L.
        K = sig.place_poles(Ad_s.T, Cu.T, z).gain_matrix.T
        Lu = np.linalg.solve(Ad_s, K)
        kind = "poles"
    Ls = np.zeros((NX, NY))
    Ls[:, used] = Lu
    ev = np.linalg.eigvals(Ad_s @ (np.eye(NX) - Ls @ Cs))
    if not np.all(np.abs(ev) < 1.0):
        raise ValueError(f"observer not stable: |eigenvalues| = {np.abs(ev)}")
    return ObserverDesign(
        Ts=float(Ts), A=A, Ad=S @ Ad_s @ Si, Bd=S @ Gd_s[:, 0], Bd_force=S @ Gd_s[:, 1],
        C=C, L=S @ Ls @ Syi, channel_mask=mask, x_scale=sx, y_scale=sy, eigenvalues=ev,
        Ad_minus_I=S @ AdmI_s @ Si, R=R, Qd=Qd, P_prior=P_prior, P_post=P_post, mrc=mrc,
        kind=kind, name=name, source=source,
    )


# ---------------------------------------------------------------------- presets
@dataclass(frozen=True)
class ObserverConfig:
    """An observer preset (``config/observers/*.toml``)."""

    name: str
    plant: str
    channels: tuple[str, ...]
    sensor_noise: dict[str, float]
    process_noise: dict[str, float] | None
    poles: tuple[complex, ...] | None
    hysteresis: str | None
    y_nominal: float
    source: str = ""

    @classmethod
    def from_toml(cls, name_or_path: str | Path) -> ObserverConfig:
        """Read and validate an observer preset (``config/observers/*.toml``)."""
        path = resolve_preset("observers", name_or_path)
        root = Table(load_toml(path), path)
        root.reject_unknown(["observer", "sensor_noise", "process_noise", "poles",
                             "hysteresis_estimate", "scaling"])
        head = root.sub("observer")
        head.reject_unknown(["kind", "name", "description", "plant", "channels"])
        kind = head.choice("kind", ["kalman", "poles"])
        chans = head.data.get("channels", list(CHANNELS))
        if not isinstance(chans, list) or not chans or any(c not in CHANNELS for c in chans):
            raise head.error("channels", f"must be a non-empty list of {', '.join(CHANNELS)}, "
                                         f"got {chans!r}")
        plant = head.preset("plant", "plants")
        sn = root.sub("sensor_noise")
        sn.reject_unknown(CHANNELS)
        sensor = {c: sn.number(c, 0.0, nonnegative=True) for c in CHANNELS}
        for c in chans:
            if not sensor[c] > 0:
                raise sn.error(c, "must be > 0 for a used channel")
        process = poles = None
        if kind == "kalman":
            pn = root.sub("process_noise")
            pn.reject_unknown(PROCESS_INPUTS)
            process = {k: pn.number(k, nonnegative=True) for k in PROCESS_INPUTS}
        else:
            pt = root.sub("poles")
            pt.reject_unknown(["real", "imag"])
            re_ = pt.numbers("real", 4)
            im = pt.numbers("imag", 4, default=[0.0] * 4)
            poles = tuple(complex(a, b) for a, b in zip(re_, im))
        hyst = root.sub("hysteresis_estimate", required=False)
        hyst.reject_unknown(["enabled", "preset"])
        hname = (hyst.preset("preset", "hysteresis", "table1") if hyst.boolean("enabled", True)
                 else None)
        sc = root.sub("scaling", required=False)
        sc.reject_unknown(["y_nominal"])
        return cls(
            name=head.string("name", Path(path).stem), plant=plant,
            channels=tuple(chans), sensor_noise=sensor, process_noise=process, poles=poles,
            hysteresis=hname, y_nominal=sc.number("y_nominal", 1e-5, positive=True),
            source=str(path),
        )

    def design(self, Ts: float) -> ObserverDesign:
        """The observer designed for sample time ``Ts`` on the preset's plant (a plant with
        ``[modes]``: on its one-mode design model, mode 1 with the residual modes' static
        compliance, :func:`piezoctl_core.plant_model.residual_design_params`)."""
        from piezoctl_core.plant_model import residual_design_params

        pp = residual_design_params(PlantParams.from_preset(self.plant))
        mrc = None
        if self.hysteresis is not None:
            mrc = MrcParams.from_preset(self.hysteresis, h_p=pp.h_p, area=pp.w_p * pp.l_p)
        return design_observer(pp, Ts, self.sensor_noise, self.process_noise,
                               poles=self.poles, channels=self.channels, mrc=mrc,
                               y_nominal=self.y_nominal, name=self.name, source=self.source)


def load_observer_design(name_or_path: str | Path, Ts: float) -> ObserverDesign:
    """Design the observer an ``config/observers`` preset describes, for sample time Ts.

    Parameters
    ----------
    name_or_path : str or Path
        Observer preset name (``config/observers/``) or TOML file.
    Ts : float
        Sample time [s] the observer is designed for.
    """
    return ObserverConfig.from_toml(name_or_path).design(Ts)


def load_observer(name_or_path: str | Path, Ts: float, precision: str = "f64") -> Observer:
    """The C observer for a preset (e.g. ``"paper_kalman"``).

    Parameters
    ----------
    name_or_path : str or Path
        Observer preset name (``config/observers/``) or TOML file.
    Ts : float
        Sample time [s] the observer is designed for.
    precision : {"f64", "f32"}, optional
        The C library build.
    """
    return Observer(load_observer_design(name_or_path, Ts), precision=precision)


# ---------------------------------------------------------------------- C wrapper
class ObserverOutput(NamedTuple):
    """One correction: corrected state x+ (SI), innovation (SI), fhat [V], status."""

    x: tuple[float, float, float, float]
    innov: tuple[float, float, float]
    fhat: float
    status: int


class Observer:
    """The C observer (``pz_observer_*``), f64 or f32 build.

    Parameters
    ----------
    design : ObserverDesign
        The gains and model (:func:`design_observer`, :func:`load_observer_design`).
    precision : {"f64", "f32"}, optional
        The C library build.

    Raises
    ------
    ValueError
        When the C side rejects the parameters (``PZ_FAULT_PARAM``).
    """

    def __init__(self, design: ObserverDesign, precision: str = "f64") -> None:
        mod = backend(precision)
        self.ffi, self.lib = mod.ffi, mod.lib
        self.design = design
        self.precision = precision
        self._inst = self.ffi.new("pz_observer_t *")
        self._meas = self.ffi.new("pz_observer_meas_t *")
        self._out = self.ffi.new("pz_observer_output_t *")
        self._x0 = self.ffi.new("pz_real[4]")
        self._xbuf = self.ffi.new("pz_real[4]")
        self._c_params = design.to_c(self.ffi)
        status = self.lib.pz_observer_init(self._inst, self._c_params)
        if status != self.lib.PZ_OK:
            from piezoctl.laws.controller import c_rejection

            raise c_rejection(design, "the observer parameters", precision, status)

    def reset(self, x0: Sequence[float] | None = None) -> int:
        """Estimate to ``x0`` (SI, default zeros); MRC memory committed at ``x0[2]``."""
        if x0 is None:
            return self.lib.pz_observer_reset(self._inst, self.ffi.NULL)
        for i in range(NX):
            self._x0[i] = x0[i]
        return self.lib.pz_observer_reset(self._inst, self._x0)

    def correct(self, meas: Sequence[float]) -> ObserverOutput:
        """Measurement update with ``[tip, Q, Q']`` (NaN: channel missing this step)."""
        m, o = self._meas, self._out
        m.y[0], m.y[1], m.y[2] = meas[0], meas[1], meas[2]
        self.lib.pz_observer_correct(self._inst, m, o)
        return ObserverOutput((o.x[0], o.x[1], o.x[2], o.x[3]),
                              (o.innov[0], o.innov[1], o.innov[2]), o.fhat, o.status)

    def predict(self, u: float) -> int:
        """Time update with the command ``u`` [V] held over the period."""
        return self.lib.pz_observer_predict(self._inst, u)

    @property
    def state(self) -> tuple[float, float, float, float]:
        """Current estimate (x+ after correct, x- after predict), SI units."""
        self.lib.pz_observer_get_state(self._inst, self._xbuf)
        b = self._xbuf
        return (b[0], b[1], b[2], b[3])
