"""Controller presets (``config/controllers/*.toml``) read into parameter dataclasses.

The TOML side of :mod:`piezoctl.laws.controller`: the helpers every kind's ``from_toml`` uses
(:func:`load_preset`, :func:`manifold_c`, :func:`sliding_mode_fields`,
:func:`output_fields`, :func:`preset_mrc`), the base of the parameter classes
(:class:`LawParams`, whose ``from_toml`` is the one preset reader of every kind, and
:class:`SlidingModeParams`), the MRC estimator's :class:`MrcParams` and a preset's
``[checked]`` record (:func:`design_record`). :mod:`piezoctl.laws.controller` re-exports them.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, ClassVar, Self

from piezoctl_core.config import Table, check_keys, load_toml, resolve_preset
from piezoctl_core.plant import PlantParams

from piezoctl import _pz_f64
from piezoctl.cstruct import pack

__all__ = [
    "DESIGN_FIELDS",
    "HEAD_SCHEMA",
    "HYSTERESIS_SCHEMA",
    "MRC_MAX_ELEMENTS",
    "U_ABS_MAX",
    "LawParams",
    "MrcParams",
    "SlidingModeParams",
    "design_record",
    "load_preset",
    "manifold_c",
    "output_fields",
    "preset_mrc",
    "sliding_mode_fields",
]

U_ABS_MAX = 80.0
MRC_MAX_ELEMENTS = int(_pz_f64.lib.PZ_MRC_MAX_ELEMENTS)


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
        """Read ``config/hysteresis/<name>.toml`` for a patch of thickness ``h_p`` and area ``area``.

        Parameters
        ----------
        name_or_path : str or Path
            Hysteresis preset name (``config/hysteresis/``) or TOML file.
        h_p : float
            Patch thickness [m].
        area : float
            Patch electrode area [m^2].
        """
        path = resolve_preset("hysteresis", name_or_path)
        root = Table(load_toml(path), path)
        t = root.sub("hysteresis")
        t.choice("kind", ["mrc"], "mrc")  # the C estimator is an MRC model
        root.check({"hysteresis": HYSTERESIS_SCHEMA})
        beta = t.numbers("beta", range(0, MRC_MAX_ELEMENTS + 1), positive=True)
        e_rc = t.numbers("e_rc", len(beta), positive=True, allow_inf=True)
        return cls(tuple(beta), tuple(e_rc), t.number("gamma", 0.0), h_p, area)

    def to_c(self, ffi) -> Any:
        """The ``pz_mrc_params_t *`` for ``ffi`` (:func:`piezoctl.cstruct.pack`)."""
        return pack(ffi, "pz_mrc_params_t", self, n_elements=len(self.beta))



#: ``[hysteresis]`` of an MRC hysteresis preset as the C estimator reads it (the
#: emulator's other kinds: :data:`piezoctl_emulator.presets.HYSTERESIS_KINDS`).
HYSTERESIS_SCHEMA: dict[str, Any] = dict.fromkeys(
    ("name", "description", "kind", "beta", "e_rc", "gamma"))
#: ``[controller]`` of a closed-loop preset.
HEAD_SCHEMA: dict[str, Any] = dict.fromkeys(("kind", "name", "description", "nominal_plant"))


def load_preset(name_or_path: str | Path, kind: str,
                tables: Mapping[str, Any]) -> tuple[Path, Table, Table, PlantParams]:
    """Open a controller preset of ``kind``: its file, root table, ``[controller]`` table and
    the nominal plant it names. Every key of every table is checked against ``tables``
    first (:func:`piezoctl_core.config.check_keys`): a typo is refused, never ignored.

    Parameters
    ----------
    name_or_path : str or Path
        Preset name or path.
    kind : str
        The ``[controller] kind`` it must have.
    tables : mapping
        The schema of the tables it may have besides ``[controller]`` and ``[checked]``:
        table name -> its keys (``{"output": {"u_limit": None}}``).

    Returns
    -------
    path, root, head, nominal
    """
    path = resolve_preset("controllers", name_or_path)
    root = Table(load_toml(path), path)
    head = root.sub("controller")
    head.choice("kind", [kind])
    from piezoctl.laws.filters import FILTER_SCHEMA

    root.check({"controller": HEAD_SCHEMA, "checked": dict.fromkeys(DESIGN_FIELDS),
                "filter": FILTER_SCHEMA, **tables})
    _check_design_table(root)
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
    hyst.reject_unknown(ESTIMATE_KEYS)
    on = hyst.boolean("enabled", default_enabled)
    if not (on if enabled is None else enabled):
        return None
    return MrcParams.from_preset(hyst.preset("preset", "hysteresis"), h_p=nominal.h_p,
                                 area=nominal.area)


#: Keys of ``[hysteresis_estimate]`` (controllers and observers).
ESTIMATE_KEYS = ("enabled", "preset")
#: Keys of ``[output]`` (``antiwindup`` only for a kind with an integral).
OUTPUT_KEYS = ("u_limit", "antiwindup")

#: Fields of a controller's optional ``[checked]`` table (written by ``piezoctl design``).
DESIGN_FIELDS = ("rate_hz", "command_delay", "box", "box_rel", "plant",
                 "worst_spectral_radius", "verdict", "auto",
                 # design --bench (issue 20): the bench, loop and observer it was made for,
                 # and its noise gains ([checked.noise])
                 "bench", "loop", "observer", "noise", "chain",
                 # a plant with [modes] (issue 22.3): how many, and the loop with every mode
                 "modes", "worst_modal_spectral_radius")


#: Fields of ``[checked.noise]`` (``piezoctl design --bench``).
NOISE_FIELDS = ("u_rms_V", "du_p99_V", "tip_rms_ratio", "current_rms_A", "limit_u_rms_V")


def _check_design_table(root: Table) -> Table:
    d = root.sub("checked", required=False)
    check_keys(d.data, d.path, dict.fromkeys(DESIGN_FIELDS), d.prefix)
    if d.has("rate_hz"):
        d.number("rate_hz", positive=True)
    if d.has("worst_spectral_radius"):
        d.number("worst_spectral_radius", nonnegative=True)
    if d.has("command_delay"):
        d.integer("command_delay", minimum=0)
    if d.has("modes"):
        d.integer("modes", minimum=1)
    if d.has("worst_modal_spectral_radius"):
        d.number("worst_modal_spectral_radius", nonnegative=True)
    if d.has("plant"):
        d.string("plant")
    if d.has("noise"):  # [checked.noise]: the noise gains design --bench wrote
        n = d.sub("noise")
        check_keys(n.data, n.path, dict.fromkeys(NOISE_FIELDS), n.prefix)
        for k in NOISE_FIELDS:
            if n.has(k):
                n.number(k, nonnegative=True)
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
        E.g. ``{"rate_hz": 10000.0, "box_rel": 0.1, "plant": "paper", ...}``; a ``plant``
        file is relative to the controller file's folder (as ``nominal_plant``), returned
        as that path.
    """
    from piezoctl_core.config import is_path

    path = resolve_preset("controllers", name_or_path)
    root = Table(load_toml(path), path)
    _check_design_table(root)
    rec = dict(root.data.get("checked", {}))
    plant = rec.get("plant")
    if isinstance(plant, str) and is_path(plant) and not Path(plant).is_absolute():
        rec["plant"] = str(Path(path).parent / plant)
    return rec


@dataclass(frozen=True, kw_only=True)
class LawParams:
    """What the parameter dataclasses of the control laws share: the trailing fields, one
    preset reader (:meth:`from_toml`), ``with_`` and ``to_c``.

    A subclass names its ``[controller] kind`` in ``_kind``, its C struct in ``_c_type``,
    the schema of the preset tables it reads besides ``[controller]``,
    ``[hysteresis_estimate]`` and ``[output]`` in ``_tables`` (table -> its keys: any
    other table or key in the file is refused), and reads them in :meth:`_law_fields`. Its ``mrc`` field
    (None: no fhat) sets the struct's ``use_fhat``; a subclass with an ``antiwindup``
    field reads it from ``[output]``.

    Attributes
    ----------
    u_limit : float
        Output limit [V], in (0, 80].
    mrc : MrcParams or None
        The hysteresis estimator (None: no fhat).
    name : str
        The preset's name.
    source : str
        The file it was read from.
    """

    u_limit: float = U_ABS_MAX
    mrc: MrcParams | None = None
    name: str = ""
    source: str = field(default="", compare=False)

    _kind: ClassVar[str] = ""
    _c_type: ClassVar[str] = ""
    _tables: ClassVar[dict[str, Any]] = {}
    #: ``[hysteresis_estimate] enabled`` when the file does not say.
    _fhat_default: ClassVar[bool] = True

    @classmethod
    def from_toml(cls, name_or_path: str | Path, Ts: float,
                  use_fhat: bool | None = None) -> Self:
        """Load a controller preset of this kind for sample time ``Ts``.

        Parameters
        ----------
        name_or_path : str or Path
            Preset name (``config/controllers/<name>.toml``) or path.
        Ts : float
            Sample time [s].
        use_fhat : bool, optional
            Overrides ``[hysteresis_estimate] enabled``.

        Returns
        -------
        LawParams
            An instance of the class it is called on.
        """
        output = OUTPUT_KEYS if hasattr(cls, "antiwindup") else OUTPUT_KEYS[:1]
        path, root, head, nominal = load_preset(
            name_or_path, cls._kind, {**cls._tables, "hysteresis_estimate": dict.fromkeys(
                ESTIMATE_KEYS), "output": dict.fromkeys(output)})
        return cls(Ts=Ts, **cls._law_fields(root, nominal),  # type: ignore[call-arg]
                   **output_fields(root, antiwindup=hasattr(cls, "antiwindup")),
                   mrc=preset_mrc(root, nominal, cls._fhat_default, use_fhat),
                   name=head.string("name", Path(path).stem), source=str(path))

    @classmethod
    def _law_fields(cls, root: Table, nominal: PlantParams) -> dict[str, Any]:
        """The kind's own fields from the preset's root table (``Ts`` and the
        :class:`LawParams` fields aside)."""
        raise NotImplementedError(cls.__name__)

    def with_(self, **changes: Any) -> Self:
        """A copy with some fields changed (e.g. ``with_(mrc=None)`` for no fhat)."""
        return replace(self, **changes)

    def to_c(self, ffi) -> Any:
        """The ``pz_<kind>_params_t *`` for ``ffi`` (:func:`piezoctl.cstruct.pack`)."""
        return pack(ffi, self._c_type, self, use_fhat=self.mrc is not None)


@dataclass(frozen=True)
class SlidingModeParams(LawParams):
    """The leading fields the ICSMC and the CSMC structs share (what
    :func:`sliding_mode_fields` reads, but ``delta_d`` and ``lam``), in SI units; a
    subclass gives the number of manifold coefficients in ``_n_c``.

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

    _tables: ClassVar[dict[str, Any]] = {
        "manifold": {"c": None},
        "bounds": dict.fromkeys(("alpha_bar", "alpha_sup", "beta_bar", "beta_sup", "gamma_bar",
                                 "gamma_sup", "gamma_inf")),
        "gains": dict.fromkeys(("lambda", "delta", "delta_d")),
    }
    _n_c: ClassVar[int] = 5

    @classmethod
    def _law_fields(cls, root: Table, nominal: PlantParams) -> dict[str, Any]:
        return sliding_mode_fields(root, nominal, cls._n_c)
