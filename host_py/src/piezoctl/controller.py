"""Thin Python classes over the C controllers in ``controller_c`` (cffi, API mode).

No control math lives here: parameters are validated and packed into the C structs,
and every step runs in C. ``precision="f64"`` uses the double build of the same
sources, ``"f32"`` the float build that runs on the MCU.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, NamedTuple, Protocol, Self

from piezoctl_core.config import ConfigError, Table, load_toml, resolve_preset
from piezoctl_core.plant import PlantParams

from piezoctl import _pz_f32, _pz_f64
from piezoctl.cstruct import pack

_BACKENDS = {"f64": _pz_f64, "f32": _pz_f32}
U_ABS_MAX = 80.0
MRC_MAX_ELEMENTS = int(_pz_f64.lib.PZ_MRC_MAX_ELEMENTS)

#: Status bits of the C controllers, shared with C through cffi (one definition).
STATUS_BITS: dict[str, int] = {
    name: int(getattr(_pz_f64.lib, "PZ_" + name))
    for name in (
        "FAULT_INPUT",
        "FAULT_PARAM",
        "FAULT_STATE",
        "FAULT_NUMERIC",
        "FAULT_UNINIT",
        "STATUS_SATURATED",
        "STATUS_INT_HELD",
    )
}
FAULT_MASK = int(_pz_f64.lib.PZ_FAULT_MASK)


def describe_status(status: int) -> list[str]:
    """Names of the bits set in a status word, e.g. ``['FAULT_INPUT']``."""
    return [name for name, bit in STATUS_BITS.items() if status & bit]


def backend(precision: str):
    """The cffi module for ``"f64"`` or ``"f32"``."""
    try:
        return _BACKENDS[precision]
    except KeyError:
        raise ValueError(f"precision must be 'f64' or 'f32', got {precision!r}") from None


@dataclass(frozen=True)
class MrcParams:
    """MRC hysteresis model, eq. (3): ``f(Q) = h_p * sum E_i``, ``D = Q / area``."""

    beta: tuple[float, ...]
    e_rc: tuple[float, ...]
    gamma: float
    h_p: float
    area: float

    def __post_init__(self) -> None:
        if len(self.beta) != len(self.e_rc) or len(self.beta) > MRC_MAX_ELEMENTS:
            raise ValueError(
                f"MRC: beta and e_rc need the same length <= {MRC_MAX_ELEMENTS}, "
                f"got {len(self.beta)} and {len(self.e_rc)}"
            )

    @classmethod
    def from_preset(cls, name_or_path: str | Path, h_p: float, area: float) -> MrcParams:
        """Read ``config/hysteresis/<name>.toml`` for a patch of thickness ``h_p`` and area ``area``."""
        path = resolve_preset("hysteresis", name_or_path)
        t = Table(load_toml(path), path).sub("hysteresis")
        beta = t.numbers("beta", range(0, MRC_MAX_ELEMENTS + 1), positive=True)
        e_rc = t.numbers("e_rc", len(beta), positive=True, allow_inf=True)
        return cls(tuple(beta), tuple(e_rc), t.number("gamma", 0.0), h_p, area)

    def to_c(self, ffi) -> Any:
        """The ``pz_mrc_params_t *`` for ``ffi`` (:func:`piezoctl.cstruct.pack`)."""
        return pack(ffi, "pz_mrc_params_t", self, n_elements=len(self.beta))


def load_preset(name_or_path: str | Path, kind: str,
                tables: Sequence[str]) -> tuple[Path, Table, Table, PlantParams]:
    """Open a controller preset of ``kind``: its file, root table, ``[controller]`` table and
    the nominal plant it names.

    Parameters
    ----------
    name_or_path : str or Path
        Preset name or path.
    kind : str
        The ``[controller] kind`` it must have.
    tables : sequence of str
        The tables it may have besides ``[controller]``.

    Returns
    -------
    path, root, head, nominal
    """
    path = resolve_preset("controllers", name_or_path)
    root = Table(load_toml(path), path)
    root.reject_unknown(["controller", "checked", *tables])
    _check_design_table(root)
    head = root.sub("controller")
    head.reject_unknown(["kind", "name", "description", "nominal_plant"])
    head.choice("kind", [kind])
    nominal = PlantParams.from_preset(head.preset("nominal_plant", "plants"))
    return path, root, head, nominal


def manifold_c(root: Table, n: int) -> list[float]:
    """``[manifold] c``: ``n`` coefficients with ``c4 != 0`` (``C^T B = c4 / L``).

    Parameters
    ----------
    root : Table
        The preset's root table.
    n : int
        4 (CSMC) or 5 (ICSMC, IVSC).

    Returns
    -------
    list of float
    """
    man = root.sub("manifold")
    c = man.numbers("c", n)
    if c[3] == 0:
        raise man.error("c", "c4 must be non-zero (C^T B = c4 / L)")
    return c


def sliding_mode_fields(root: Table, nominal: PlantParams, n_c: int) -> dict[str, Any]:
    """The parameters the ICSMC and the CSMC share: manifold, ``cb_bar``, the bounds of
    alpha, beta, gamma and the gains (``[manifold]``, ``[bounds]``, ``[gains]``).

    Parameters
    ----------
    root : Table
        The preset's root table.
    nominal : PlantParams
        Its nominal plant (``phi_l``, ``L``).
    n_c : int
        Number of manifold coefficients.

    Returns
    -------
    dict
        Keyword arguments of the parameter class.
    """
    c = manifold_c(root, n_c)
    b, g = root.sub("bounds"), root.sub("gains")
    return dict(
        phi_l=nominal.phi_l, c=tuple(c), cb_bar=c[3] / nominal.L,
        alpha_bar=tuple(b.numbers("alpha_bar", 4)), alpha_sup=tuple(b.numbers("alpha_sup", 4)),
        delta=tuple(g.numbers("delta", 4, positive=True)),
        beta_bar=b.number("beta_bar"), beta_sup=b.number("beta_sup"),
        gamma_bar=b.number("gamma_bar"), gamma_sup=b.number("gamma_sup"),
        gamma_inf=b.number("gamma_inf"),
        delta_d=g.number("delta_d", positive=True), lam=g.number("lambda", positive=True),
    )


def output_fields(root: Table, antiwindup: bool) -> dict[str, Any]:
    """``[output]``: ``u_limit`` in (0, 80] V (default 80) and, for a controller with an
    integral, ``antiwindup`` (default true).

    Parameters
    ----------
    root : Table
        The preset's root table.
    antiwindup : bool
        Whether the kind has the anti-windup switch.

    Returns
    -------
    dict
    """
    out = root.sub("output", required=False)
    fields_ = {"u_limit": out.number("u_limit", U_ABS_MAX, positive=True, maximum=U_ABS_MAX)}
    if antiwindup:
        fields_["antiwindup"] = out.boolean("antiwindup", True)
    return fields_


def preset_mrc(root: Table, nominal: PlantParams, default_enabled: bool,
               enabled: bool | None = None) -> MrcParams | None:
    """The hysteresis estimator of ``[hysteresis_estimate]`` (None when disabled).

    Parameters
    ----------
    root : Table
        The preset's root table.
    nominal : PlantParams
        Its nominal plant (patch geometry).
    default_enabled : bool
        ``enabled`` when the file does not say.
    enabled : bool, optional
        Overrides the file.

    Returns
    -------
    MrcParams or None
    """
    hyst = root.sub("hysteresis_estimate", required=False)
    hyst.reject_unknown(["enabled", "preset"])
    on = hyst.boolean("enabled", default_enabled)
    if not (on if enabled is None else enabled):
        return None
    return MrcParams.from_preset(hyst.preset("preset", "hysteresis"), h_p=nominal.h_p,
                                 area=nominal.area)


class LawParams:
    """What the parameter dataclasses of the control laws share: ``with_`` and ``to_c``.

    A subclass names its C struct in ``_c_type``; its ``mrc`` field (None: no fhat) sets
    the struct's ``use_fhat``.
    """

    _c_type = ""

    def with_(self, **changes: Any) -> Self:
        """A copy with some fields changed (e.g. ``with_(mrc=None)`` for no fhat)."""
        return replace(self, **changes)  # type: ignore[type-var]

    def to_c(self, ffi) -> Any:
        """The ``pz_<kind>_params_t *`` for ``ffi`` (:func:`piezoctl.cstruct.pack`)."""
        return pack(ffi, self._c_type, self, use_fhat=self.mrc is not None)  # type: ignore[attr-defined]


@dataclass(frozen=True)
class SlidingModeParams(LawParams):
    """The leading fields the ICSMC and the CSMC structs share (what
    :func:`sliding_mode_fields` reads, but ``delta_d`` and ``lam``), in SI units.

    Attributes
    ----------
    Ts : float
        Sample time [s].
    phi_l : float
        Tip mode-shape value of the nominal plant.
    c : tuple of float
        Manifold coefficients (5 for ICSMC, 4 for CSMC).
    cb_bar : float
        ``C^T Bbar = c4 / Lbar``.
    alpha_bar, alpha_sup : tuple of 4 float
        Nominal and sup bounds of alpha.
    delta : tuple of 4 float
        Gains delta_1..4.
    beta_bar, beta_sup : float
        Bounds of beta.
    gamma_bar, gamma_sup, gamma_inf : float
        Bounds of gamma.
    """

    Ts: float
    phi_l: float
    c: tuple[float, ...]
    cb_bar: float
    alpha_bar: tuple[float, float, float, float]
    alpha_sup: tuple[float, float, float, float]
    delta: tuple[float, float, float, float]
    beta_bar: float
    beta_sup: float
    gamma_bar: float
    gamma_sup: float
    gamma_inf: float


@dataclass(frozen=True)
class IcsmcParams(SlidingModeParams):
    """Parameters of the ICSMC law (eqs. 11-13, 22-24), in SI units.

    Attributes mirror ``pz_icsmc_params_t``: the :class:`SlidingModeParams` fields
    (``c`` has 5 entries), then these.
    """

    delta_d: float
    lam: float
    u_limit: float = U_ABS_MAX
    antiwindup: bool = True
    mrc: MrcParams | None = None
    name: str = "icsmc"
    source: str = field(default="", compare=False)

    _c_type = "pz_icsmc_params_t"

    @classmethod
    def from_toml(cls, name_or_path: str | Path, Ts: float) -> IcsmcParams:
        """Load a controller preset (``config/controllers/*.toml``) for sample time ``Ts``."""
        path, root, head, nominal = load_preset(
            name_or_path, "icsmc",
            ["manifold", "bounds", "gains", "hysteresis_estimate", "output"])
        return cls(Ts=Ts, **sliding_mode_fields(root, nominal, 5),
                   mrc=preset_mrc(root, nominal, True),
                   **output_fields(root, antiwindup=True),
                   name=head.string("name", Path(path).stem), source=str(path))



class StepOutput(NamedTuple):
    """One controller step: command ``u`` [V] (finite, saturated) and diagnostics."""

    u: float
    u_unsat: float
    s: float
    z: float
    fhat: float
    status: int


class CController:
    """Common shell of every C controller (``pz_<kind>_init/_reset/_step``): init raises
    ValueError on PZ_FAULT_PARAM; all kinds share the ICSMC input/output structs."""

    _kind = ""

    def __init__(self, params: Any, precision: str = "f64") -> None:
        mod = backend(precision)
        self.ffi, self.lib = mod.ffi, mod.lib
        self.params = params
        self.precision = precision
        k = self._kind
        self._inst = self.ffi.new(f"pz_{k}_t *")
        self._in = self.ffi.new(f"pz_{k}_input_t *")
        self._out = self.ffi.new(f"pz_{k}_output_t *")
        self._c_params = params.to_c(self.ffi)
        self._step = getattr(self.lib, f"pz_{k}_step")
        self._reset = getattr(self.lib, f"pz_{k}_reset")
        status = getattr(self.lib, f"pz_{k}_init")(self._inst, self._c_params)
        if status != self.lib.PZ_OK:
            raise c_rejection(params, f"the {k.upper()} parameters", precision, status)

    def reset(self) -> None:
        """Controller memory (integral / reference limiter, hysteresis) back to the start."""
        self._reset(self._inst)

    def step(self, x: Sequence[float], r: float) -> StepOutput:
        """One control period for state ``x = [q, dq/dt, Q, dQ/dt]`` and reference ``r``."""
        i, o = self._in, self._out
        i.x[0], i.x[1], i.x[2], i.x[3] = x[0], x[1], x[2], x[3]
        i.r = r
        self._step(self._inst, i, o)
        return StepOutput(o.u, o.u_unsat, o.s, o.z, o.fhat, o.status)


class Icsmc(CController):
    """The C ICSMC controller.

    Parameters
    ----------
    params : IcsmcParams
    precision : {"f64", "f32"}
        Which build of ``controller_c`` to call.

    Raises
    ------
    ValueError
        When the C side rejects the parameters (``PZ_FAULT_PARAM``).
    """

    _kind = "icsmc"


class MrcEstimator:
    """The C MRC estimator on its own (``pz_mrc_*``)."""

    def __init__(self, params: MrcParams, precision: str = "f64") -> None:
        mod = backend(precision)
        self.ffi, self.lib = mod.ffi, mod.lib
        self._inst = self.ffi.new("pz_mrc_t *")
        self._c_params = params.to_c(self.ffi)
        status = self.lib.pz_mrc_init(self._inst, self._c_params)
        if status != self.lib.PZ_OK:
            raise c_rejection(params, "the MRC parameters", precision, status)

    def reset(self) -> None:
        """Sliders back to the virgin state."""
        self.lib.pz_mrc_reset(self._inst)

    def _call(self, fn: Any, charge: float) -> float:
        f = self.ffi.new("pz_real *")
        fn(self._inst, charge, f)  # a non-finite charge gives 0 V, memory untouched
        return float(f[0])

    def update(self, charge: float) -> float:
        """f(Q) [V] for charge ``Q`` [C]; advances the slider memory."""
        return self._call(self.lib.pz_mrc_update, charge)

    def peek(self, charge: float) -> float:
        """f(Q) [V] for charge ``Q`` [C] without changing the memory."""
        return self._call(self.lib.pz_mrc_peek, charge)

    def run(self, charges: Sequence[float]) -> list[float]:
        """:meth:`update` for each charge in turn."""
        return [self.update(q) for q in charges]


class Controller(Protocol):
    """What the loop runners need of a controller (ICSMC, CSMC, IVSC, LQR, ...)."""

    params: Any  # has .u_limit [V] and .Ts [s]

    def step(self, x: Sequence[float], r: float) -> StepOutput:
        """One control period: state ``x`` (SI) and reference ``r`` [m] -> command."""

    def reset(self) -> None:
        """Controller memory back to the start."""


#: kind -> factory(path, Ts, precision, overrides) -> Controller
ControllerFactory = Callable[[Path, float, str, Mapping[str, Any]], Controller]

#: The controller kinds: ``[controller] kind`` -> ``"module:factory"``, imported when a preset
#: of that kind is loaded (no module registers anything by being imported).
CONTROLLER_KINDS: dict[str, str] = {
    "icsmc": "piezoctl.controller:_icsmc_factory",
    "icsmc_ff": "piezoctl.controller_ff:_icsmc_ff_factory",
    "csmc": "piezoctl.baselines:_csmc_factory",
    "ivsc": "piezoctl.baselines:_ivsc_factory",
    "lqr": "piezoctl.baselines:_lqr_factory",
    "open_loop": "piezoctl.open_loop:factory",
}
_EXTRA_KINDS: dict[str, ControllerFactory] = {}


def register_controller(kind: str, factory: ControllerFactory) -> None:
    """Add a controller kind at run time (beside the table :data:`CONTROLLER_KINDS`).

    Parameters
    ----------
    kind : str
        The ``[controller] kind`` it loads.
    factory : callable
        ``factory(path, Ts, precision, overrides) -> Controller``.
    """
    _EXTRA_KINDS[kind] = factory


def controller_factory(kind: str) -> ControllerFactory:
    """The factory of a controller kind (its module imported on first use).

    Parameters
    ----------
    kind : str
        A key of :data:`CONTROLLER_KINDS` or a kind given to :func:`register_controller`.

    Returns
    -------
    callable
        ``factory(path, Ts, precision, overrides) -> Controller``.
    """
    if kind in _EXTRA_KINDS:
        return _EXTRA_KINDS[kind]
    import importlib

    module, name = CONTROLLER_KINDS[kind].split(":")
    return getattr(importlib.import_module(module), name)


def apply_overrides(params: Any, ov: Mapping[str, Any], has_integral: bool) -> Any:
    """An experiment's ``controller_overrides`` (use_fhat, antiwindup, u_limit)."""
    if ov.get("use_fhat") is False:
        params = params.with_(mrc=None)
    if has_integral and "antiwindup" in ov:
        params = params.with_(antiwindup=bool(ov["antiwindup"]))
    if "u_limit" in ov:
        params = params.with_(u_limit=float(ov["u_limit"]))
    return params


def _icsmc_factory(path: Path, Ts: float, precision: str, ov: Mapping[str, Any]) -> Icsmc:
    return Icsmc(apply_overrides(IcsmcParams.from_toml(path, Ts=Ts), ov, True), precision)



def controller_kind(name_or_path: str | Path) -> tuple[Path, str]:
    """The resolved file of a controller preset and its ``[controller] kind``."""
    path = resolve_preset("controllers", name_or_path)
    head = Table(load_toml(path), path).sub("controller")
    return path, head.choice("kind", sorted({*CONTROLLER_KINDS, *_EXTRA_KINDS}))


#: Fields of a controller's optional ``[checked]`` table (written by ``piezoctl design``).
DESIGN_FIELDS = ("rate_hz", "box", "box_rel", "plant", "worst_spectral_radius", "verdict",
                 "auto")


def _check_design_table(root: Table) -> Table:
    d = root.sub("checked", required=False)
    d.reject_unknown(DESIGN_FIELDS)
    if d.has("rate_hz"):
        d.number("rate_hz", positive=True)
    if d.has("worst_spectral_radius"):
        d.number("worst_spectral_radius", nonnegative=True)
    return d


def design_record(name_or_path: str | Path) -> dict[str, Any]:
    """The ``[checked]`` table of a controller preset: the rate [Hz] and the uncertainty box
    it was designed and checked for by ``piezoctl design`` (empty when it has none).

    Parameters
    ----------
    name_or_path : str or Path
        Controller preset name or TOML file.

    Returns
    -------
    dict
        E.g. ``{"rate_hz": 10000.0, "box_rel": 0.1, "plant": "paper", ...}``.
    """
    path = resolve_preset("controllers", name_or_path)
    root = Table(load_toml(path), path)
    _check_design_table(root)
    return dict(root.data.get("checked", {}))


def load_controller(name_or_path: str | Path, Ts: float, precision: str = "f64",
                    overrides: Mapping[str, Any] | None = None) -> Controller:
    """Any controller preset, by its ``[controller] kind``.

    ``overrides`` (``use_fhat``, ``antiwindup``, ``u_limit``) are applied where the kind
    has them.
    """
    path, kind = controller_kind(name_or_path)
    return controller_factory(kind)(path, Ts, precision, overrides or {})


def _representable(v: float, precision: str) -> bool:
    from piezoctl_core.config import F32_MAX, F32_MIN_NORMAL

    if not math.isfinite(v):
        return False
    return precision != "f32" or v == 0 or F32_MIN_NORMAL <= abs(v) <= F32_MAX


def _first_unrepresentable(obj: Any, precision: str, prefix: str = "") -> str | None:
    """Dotted name of the first number in a parameter dataclass (tuples, nested
    dataclasses and arrays included) that the C build of ``precision`` cannot hold."""
    import dataclasses

    import numpy as np

    if dataclasses.is_dataclass(obj):
        for f in dataclasses.fields(obj):
            if f.name in ("name", "source"):
                continue
            found = _first_unrepresentable(getattr(obj, f.name), precision, f"{prefix}{f.name}")
            if found:
                return found
        return None
    if isinstance(obj, np.ndarray):
        obj = obj.ravel().tolist()
    if isinstance(obj, (tuple, list)):
        for i, v in enumerate(obj):
            found = _first_unrepresentable(v, precision, f"{prefix}[{i}]")
            if found:
                return found
        return None
    if isinstance(obj, (int, float)) and not isinstance(obj, bool):
        return None if _representable(float(obj), precision) else prefix
    return None


def c_rejection(params: Any, what: str, precision: str, status: int) -> ConfigError:
    """The error for parameters ``controller_c``'s init refused (``PZ_FAULT_PARAM``).

    It names the parameter file (``params.source``) and, where one is to blame, the first
    value the ``precision`` build cannot represent (a float32 overflow of a derived value
    such as ``cb_bar = c4 / L``).

    Parameters
    ----------
    params : dataclass
        The parameters handed to init (their ``source`` is the file they came from).
    what : str
        E.g. ``"the ICSMC parameters"``.
    precision : {"f64", "f32"}
    status : int
        The init's status word.

    Returns
    -------
    ConfigError
    """
    source = getattr(params, "source", "") or "<parameters>"
    bad = _first_unrepresentable(params, precision)
    build = "float32" if precision == "f32" else "double"
    if bad:
        return ConfigError(source, None, f"controller_c ({build}) rejected {what}: "
                           f"the derived value {bad} is out of its range")
    return ConfigError(source, None, f"controller_c ({build}) rejected {what} "
                       f"(status 0x{status:04x}: {', '.join(describe_status(status))})")


def finite_or_raise(name: str, value: float) -> float:
    """``value`` if finite, else a :class:`ConfigError` naming the argument."""
    if not math.isfinite(value):
        raise ConfigError("<arguments>", name, f"must be finite, got {value!r}")
    return value
