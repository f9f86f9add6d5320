"""The paper's baseline controllers: CSMC (Appendix B), IVSC (Appendix C) and an LQR with
integral action (Section 4.1), as thin classes over the C code in ``controller_c``.

As for the ICSMC (:mod:`piezoctl.controller`), no control law runs in Python: parameters
are validated, packed into the C structs and every step is a C call. The only numerics
here are design-time: the IVSC equivalent-control gains from the nominal plant
(:func:`ivsc_equivalent_gains`) and the LQR gains (:func:`lqr_design`, a Riccati
equation solved by SciPy), whose result is written into ``config/controllers/lqr_*.toml``.

Importing this module registers the kinds ``csmc``, ``ivsc`` and ``lqr`` with
:func:`piezoctl.controller.load_controller` (which imports it on demand).
See ``docs/decisions/005-baselines.md``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from piezoctl_core.config import Table, load_toml, resolve_preset

from piezoctl.controller import (
    U_ABS_MAX,
    CController,
    MrcParams,
    NominalPlant,
    apply_overrides,
    register_controller,
)

__all__ = [
    "Csmc",
    "CsmcParams",
    "Ivsc",
    "IvscParams",
    "Lqr",
    "LqrParams",
    "augmented_plant",
    "ivsc_equivalent_gains",
    "lqr_design",
]


# ----------------------------------------------------------------------- helpers


def _load(name_or_path: str | Path, kind: str, tables: Sequence[str]):
    path = resolve_preset("controllers", name_or_path)
    root = Table(load_toml(path), path)
    root.reject_unknown(["controller", *tables])
    head = root.sub("controller")
    head.reject_unknown(["kind", "name", "description", "nominal_plant"])
    head.choice("kind", [kind])
    nominal = NominalPlant.from_preset(head.preset("nominal_plant", "plants"))
    return path, root, head, nominal


def _mrc(root: Table, nominal: NominalPlant, default_enabled: bool,
         enabled: bool | None = None) -> MrcParams | None:
    hyst = root.sub("hysteresis_estimate", required=False)
    hyst.reject_unknown(["enabled", "preset"])
    on = hyst.boolean("enabled", default_enabled)
    if not (on if enabled is None else enabled):
        return None
    return MrcParams.from_preset(hyst.preset("preset", "hysteresis"), h_p=nominal.h_p,
                                 area=nominal.area)


def _design_plant(nominal_plant: str):
    from piezoctl.design import Plant

    return Plant.from_preset(nominal_plant)


# -------------------------------------------------------------------------- CSMC


@dataclass(frozen=True)
class CsmcParams:
    """Parameters of the CSMC law (eqs. B.4-B.19, B.17 corrected), SI units.

    Attributes mirror ``pz_csmc_params_t``; ``cb_bar = c4 / Lbar``; ``r_rate_max`` [m/s]
    is the slope limit of the internal reference (0: no limiter, rdot_d = 0).
    """

    Ts: float
    phi_l: float
    c: tuple[float, float, float, float]
    cb_bar: float
    alpha_bar: tuple[float, float, float, float]
    alpha_sup: tuple[float, float, float, float]
    delta: tuple[float, float, float, float]
    beta_bar: float
    beta_sup: float
    gamma_bar: float
    gamma_sup: float
    gamma_inf: float
    tau_bar: float
    tau_sup: float
    tau_inf: float
    delta_d: float
    lam: float
    r_rate_max: float
    u_limit: float = U_ABS_MAX
    mrc: MrcParams | None = None
    name: str = "csmc"
    source: str = field(default="", compare=False)

    @classmethod
    def from_toml(cls, name_or_path: str | Path, Ts: float) -> CsmcParams:
        """Load a CSMC preset (``config/controllers/csmc_*.toml``) for sample time ``Ts``."""
        path, root, head, nominal = _load(
            name_or_path, "csmc",
            ["manifold", "bounds", "gains", "reference", "hysteresis_estimate", "output"])
        man, b, g = root.sub("manifold"), root.sub("bounds"), root.sub("gains")
        c = man.numbers("c", 4)
        if c[3] == 0:
            raise man.error("c", "c4 must be non-zero (C^T B = c4 / L)")
        ref = root.sub("reference")
        out = root.sub("output", required=False)
        return cls(
            Ts=Ts,
            phi_l=nominal.phi_l,
            c=tuple(c),
            cb_bar=c[3] / nominal.L,
            alpha_bar=tuple(b.numbers("alpha_bar", 4)),
            alpha_sup=tuple(b.numbers("alpha_sup", 4)),
            delta=tuple(g.numbers("delta", 4, positive=True)),
            beta_bar=b.number("beta_bar"),
            beta_sup=b.number("beta_sup"),
            gamma_bar=b.number("gamma_bar"),
            gamma_sup=b.number("gamma_sup"),
            gamma_inf=b.number("gamma_inf"),
            tau_bar=b.number("tau_bar"),
            tau_sup=b.number("tau_sup"),
            tau_inf=b.number("tau_inf"),
            delta_d=g.number("delta_d", positive=True),
            lam=g.number("lambda", positive=True),
            r_rate_max=ref.number("rate_max", nonnegative=True),
            u_limit=out.number("u_limit", U_ABS_MAX, positive=True, maximum=U_ABS_MAX),
            mrc=_mrc(root, nominal, True),
            name=head.string("name", Path(path).stem),
            source=str(path),
        )

    def with_(self, **changes: Any) -> CsmcParams:
        return replace(self, **changes)

    def to_c(self, ffi) -> Any:
        p = ffi.new("pz_csmc_params_t *")
        p.Ts, p.phi_l, p.cb_bar = self.Ts, self.phi_l, self.cb_bar
        for i in range(4):
            p.c[i] = self.c[i]
            p.alpha_bar[i], p.alpha_sup[i], p.delta[i] = (
                self.alpha_bar[i], self.alpha_sup[i], self.delta[i])
        p.beta_bar, p.beta_sup = self.beta_bar, self.beta_sup
        p.gamma_bar, p.gamma_sup, p.gamma_inf = self.gamma_bar, self.gamma_sup, self.gamma_inf
        p.tau_bar, p.tau_sup, p.tau_inf = self.tau_bar, self.tau_sup, self.tau_inf
        p.delta_d, p.r_rate_max, p.u_limit = self.delta_d, self.r_rate_max, self.u_limit
        setattr(p, "lambda", self.lam)  # a Python keyword
        p.use_fhat = int(self.mrc is not None)
        if self.mrc is not None:
            p.mrc = self.mrc.to_c(ffi)[0]
        return p


class Csmc(CController):
    """The C CSMC controller (no integral action). ``precision`` is ``"f64"`` or ``"f32"``."""

    _kind = "csmc"

    @property
    def reference_state(self) -> tuple[float, float]:
        """The internal rate-limited reference ``(r_d, rdot_d)`` of the last step."""
        return float(self._inst.r_d), float(self._inst.rdot_d)


# -------------------------------------------------------------------------- IVSC


def ivsc_equivalent_gains(plant, c: Sequence[float]) -> tuple[float, float, float, float]:
    """``alpha_eq = (C^T Bbar)^-1 (C^T Abar - A_phi)`` of eq. (C.3) on the nominal plant.

    ``plant`` is a :class:`piezoctl.design.Plant`; ``c = c1..c5``. This is the nominal
    alpha of eq. (16a) (what Table 5 prints as alpha-bar for the same manifold).
    """
    c1, c2, c3, c4, c5 = (float(v) for v in c)
    p = plant
    A = np.array([
        [0.0, 1.0, 0.0, 0.0],
        [-p.k / p.m, -p.g / p.m, -p.k1 / p.m, 0.0],
        [0.0, 0.0, 0.0, 1.0],
        [-p.k3 / p.L, 0.0, -p.k2 / p.L, -p.R / p.L],
    ])
    C = np.array([c1, c2, c3, c4])
    a_phi = np.array([c5 * p.phi_l, 0.0, 0.0, 0.0])
    cb = c4 / p.L
    return tuple(float(v) for v in (C @ A - a_phi) / cb)  # type: ignore[return-value]


@dataclass(frozen=True)
class IvscParams:
    """Parameters of the IVSC law (eqs. 12, C.2-C.5, C.1 corrected), SI units.

    Attributes mirror ``pz_ivsc_params_t``; ``alpha_eq`` is computed from the nominal
    plant at load (:func:`ivsc_equivalent_gains`), ``cb_bar = c4 / Lbar``.
    """

    Ts: float
    phi_l: float
    c: tuple[float, float, float, float, float]
    cb_bar: float
    alpha_eq: tuple[float, float, float, float]
    eta: float
    xi0: float
    xi1: float
    u_limit: float = U_ABS_MAX
    antiwindup: bool = True
    mrc: MrcParams | None = None
    name: str = "ivsc"
    source: str = field(default="", compare=False)

    @classmethod
    def from_toml(cls, name_or_path: str | Path, Ts: float) -> IvscParams:
        """Load an IVSC preset (``config/controllers/ivsc_*.toml``) for sample time ``Ts``."""
        path, root, head, nominal = _load(
            name_or_path, "ivsc", ["manifold", "switching", "hysteresis_estimate", "output"])
        man, sw = root.sub("manifold"), root.sub("switching")
        c = man.numbers("c", 5)
        if c[3] == 0:
            raise man.error("c", "c4 must be non-zero (C^T B = c4 / L)")
        out = root.sub("output", required=False)
        plant = _design_plant(head.preset("nominal_plant", "plants"))
        return cls(
            Ts=Ts,
            phi_l=nominal.phi_l,
            c=tuple(c),
            cb_bar=c[3] / nominal.L,
            alpha_eq=ivsc_equivalent_gains(plant, c),
            eta=sw.number("eta", positive=True),
            xi0=sw.number("xi0", positive=True),
            xi1=sw.number("xi1", nonnegative=True),
            u_limit=out.number("u_limit", U_ABS_MAX, positive=True, maximum=U_ABS_MAX),
            antiwindup=out.boolean("antiwindup", True),
            mrc=_mrc(root, nominal, True),
            name=head.string("name", Path(path).stem),
            source=str(path),
        )

    def with_(self, **changes: Any) -> IvscParams:
        return replace(self, **changes)

    def to_c(self, ffi) -> Any:
        p = ffi.new("pz_ivsc_params_t *")
        p.Ts, p.phi_l, p.cb_bar = self.Ts, self.phi_l, self.cb_bar
        for i in range(5):
            p.c[i] = self.c[i]
        for i in range(4):
            p.alpha_eq[i] = self.alpha_eq[i]
        p.eta, p.xi0, p.xi1, p.u_limit = self.eta, self.xi0, self.xi1, self.u_limit
        p.antiwindup = int(self.antiwindup)
        p.use_fhat = int(self.mrc is not None)
        if self.mrc is not None:
            p.mrc = self.mrc.to_c(ffi)[0]
        return p


class Ivsc(CController):
    """The C IVSC controller. ``precision`` is ``"f64"`` or ``"f32"``."""

    _kind = "ivsc"


# --------------------------------------------------------------------------- LQR


def augmented_plant(plant) -> tuple[np.ndarray, np.ndarray]:
    """``(A_a, B_a)`` of the nominal linear plant (eq. 9 without f) augmented with
    ``z' = r - phi_l x1`` (state ``[x1, x2, x3, x4, z]``, r = 0 for the design)."""
    p = plant
    A = np.zeros((5, 5))
    A[:4, :4] = [
        [0.0, 1.0, 0.0, 0.0],
        [-p.k / p.m, -p.g / p.m, -p.k1 / p.m, 0.0],
        [0.0, 0.0, 0.0, 1.0],
        [-p.k3 / p.L, 0.0, -p.k2 / p.L, -p.R / p.L],
    ]
    A[4, 0] = -p.phi_l
    B = np.array([[0.0], [0.0], [0.0], [1.0 / p.L], [0.0]])
    return A, B


def lqr_design(plant, q: Sequence[float], r: float, Ts: float | None = None) -> np.ndarray:
    """LQR gains ``K`` (u = -K [x1, x2, x3, x4, z]) for the augmented nominal plant.

    Parameters
    ----------
    plant : piezoctl.design.Plant
        Nominal plant.
    q : sequence of 5 float
        Diagonal state weights on ``[x1, x2, x3, x4, z]`` (>= 0, SI units).
    r : float
        Input weight [1/V^2], > 0.
    Ts : float, optional
        None: continuous-time design (``solve_continuous_are``), what the presets use.
        Given: discrete design for the sampled loop -- zero-order hold of the plant and
        the controller's forward-rectangle integral ``z_k = z_{k-1} + Ts e_k``
        (``solve_discrete_are``).

    Returns
    -------
    numpy.ndarray
        ``K`` of shape (5,).
    """
    from scipy.linalg import expm, solve_continuous_are, solve_discrete_are

    qd = np.asarray(q, dtype=float).ravel()
    if qd.size != 5 or not np.all(np.isfinite(qd)) or np.any(qd < 0):
        raise ValueError(f"q must be 5 finite weights >= 0, got {list(qd)}")
    if not (np.isfinite(r) and r > 0):
        raise ValueError(f"r must be finite and > 0, got {r!r}")
    A, B = augmented_plant(plant)
    Q, R = np.diag(qd), np.array([[float(r)]])
    if Ts is None:
        P = solve_continuous_are(A, B, Q, R)
        return (np.linalg.solve(R, B.T @ P)).ravel()
    if not (np.isfinite(Ts) and Ts > 0):
        raise ValueError(f"Ts must be finite and > 0, got {Ts!r}")
    # ZOH of the 4-state plant; z_k = z_{k-1} + Ts (r - phi x1_k) is formed from the
    # *current* x_k, so in the state [x_k, z_{k-1}] the feedback is u_k = -K4 x_k - K5 z_k
    # = -(K4 - K5 Ts phi e1) x_k - K5 z_{k-1}: design on [x_k, z_{k-1}] and map back.
    n = 4
    M = np.zeros((n + 1, n + 1))
    M[:n, :n], M[:n, n:] = A[:n, :n], B[:n]
    E = expm(M * Ts)
    Ad, Bd = E[:n, :n], E[:n, n:]
    phi = plant.phi_l
    Aa = np.zeros((5, 5))
    Aa[:n, :n] = Ad
    Aa[4, 4] = 1.0
    Aa[4, 0] = -Ts * phi  # z_k = z_{k-1} - Ts phi x1_k (r = 0)
    Ba = np.vstack([Bd, [[0.0]]])
    P = solve_discrete_are(Aa, Ba, Q * Ts, R * Ts)
    Kp = np.linalg.solve(R * Ts + Ba.T @ P @ Ba, Ba.T @ P @ Aa).ravel()
    # u_k = -Kp[:4] x_k - Kp[4] z_{k-1} with z_{k-1} = z_k + Ts phi x1_k
    K = Kp.copy()
    K[0] = Kp[0] + Kp[4] * Ts * phi
    return K


@dataclass(frozen=True)
class LqrParams:
    """Parameters of the LQR with integral action, ``u = -K [x; z] (+ fhat)``."""

    Ts: float
    phi_l: float
    k: tuple[float, float, float, float, float]
    u_limit: float = U_ABS_MAX
    antiwindup: bool = True
    mrc: MrcParams | None = None
    q: tuple[float, ...] = ()
    r: float = 0.0
    name: str = "lqr"
    source: str = field(default="", compare=False)

    @classmethod
    def from_toml(cls, name_or_path: str | Path, Ts: float,
                  use_fhat: bool | None = None) -> LqrParams:
        """Load an LQR preset (``config/controllers/lqr_*.toml``) for sample time ``Ts``.

        ``use_fhat`` overrides ``[hysteresis_estimate] enabled`` (default false: the
        paper's LQR treats the hysteresis as a disturbance). The gains are read from
        ``[gains] k`` as written by :func:`lqr_design`; the weights in ``[design]`` are
        carried for the record (and checked by the tests).
        """
        path, root, head, nominal = _load(
            name_or_path, "lqr", ["design", "gains", "hysteresis_estimate", "output"])
        des = root.sub("design", required=False)
        des.reject_unknown(["method", "q", "r"])
        des.choice("method", ["continuous"], "continuous")
        gains = root.sub("gains")
        out = root.sub("output", required=False)
        return cls(
            Ts=Ts,
            phi_l=nominal.phi_l,
            k=tuple(gains.numbers("k", 5)),
            u_limit=out.number("u_limit", U_ABS_MAX, positive=True, maximum=U_ABS_MAX),
            antiwindup=out.boolean("antiwindup", True),
            mrc=_mrc(root, nominal, False, use_fhat),
            q=tuple(des.numbers("q", 5, nonnegative=True)) if des.has("q") else (),
            r=des.number("r", 0.0, nonnegative=True),
            name=head.string("name", Path(path).stem),
            source=str(path),
        )

    def with_(self, **changes: Any) -> LqrParams:
        return replace(self, **changes)

    def to_c(self, ffi) -> Any:
        p = ffi.new("pz_lqr_params_t *")
        p.Ts, p.phi_l, p.u_limit = self.Ts, self.phi_l, self.u_limit
        for i in range(5):
            p.k[i] = self.k[i]
        p.antiwindup = int(self.antiwindup)
        p.use_fhat = int(self.mrc is not None)
        if self.mrc is not None:
            p.mrc = self.mrc.to_c(ffi)[0]
        return p


class Lqr(CController):
    """The C LQR with integral action. ``precision`` is ``"f64"`` or ``"f32"``."""

    _kind = "lqr"


# ------------------------------------------------------------------ registration


def _csmc_factory(path: Path, Ts: float, precision: str, ov: Mapping[str, Any]) -> Csmc:
    return Csmc(apply_overrides(CsmcParams.from_toml(path, Ts), ov, False), precision)


def _ivsc_factory(path: Path, Ts: float, precision: str, ov: Mapping[str, Any]) -> Ivsc:
    return Ivsc(apply_overrides(IvscParams.from_toml(path, Ts), ov, True), precision)


def _lqr_factory(path: Path, Ts: float, precision: str, ov: Mapping[str, Any]) -> Lqr:
    use_fhat = ov.get("use_fhat")
    params = LqrParams.from_toml(path, Ts, None if use_fhat is None else bool(use_fhat))
    return Lqr(apply_overrides(params, ov, True), precision)


register_controller("csmc", _csmc_factory)
register_controller("ivsc", _ivsc_factory)
register_controller("lqr", _lqr_factory)
