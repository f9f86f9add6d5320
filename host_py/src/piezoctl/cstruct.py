"""Fill a C parameter struct from a Python parameter object, by the struct's own field list.

Every ``to_c`` of the parameter classes is one call of :func:`pack`: it walks the fields
cffi reports for the C type (``ffi.typeof(ctype).fields``, i.e. the declarations in
``host_py/cdef`` checked against the real headers by the API-mode build), takes each value
from the attribute of the same name, and refuses a C field nothing provides. A field added
to or reordered in a header is therefore either filled by name or an error, never a
silently shifted value.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

__all__ = ["C_FIELD_ALIASES", "pack"]

#: Python attribute names of C fields whose C name is a Python keyword.
C_FIELD_ALIASES: dict[str, str] = {"lambda": "lam"}


def pack(ffi: Any, ctype: str, source: Any, **computed: Any) -> Any:
    """A new ``ctype *`` with every field taken from ``source`` or ``computed``.

    Parameters
    ----------
    ffi : cffi.FFI
        The ffi of the build the struct is for (``f64`` or ``f32``).
    ctype : str
        The C struct type, e.g. ``"pz_icsmc_params_t"``.
    source : object
        Provides each field as the attribute of the same name (``lambda`` as ``lam``):
        a number, a bool (stored as 0/1), a sequence (nested for 2-D arrays) or, for a
        struct field, an object with ``to_c(ffi)``, a cdata pointer, None (left zero) or
        any object that has the nested struct's fields as attributes (filled by name).
    **computed
        Values that are not attributes of ``source`` (``use_fhat=1``), by C field name.

    Returns
    -------
    cdata
        ``ctype *``, owned by the returned object.

    Raises
    ------
    AttributeError
        A C field that neither ``source`` nor ``computed`` provides.
    ValueError
        A sequence longer than its C array.
    """
    p = ffi.new(f"{ctype} *")
    _fill(ffi, p[0], ffi.typeof(ctype), source, computed, ctype)
    return p


def _fill(ffi: Any, target: Any, ctype: Any, source: Any, computed: Mapping[str, Any],
          where: str) -> None:
    for name, fld in ctype.fields:
        if name in computed:
            value = computed[name]
        else:
            attr = C_FIELD_ALIASES.get(name, name)
            if not hasattr(source, attr):
                raise AttributeError(f"{type(source).__name__} provides no {attr!r} for the C "
                                     f"field {where}.{name}")
            value = getattr(source, attr)
        t = fld.type
        if t.kind == "struct":
            if value is None:
                continue
            if hasattr(value, "to_c"):
                value = value.to_c(ffi)
            if isinstance(value, ffi.CData):
                setattr(target, name, value[0])
            elif isinstance(value, (Mapping, list, tuple)):
                setattr(target, name, value)  # a cffi initializer
            else:  # an object with the nested struct's fields as attributes
                _fill(ffi, getattr(target, name), fld.type, value, {}, f"{where}.{name}")
        elif t.kind == "array":
            _fill_array(getattr(target, name), t, value, f"{where}.{name}")
        else:
            setattr(target, name, _scalar(t, value))


def _fill_array(target: Any, t: Any, values: Any, where: str) -> None:
    values = list(values)
    if len(values) > t.length:
        raise ValueError(f"{where}: {len(values)} values for a C array of {t.length}")
    for i, v in enumerate(values):
        if t.item.kind == "array":
            _fill_array(target[i], t.item, v, f"{where}[{i}]")
        else:
            target[i] = _scalar(t.item, v)


def _scalar(t: Any, value: Any) -> Any:
    if t.cname in ("float", "double"):
        return float(value)
    return int(value)
