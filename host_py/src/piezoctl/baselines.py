"""The paper's baseline controllers: CSMC (Appendix B), IVSC (Appendix C) and an LQR with
integral action (Section 4.1), as thin classes over the C code in ``controller_c``.

As for the ICSMC (:mod:`piezoctl.controller`), no control law runs in Python: parameters
are validated, packed into the C structs and every step is a C call. The only numerics
here are design-time: the IVSC equivalent-control gains from the nominal plant
(:func:`ivsc_equivalent_gains`); the LQR gains come from :func:`piezoctl.design.lqr_design`
(a Riccati equation solved by SciPy) and are written into ``config/controllers/lqr_*.toml``.

The kinds ``csmc``, ``ivsc`` and ``lqr`` are listed in
:data:`piezoctl.controller.CONTROLLER_KINDS` (the factories at the end of this module).
See ``docs/decisions/005-baselines.md``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from piezoctl.controller import (
    U_ABS_MAX,
    CController,
    LawParams,
    MrcParams,
    SlidingModeParams,
    apply_overrides,
    load_preset,
    manifold_c,
    output_fields,
    preset_mrc,
    sliding_mode_fields,
)

__all__ = [
    "Csmc",
    "CsmcParams",
    "Ivsc",
    "IvscParams",
    "Lqr",
    "LqrParams",
    "ivsc_equivalent_gains",
]


# ----------------------------------------------------------------------- helpers


# -------------------------------------------------------------------------- CSMC


@dataclass(frozen=True)
class CsmcParams(SlidingModeParams):
    """Parameters of the CSMC law (eqs. B.4-B.19, B.17 corrected), SI units.

    Attributes mirror ``pz_csmc_params_t``: the :class:`SlidingModeParams` fields (``c``
    has 4 entries), then these; ``r_rate_max`` [m/s] is the slope limit of the internal
    reference (0: no limiter, rdot_d = 0).
    """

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

    _c_type = "pz_csmc_params_t"

    @classmethod
    def from_toml(cls, name_or_path: str | Path, Ts: float) -> CsmcParams:
        """Load a CSMC preset (``config/controllers/csmc_*.toml``) for sample time ``Ts``."""
        path, root, head, nominal = load_preset(
            name_or_path, "csmc",
            ["manifold", "bounds", "gains", "reference", "hysteresis_estimate", "output"])
        b = root.sub("bounds")
        return cls(
            Ts=Ts, **sliding_mode_fields(root, nominal, 4),
            tau_bar=b.number("tau_bar"), tau_sup=b.number("tau_sup"),
            tau_inf=b.number("tau_inf"),
            r_rate_max=root.sub("reference").number("rate_max", nonnegative=True),
            **output_fields(root, antiwindup=False),
            mrc=preset_mrc(root, nominal, True),
            name=head.string("name", Path(path).stem),
            source=str(path),
        )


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

    ``plant`` is a :class:`piezoctl_core.plant.PlantParams`; ``c = c1..c5``. This is the nominal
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
class IvscParams(LawParams):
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

    _c_type = "pz_ivsc_params_t"

    @classmethod
    def from_toml(cls, name_or_path: str | Path, Ts: float) -> IvscParams:
        """Load an IVSC preset (``config/controllers/ivsc_*.toml``) for sample time ``Ts``."""
        path, root, head, nominal = load_preset(
            name_or_path, "ivsc", ["manifold", "switching", "hysteresis_estimate", "output"])
        c = manifold_c(root, 5)
        sw = root.sub("switching")
        return cls(
            Ts=Ts,
            phi_l=nominal.phi_l,
            c=tuple(c),
            cb_bar=c[3] / nominal.L,
            alpha_eq=ivsc_equivalent_gains(nominal, c),
            eta=sw.number("eta", positive=True),
            xi0=sw.number("xi0", positive=True),
            xi1=sw.number("xi1", nonnegative=True),
            **output_fields(root, antiwindup=True),
            mrc=preset_mrc(root, nominal, True),
            name=head.string("name", Path(path).stem),
            source=str(path),
        )


class Ivsc(CController):
    """The C IVSC controller. ``precision`` is ``"f64"`` or ``"f32"``."""

    _kind = "ivsc"


# --------------------------------------------------------------------------- LQR


@dataclass(frozen=True)
class LqrParams(LawParams):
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

    _c_type = "pz_lqr_params_t"

    @classmethod
    def from_toml(cls, name_or_path: str | Path, Ts: float,
                  use_fhat: bool | None = None) -> LqrParams:
        """Load an LQR preset (``config/controllers/lqr_*.toml``) for sample time ``Ts``.

        ``use_fhat`` overrides ``[hysteresis_estimate] enabled`` (default false: the
        paper's LQR treats the hysteresis as a disturbance). The gains are read from
        ``[gains] k`` as written by :func:`piezoctl.design.lqr_design`; the weights in
        ``[design]`` are
        carried for the record (and checked by the tests).
        """
        path, root, head, nominal = load_preset(
            name_or_path, "lqr", ["design", "gains", "hysteresis_estimate", "output"])
        des = root.sub("design", required=False)
        des.reject_unknown(["method", "q", "r"])
        des.choice("method", ["continuous"], "continuous")
        return cls(
            Ts=Ts,
            phi_l=nominal.phi_l,
            k=tuple(root.sub("gains").numbers("k", 5)),
            **output_fields(root, antiwindup=True),
            mrc=preset_mrc(root, nominal, False, use_fhat),
            q=tuple(des.numbers("q", 5, nonnegative=True)) if des.has("q") else (),
            r=des.number("r", 0.0, nonnegative=True),
            name=head.string("name", Path(path).stem),
            source=str(path),
        )


class Lqr(CController):
    """The C LQR with integral action. ``precision`` is ``"f64"`` or ``"f32"``."""

    _kind = "lqr"


# --------------------------------------------------- factories (CONTROLLER_KINDS)


def _csmc_factory(path: Path, Ts: float, precision: str, ov: Mapping[str, Any]) -> Csmc:
    return Csmc(apply_overrides(CsmcParams.from_toml(path, Ts), ov, False), precision)


def _ivsc_factory(path: Path, Ts: float, precision: str, ov: Mapping[str, Any]) -> Ivsc:
    return Ivsc(apply_overrides(IvscParams.from_toml(path, Ts), ov, True), precision)


def _lqr_factory(path: Path, Ts: float, precision: str, ov: Mapping[str, Any]) -> Lqr:
    use_fhat = ov.get("use_fhat")
    params = LqrParams.from_toml(path, Ts, None if use_fhat is None else bool(use_fhat))
    return Lqr(apply_overrides(params, ov, True), precision)


