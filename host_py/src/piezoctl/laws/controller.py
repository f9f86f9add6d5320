"""Thin Python classes over the C controllers in ``controller_c`` (cffi, API mode).

No control math lives here: parameters are validated and packed into the C structs,
and every step runs in C. ``precision="f64"`` uses the double build of the same
sources, ``"f32"`` the float build that runs on the MCU.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple, Protocol, Self

from piezoctl_core.config import ConfigError, Table, load_toml, resolve_preset

from piezoctl import _pz_f32, _pz_f64
from piezoctl.laws import LAWS, law
from piezoctl.laws.presets import (
    DESIGN_FIELDS,
    MRC_MAX_ELEMENTS,
    U_ABS_MAX,
    LawParams,
    MrcParams,
    SlidingModeParams,
    design_record,
    load_preset,
    manifold_c,
    output_fields,
    preset_mrc,
    sliding_mode_fields,
)

__all__ = [
    "CONTROLLER_KINDS", "DESIGN_FIELDS", "FAULT_MASK", "MRC_MAX_ELEMENTS", "STATUS_BITS",
    "U_ABS_MAX", "CController", "Controller", "ControllerFactory", "Icsmc", "IcsmcParams",
    "LawParams", "MrcEstimator", "MrcParams", "SlidingModeParams", "StepOutput",
    "apply_overrides", "backend", "c_rejection", "controller_factory", "controller_kind",
    "describe_status", "design_record", "finite_or_raise", "load_controller", "load_preset",
    "manifold_c", "output_fields", "preset_mrc", "register_controller", "sliding_mode_fields",
]

_BACKENDS = {"f64": _pz_f64, "f32": _pz_f32}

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
class IcsmcParams(SlidingModeParams):
    """Parameters of the ICSMC law (eqs. 11-13, 22-24), in SI units.

    Attributes mirror ``pz_icsmc_params_t``: the :class:`SlidingModeParams` fields
    (``c`` has 5 entries), ``delta_d``, ``lam``, ``antiwindup`` and the
    :class:`LawParams` fields. :meth:`~LawParams.from_toml` loads a preset
    (``config/controllers/*.toml``).
    """

    delta_d: float
    lam: float
    antiwindup: bool = True

    _kind = "icsmc"
    _c_type = "pz_icsmc_params_t"


class StepOutput(NamedTuple):
    """One controller step: command ``u`` [V] (finite, saturated) and diagnostics."""

    u: float
    u_unsat: float
    s: float
    z: float
    fhat: float
    status: int


class CController:
    """Common shell of every C controller (``pz_<kind>_init/_reset/_step``); all kinds
    share the ICSMC input/output structs.

    A subclass names the kind in ``_kind`` and its parameter class in ``_params_cls``;
    :meth:`from_preset` is then its factory in :data:`CONTROLLER_KINDS`.

    Parameters
    ----------
    params : LawParams
        The kind's parameters.
    precision : {"f64", "f32"}
        Which build of ``controller_c`` to call.

    Raises
    ------
    ConfigError
        (a ValueError) When the C side rejects the parameters (``PZ_FAULT_PARAM``).
    """

    _kind = ""
    _params_cls: type[LawParams] = LawParams
    #: The filter stage on the command (``[filter]`` of the preset): its sections, or None.
    u_filter: list | None = None
    _filt: Any = None

    @classmethod
    def from_preset(cls, path: Path, Ts: float, precision: str,
                    ov: Mapping[str, Any]) -> Self:
        """The controller of a preset file with an experiment's ``controller_overrides``.

        Parameters
        ----------
        path : Path
            The preset (``config/controllers/*.toml``).
        Ts : float
            Sample time [s].
        precision : {"f64", "f32"}
            Which build of ``controller_c`` to call.
        ov : mapping
            ``use_fhat``, ``antiwindup``, ``u_limit`` (:func:`apply_overrides`).

        Returns
        -------
        CController
            An instance of the class it is called on.
        """
        use_fhat = ov.get("use_fhat")
        params = cls._params_cls.from_toml(path, Ts, None if use_fhat is None else bool(use_fhat))
        ctrl = cls(apply_overrides(params, ov), precision)
        from piezoctl_core.config import Table, load_toml

        from piezoctl.laws.filters import read_filter

        sections = read_filter(Table(load_toml(path), path), Ts)
        if sections:  # the preset's [filter]: the law's filter stage on its command
            ctrl.set_u_filter(sections)
        return ctrl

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
        """Controller memory (integral / reference limiter, hysteresis, filter) back to the
        start."""
        self._reset(self._inst)
        if self._filt is not None:
            self._filt.reset()

    def set_u_filter(self, sections: Sequence[Any] | None) -> None:
        """Put a biquad chain (:mod:`piezoctl.laws.filters`) on the law's command: ``u =
        clip(filter(u_law), u_limit)`` (the C batch engine runs the same stage in C).

        Parameters
        ----------
        sections : sequence of Section or None
            The chain; None or empty: no stage.
        """
        from piezoctl.laws.filters import BiquadChain

        self.u_filter = list(sections) if sections else None
        self._filt = BiquadChain(self.u_filter, self.precision) if self.u_filter else None

    def step(self, x: Sequence[float], r: float) -> StepOutput:
        """One control period for state ``x = [q, dq/dt, Q, dQ/dt]`` and reference ``r``.

        Parameters
        ----------
        x : sequence of float
            State ``[q, dq/dt, Q, dQ/dt]`` [m, m/s, C, A].
        r : float
            Reference [m].
        """
        i, o = self._in, self._out
        i.x[0], i.x[1], i.x[2], i.x[3] = x[0], x[1], x[2], x[3]
        i.r = r
        self._step(self._inst, i, o)
        return self._output(o)

    def _output(self, o: Any) -> StepOutput:
        """The step's output, through the filter stage when there is one (as pz_batch.c's
        stage, in the same precision: u = clip(filter(u_law), u_limit), u_unsat the
        filter's output, its status bits OR'ed in)."""
        if self._filt is not None:
            y, st = self._filt.step(o.u)
            lim = float(self.params.u_limit)
            u = min(max(y, -lim), lim)
            if self.precision == "f32":
                u = float(self.ffi.cast("pz_real", u))
            return StepOutput(u, y, o.s, o.z, o.fhat, o.status | st)
        return StepOutput(o.u, o.u_unsat, o.s, o.z, o.fhat, o.status)


class Icsmc(CController):
    """The C ICSMC controller (``params``: :class:`IcsmcParams`; ``precision`` and the
    error on rejected parameters as :class:`CController`)."""

    _kind = "icsmc"
    _params_cls = IcsmcParams


class MrcEstimator:
    """The C MRC estimator on its own (``pz_mrc_*``).

    Parameters
    ----------
    params : MrcParams
        The estimator's parameters (:meth:`MrcParams.from_preset`).
    precision : {"f64", "f32"}, optional
        The C library build.
    """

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
    """What the loop runners need of a controller (any kind of :data:`piezoctl.laws.LAWS`)."""

    params: Any  # has .u_limit [V] and .Ts [s]

    def step(self, x: Sequence[float], r: float) -> StepOutput:
        """One control period: state ``x`` (SI) and reference ``r`` [m] -> command.

        Parameters
        ----------
        x : sequence of float
            State ``[q, dq/dt, Q, dQ/dt]`` [m, m/s, C, A].
        r : float
            Reference [m].
        """

    def reset(self) -> None:
        """Controller memory back to the start."""


#: kind -> factory(path, Ts, precision, overrides) -> Controller
ControllerFactory = Callable[[Path, float, str, Mapping[str, Any]], Controller]

#: The controller kinds: ``[controller] kind`` -> ``"module:factory"``, read from the one
#: registry :data:`piezoctl.laws.LAWS` (imported when a preset of that kind is loaded; no
#: module registers anything by being imported).
CONTROLLER_KINDS: dict[str, str] = {
    name: f"{entry.module}:{entry.controller}"
          + ("" if entry.controller == "factory" else ".from_preset")
    for name, entry in LAWS.items()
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
    return law(kind).factory


def apply_overrides(params: Any, ov: Mapping[str, Any], has_integral: bool | None = None) -> Any:
    """An experiment's ``controller_overrides`` (use_fhat, antiwindup, u_limit).

    Parameters
    ----------
    params : LawParams
        The preset's parameters.
    ov : mapping
        The overrides; ``antiwindup`` applies where the kind has an integral.
    has_integral : bool, optional
        Whether it has (default: whether ``params`` has an ``antiwindup`` field).

    Returns
    -------
    LawParams
    """
    if has_integral is None:
        has_integral = hasattr(params, "antiwindup")
    if ov.get("use_fhat") is False:
        params = params.with_(mrc=None)
    if has_integral and "antiwindup" in ov:
        params = params.with_(antiwindup=bool(ov["antiwindup"]))
    if "u_limit" in ov:
        params = params.with_(u_limit=float(ov["u_limit"]))
    return params


def controller_kind(name_or_path: str | Path) -> tuple[Path, str]:
    """The resolved file of a controller preset and its ``[controller] kind``."""
    path = resolve_preset("controllers", name_or_path)
    head = Table(load_toml(path), path).sub("controller")
    return path, head.choice("kind", sorted({*CONTROLLER_KINDS, *_EXTRA_KINDS}))


#: Fields of a controller's optional ``[checked]`` table (written by ``piezoctl design``).


def load_controller(name_or_path: str | Path, Ts: float, precision: str = "f64",
                    overrides: Mapping[str, Any] | None = None) -> Controller:
    """Any controller preset, by its ``[controller] kind``.

    ``overrides`` (``use_fhat``, ``antiwindup``, ``u_limit``) are applied where the kind
    has them.

    Parameters
    ----------
    name_or_path : str or Path
        Controller preset name (``config/controllers/``) or TOML file.
    Ts : float
        Control period [s] the law is discretized at.
    precision : {"f64", "f32"}, optional
        The C library the law runs in.
    overrides : mapping, optional
        ``use_fhat``, ``antiwindup``, ``u_limit`` [V], ... (an experiment's
        ``controller_overrides``), applied where the kind has them.
    """
    path, kind = controller_kind(name_or_path)
    if kind != "open_loop" and "drive" in (overrides or {}):
        raise ConfigError(path, "controller.drive",
                          f"--set controller.drive.* (experiment.controller_overrides.drive): "
                          f"a kind {kind} controller has no drive (only kind open_loop)")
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
    mod = backend(precision)
    words = mod.ffi.string(mod.lib.pz_status_str(status)).decode()
    return ConfigError(source, None, f"controller_c ({build}) rejected {what} "
                       f"(status 0x{status:04x}: {', '.join(describe_status(status))}: {words})")


def finite_or_raise(name: str, value: float) -> float:
    """``value`` if finite, else a :class:`ConfigError` naming the argument.

    Parameters
    ----------
    name : str
        The argument's name (in the error).
    value : float
        Its value.
    """
    if not math.isfinite(value):
        raise ConfigError("<arguments>", name, f"must be finite, got {value!r}")
    return value
