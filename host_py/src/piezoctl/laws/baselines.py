"""The paper's baseline controllers: CSMC (Appendix B), IVSC (Appendix C) and an LQR with
integral action (Section 4.1), as thin classes over the C code in ``controller_c``.

As for the ICSMC (:mod:`piezoctl.laws.controller`), no control law runs in Python: parameters
are validated, packed into the C structs and every step is a C call. The only numerics
here are design-time: the IVSC equivalent-control gains from the nominal plant
(:func:`ivsc_equivalent_gains`); the LQR gains come from :func:`piezoctl.analysis.design.lqr_design`
(a Riccati equation solved by SciPy) and are written into ``config/controllers/lqr_*.toml``.

The kinds ``csmc``, ``ivsc`` and ``lqr`` are listed in
:data:`piezoctl.laws.controller.CONTROLLER_KINDS` (their factories: ``Csmc.from_preset`` etc.).
See ``docs/decisions/005-baselines.md``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from piezoctl_core.config import Table
from piezoctl_core.plant import PlantParams
from piezoctl_core.plant_model import linear_model

from piezoctl.laws.controller import CController
from piezoctl.laws.presets import LawParams, SlidingModeParams, manifold_c

__all__ = [
    "Csmc",
    "CsmcParams",
    "Ivsc",
    "IvscParams",
    "Lqr",
    "LqrParams",
    "ivsc_equivalent_gains",
]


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

    _kind = "csmc"
    _c_type = "pz_csmc_params_t"
    _tables = {**SlidingModeParams._tables,
               "bounds": {**SlidingModeParams._tables["bounds"],
                          **dict.fromkeys(("tau_bar", "tau_sup", "tau_inf"))},
               "reference": {"rate_max": None}}
    _n_c = 4

    @classmethod
    def _law_fields(cls, root: Table, nominal: PlantParams) -> dict[str, Any]:
        b = root.sub("bounds")
        return dict(super()._law_fields(root, nominal),
                    tau_bar=b.number("tau_bar"), tau_sup=b.number("tau_sup"),
                    tau_inf=b.number("tau_inf"),
                    r_rate_max=root.sub("reference").number("rate_max", nonnegative=True))


class Csmc(CController):
    """The C CSMC controller (no integral action). ``precision`` is ``"f64"`` or ``"f32"``."""

    _kind = "csmc"
    _params_cls = CsmcParams

    @property
    def reference_state(self) -> tuple[float, float]:
        """The internal rate-limited reference ``(r_d, rdot_d)`` of the last step."""
        return float(self._inst.r_d), float(self._inst.rdot_d)


# -------------------------------------------------------------------------- IVSC


def ivsc_equivalent_gains(plant, c: Sequence[float]) -> tuple[float, float, float, float]:
    """``alpha_eq = (C^T Bbar)^-1 (C^T Abar - A_phi)`` of eq. (C.3) on the nominal plant.

    ``plant`` is a :class:`piezoctl_core.plant.PlantParams`; ``c = c1..c5``. This is the nominal
    alpha of eq. (16a) (what Table 5 prints as alpha-bar for the same manifold).

    Parameters
    ----------
    plant : PlantParams
        The nominal plant.
    c : sequence of float
        The manifold coefficients c1..c5.
    """
    c1, c2, c3, c4, c5 = (float(v) for v in c)
    p = plant
    A = linear_model(p)[0]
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
    antiwindup: bool = True

    _kind = "ivsc"
    _c_type = "pz_ivsc_params_t"
    _tables = {"manifold": {"c": None}, "switching": dict.fromkeys(("eta", "xi0", "xi1"))}

    @classmethod
    def _law_fields(cls, root: Table, nominal: PlantParams) -> dict[str, Any]:
        c = manifold_c(root, 5)
        sw = root.sub("switching")
        return dict(phi_l=nominal.phi_l, c=tuple(c), cb_bar=c[3] / nominal.L,
                    alpha_eq=ivsc_equivalent_gains(nominal, c),
                    eta=sw.number("eta", positive=True), xi0=sw.number("xi0", positive=True),
                    xi1=sw.number("xi1", nonnegative=True))


class Ivsc(CController):
    """The C IVSC controller. ``precision`` is ``"f64"`` or ``"f32"``."""

    _kind = "ivsc"
    _params_cls = IvscParams


# --------------------------------------------------------------------------- LQR


@dataclass(frozen=True)
class LqrParams(LawParams):
    """Parameters of the LQR with integral action, ``u = -K [x; z] (+ fhat)``."""

    Ts: float
    phi_l: float
    k: tuple[float, float, float, float, float]
    antiwindup: bool = True
    q: tuple[float, ...] = ()
    r: float = 0.0

    _kind = "lqr"
    _c_type = "pz_lqr_params_t"
    _tables = {"design": dict.fromkeys(("method", "q", "r")), "gains": {"k": None}}
    #: The paper's LQR treats the hysteresis as a disturbance (``use_fhat`` overrides).
    _fhat_default = False

    @classmethod
    def _law_fields(cls, root: Table, nominal: PlantParams) -> dict[str, Any]:
        # [gains] k as written by piezoctl.analysis.design.lqr_design; the [design] weights are
        # carried for the record (and checked by the tests).
        des = root.sub("design", required=False)
        des.choice("method", ["continuous"], "continuous")
        return dict(phi_l=nominal.phi_l, k=tuple(root.sub("gains").numbers("k", 5)),
                    q=tuple(des.numbers("q", 5, nonnegative=True)) if des.has("q") else (),
                    r=des.number("r", 0.0, nonnegative=True))


class Lqr(CController):
    """The C LQR with integral action. ``precision`` is ``"f64"`` or ``"f32"``."""

    _kind = "lqr"
    _params_cls = LqrParams
