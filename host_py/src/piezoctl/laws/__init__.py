"""The control laws of the host: one registry of the law kinds.

:data:`LAWS` is the one table of ``[controller] kind`` names: each :class:`Law` names the
module of its controller class, from which the parameter class (``_params_cls``), the C
parameter type (``_c_type``, the ``pz_<kind>_params_t`` of ``controller_c``) and the preset
reader (``from_toml``) follow. Nothing registers itself by being imported: the module is
imported when a preset of its kind is loaded. The C side's table is
``controller_c/include/pz/pz_laws.h`` (``PZ_LAWS``); the engines reach a law's C step only
through it (:func:`c_kind`).

Adding a law: a C file and its header (``pz_<kind>.c``, ``pz/pz_<kind>.h``, one line in
``PZ_LAWS``), ``host_py/cdef/<nn>_<kind>.cdef``, a module ``piezoctl.laws.<kind>`` with
its parameter and controller classes, one line in :data:`LAWS`, a preset
``config/controllers/<kind>_*.toml`` and its tests.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from piezoctl_core.config import ConfigError

__all__ = ["LAWS", "Law", "c_kind", "law"]


@dataclass(frozen=True)
class Law:
    """One law kind of the registry.

    Parameters
    ----------
    module : str
        The module of its controller class, e.g. ``"piezoctl.laws.pid"``.
    controller : str
        The controller class (a :class:`piezoctl.laws.controller.CController` names its kind in
        ``_kind`` and its parameter class in ``_params_cls``), or ``"factory"`` for a
        module-level ``factory(path, Ts, precision, overrides)`` (``open_loop``, no C law).
    """

    module: str
    controller: str

    def _attr(self) -> Any:
        return getattr(importlib.import_module(self.module), self.controller)

    @property
    def factory(self) -> Any:
        """``factory(path, Ts, precision, overrides) -> Controller`` of the kind."""
        obj = self._attr()
        return obj if self.controller == "factory" else obj.from_preset

    @property
    def params_cls(self) -> type | None:
        """The kind's parameter class (None for a kind without a C law)."""
        return None if self.controller == "factory" else self._attr()._params_cls

    @property
    def c_type(self) -> str | None:
        """The C parameter struct, ``pz_<kind>_params_t`` (None without a C law)."""
        cls = self.params_cls
        return None if cls is None else cls._c_type

    def read_preset(self, path: str | Path, Ts: float, use_fhat: bool | None = None) -> Any:
        """The kind's parameters from a preset file (the parameter class's ``from_toml``).

        Parameters
        ----------
        path : str or Path
            Preset name or file.
        Ts : float
            Control period [s].
        use_fhat : bool, optional
            Override of the preset's hysteresis estimate switch.
        """
        cls = self.params_cls
        if cls is None:
            raise ConfigError(str(path), "controller.kind",
                              f"{self.module}: a kind without a C law has no parameter preset")
        return cls.from_toml(path, Ts, use_fhat)


#: ``[controller] kind`` -> its :class:`Law` (the one table of the host's law kinds).
LAWS: dict[str, Law] = {
    "icsmc": Law("piezoctl.laws.controller", "Icsmc"),
    "icsmc_ff": Law("piezoctl.laws.icsmc_ff", "IcsmcFf"),
    "csmc": Law("piezoctl.laws.baselines", "Csmc"),
    "ivsc": Law("piezoctl.laws.baselines", "Ivsc"),
    "lqr": Law("piezoctl.laws.baselines", "Lqr"),
    "pid": Law("piezoctl.laws.pid", "Pid"),
    "open_loop": Law("piezoctl.open_loop", "factory"),
}


def law(kind: str) -> Law:
    """The registry's entry of ``kind``.

    Parameters
    ----------
    kind : str
        A ``[controller] kind``.

    Raises
    ------
    ConfigError
        One line naming the kind and the known ones.
    """
    try:
        return LAWS[kind]
    except KeyError:
        raise ConfigError("<law table>", "controller.kind",
                          f"{kind!r} is not in the law table piezoctl.laws.LAWS "
                          f"(known: {', '.join(sorted(LAWS))})") from None


def c_kind(ctrl: Any, lib: Any) -> int | None:
    """The ``PZ_LAW_*`` id of the C law table (``pz/pz_laws.h``) a controller steps with.

    Parameters
    ----------
    ctrl : Controller
        A C controller (its ``_kind``), or the open loop.
    lib : cffi library
        A build of ``controller_c`` (both precisions have the same table).

    Returns
    -------
    int or None
        The id; ``PZ_LAW_NONE`` for the open loop; None for a controller with no C law.
    """
    kind = getattr(ctrl, "_kind", None)
    if isinstance(kind, str) and kind:
        k = int(lib.pz_law_kind(kind.encode()))
        return k if k != int(lib.PZ_LAW_NONE) else None
    if type(ctrl).__name__ == "OpenLoop":
        return int(lib.PZ_LAW_NONE)
    return None
