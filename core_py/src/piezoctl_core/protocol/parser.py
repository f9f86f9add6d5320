"""Read and validate ``config/protocol/piezoctl_protocol.toml`` into a
:class:`~piezoctl_core.protocol.schema.Protocol` (cached per file and modification time).
"""

from __future__ import annotations

import math
import struct
import tomllib
from collections.abc import Mapping
from functools import lru_cache
from pathlib import Path
from typing import Any

from .codec import FIELD_TYPES, ProtocolError
from .schema import CanFrameLayout, CanSignal, ErrorCode, Field, Message, Param, Protocol, StatusBit

__all__ = ["default_protocol_path", "load_protocol"]


def default_protocol_path() -> Path:
    """``config/protocol/piezoctl_protocol.toml`` of the repository (``PIEZOCTL_CONFIG``
    overrides the config directory)."""
    from piezoctl_core.config import config_dir

    return config_dir() / "protocol" / "piezoctl_protocol.toml"


def _req(d: Mapping[str, Any], key: str, where: str) -> Any:
    if key not in d:
        raise ProtocolError(f"{where}: missing key {key!r}")
    return d[key]


def _ident(name: Any, where: str) -> str:
    if not isinstance(name, str) or not name.isidentifier():
        raise ProtocolError(f"{where}: {name!r} is not an identifier")
    return name


def _parse(data: Mapping[str, Any], path: Path) -> Protocol:
    where = str(path)
    proto = _req(data, "protocol", where)
    version = int(_req(proto, "version", "[protocol]"))
    if not 0 <= version <= 255:
        raise ProtocolError("[protocol].version must fit u8")
    framing = _req(data, "framing", where)
    crc = str(_req(framing, "crc", "[framing]"))
    if crc != "CRC-16/CCITT-FALSE":
        raise ProtocolError(f"[framing].crc: only CRC-16/CCITT-FALSE is implemented, not {crc}")
    if int(framing.get("delimiter", 0)) != 0:
        raise ProtocolError("[framing].delimiter must be 0x00 (COBS)")
    max_payload = int(_req(framing, "max_payload", "[framing]"))
    if not 1 <= max_payload <= 253:
        raise ProtocolError("[framing].max_payload must be 1..253 (len is u8, one COBS block)")
    watchdog_ms = int(_req(_req(data, "watchdog", where), "default_ms", "[watchdog]"))
    if not 1 <= watchdog_ms <= 1000:
        raise ProtocolError("[watchdog].default_ms must be 1..1000")
    can = _req(data, "can", where)
    node_bits = int(_req(can, "node_bits", "[can]"))
    id_bits = int(_req(can, "can_id_bits", "[can]"))
    seq_bits = int(_req(can, "seq_bits", "[can]"))
    if node_bits + id_bits != 11:
        raise ProtocolError("[can]: node_bits + can_id_bits must be 11 (standard identifier)")
    if not 1 <= seq_bits <= 16:
        raise ProtocolError("[can].seq_bits must be 1..16")

    nodes = {_ident(k, "[nodes]"): int(v) for k, v in _req(data, "nodes", where).items()}
    for k, v in nodes.items():
        if not 0 <= v < (1 << node_bits):
            raise ProtocolError(f"[nodes].{k} = {v} does not fit {node_bits} bits")
    if len(set(nodes.values())) != len(nodes):
        raise ProtocolError("[nodes]: duplicate node ids")

    bits = []
    for i, b in enumerate(_req(data, "status_bits", where)):
        w = f"status_bits[{i}]"
        v = int(_req(b, "value", w))
        if v <= 0 or v & (v - 1) or v > 0xFFFF:
            raise ProtocolError(f"{w}: {v:#x} is not a single bit of a u16")
        bits.append(StatusBit(_ident(_req(b, "name", w), w), v, str(b.get("doc", "")),
                              bool(b.get("in_pz_types", False))))
    _unique([b.name for b in bits], "status_bits names")
    _unique([b.value for b in bits], "status_bits values")

    errors = []
    for i, e in enumerate(_req(data, "errors", where)):
        w = f"errors[{i}]"
        c = int(_req(e, "code", w))
        if not 0 <= c <= 255:
            raise ProtocolError(f"{w}: code must fit u8")
        errors.append(ErrorCode(_ident(_req(e, "name", w), w), c, str(e.get("doc", ""))))
    _unique([e.name for e in errors], "error names")
    _unique([e.code for e in errors], "error codes")
    for need in ("OK", "BAD_CRC", "BAD_LENGTH", "UNKNOWN_MSG", "OVERLONG", "GARBAGE"):
        if need not in {e.name for e in errors}:
            raise ProtocolError(f"errors: {need} is required by the frame decoder")

    params = []
    for i, p in enumerate(data.get("params", [])):
        w = f"params[{i}]"
        pid = int(_req(p, "id", w))
        if not 0 <= pid <= 0xFFFF:
            raise ProtocolError(f"{w}: id must fit u16")
        params.append(Param(_ident(_req(p, "name", w), w), pid, str(p.get("unit", "")),
                            str(p.get("doc", "")), bool(p.get("read_only", False))))
    _unique([p.name for p in params], "param names")
    _unique([p.id for p in params], "param ids")

    messages = []
    can_ids_seen: dict[int, str] = {}
    for i, m in enumerate(_req(data, "messages", where)):
        messages.append(_parse_message(m, i, nodes, id_bits, seq_bits, max_payload, can_ids_seen))
    _unique([m.name for m in messages], "message names")
    _unique([m.id for m in messages], "message ids")
    messages.sort(key=lambda m: m.id)
    return Protocol(
        version=version, name=str(proto.get("name", "piezoctl")), crc=crc, nodes=nodes,
        status_bits=tuple(bits), errors=tuple(errors), params=tuple(params),
        watchdog_ms=watchdog_ms, max_payload=max_payload,
        can_bitrate=int(can.get("bitrate", 1_000_000)), can_node_bits=node_bits,
        can_seq_bits=seq_bits, messages=tuple(messages), path=path,
    )


def _unique(items: list[Any], what: str) -> None:
    seen = set()
    for x in items:
        if x in seen:
            raise ProtocolError(f"duplicate {what}: {x!r}")
        seen.add(x)


def _parse_message(m: Mapping[str, Any], i: int, nodes: dict[str, int], id_bits: int,
                   seq_bits: int, max_payload: int, can_ids_seen: dict[int, str]) -> Message:
    w = f"messages[{i}]"
    name = _ident(_req(m, "name", w), w)
    w = f"message {name}"
    mid = int(_req(m, "id", w))
    if not 0 < mid <= 0xFF:
        raise ProtocolError(f"{w}: id must be 1..255")
    links = tuple(m.get("links", ["serial", "can"]))
    if not set(links) <= {"serial", "can"} or "serial" not in links:
        raise ProtocolError(f"{w}: links must be ['serial'] or ['serial', 'can']")
    senders = tuple(m.get("senders", []))
    receivers = tuple(m.get("receivers", []))
    for n in senders + receivers:
        if n not in nodes or n == "broadcast" and n in senders:
            raise ProtocolError(f"{w}: unknown node {n!r}")
    if not senders:
        raise ProtocolError(f"{w}: no senders")
    has_can = "can" in links
    can_ids = tuple(int(c) for c in m.get("can_ids", [])) if has_can else ()
    if has_can and not can_ids:
        raise ProtocolError(f"{w}: a CAN message needs can_ids")
    if not has_can and "can_ids" in m:
        raise ProtocolError(f"{w}: serial-only message with can_ids")
    for c in can_ids:
        if not 0 < c < (1 << id_bits):
            raise ProtocolError(f"{w}: CAN id {c:#x} does not fit {id_bits} bits (0 reserved)")
        if c in can_ids_seen:
            raise ProtocolError(f"{w}: CAN id {c:#x} already used by {can_ids_seen[c]}")
        can_ids_seen[c] = name
    if has_can and can_ids[0] != mid:
        raise ProtocolError(f"{w}: the first CAN id must equal the message id")

    fields: list[Field] = []
    fmt = "<"
    offset = 0
    next_bit = [seq_bits] * len(can_ids)
    frame_signals: list[list[CanSignal]] = [
        [CanSignal("seq", k, 0, seq_bits)] for k in range(len(can_ids))
    ]
    for j, f in enumerate(_req(m, "fields", w)):
        fw = f"{w}.fields[{j}]"
        fname = _ident(_req(f, "name", fw), fw)
        if fname == "seq":
            raise ProtocolError(f"{fw}: 'seq' is reserved (frame header / CAN seq signal)")
        ftype = str(_req(f, "type", fw))
        if ftype not in FIELD_TYPES:
            raise ProtocolError(f"{fw}: type {ftype!r} not in {sorted(FIELD_TYPES)}")
        unit = str(f.get("unit", ""))
        sig = None
        if has_can:
            c = f.get("can")
            if not isinstance(c, Mapping):
                raise ProtocolError(f"{fw}: a CAN message needs a can = {{...}} signal per field")
            k = int(c.get("frame", 0))
            if not 0 <= k < len(can_ids):
                raise ProtocolError(f"{fw}: can.frame {k} not in can_ids")
            is_float = bool(c.get("float", False))
            if is_float:
                if ftype != "f32":
                    raise ProtocolError(f"{fw}: can.float needs an f32 field")
                nbits, scale, off, signed = 32, 1.0, 0.0, True
            else:
                nbits = int(_req(c, "bits", fw + ".can"))
                scale = float(c.get("scale", 1.0))
                off = float(c.get("offset", 0.0))
                tlim = FIELD_TYPES[ftype][2]
                signed = bool(c.get("signed", tlim is not None and tlim < 0))
                if not 1 <= nbits <= 32:
                    raise ProtocolError(f"{fw}: can.bits must be 1..32")
                if not (scale > 0 and math.isfinite(scale) and math.isfinite(off)):
                    raise ProtocolError(f"{fw}: can.scale must be > 0 and finite")
                if ftype != "f32" and (scale != 1.0 or off != 0.0):
                    raise ProtocolError(f"{fw}: integer fields are unscaled on CAN")
            sig = CanSignal(fname, k, next_bit[k], nbits, scale, off, signed, is_float, unit)
            next_bit[k] += nbits
            if next_bit[k] > 64:
                raise ProtocolError(f"{w}: CAN frame {k} needs {next_bit[k]} bits (> 64)")
            frame_signals[k].append(sig)
        elif "can" in f:
            raise ProtocolError(f"{fw}: serial-only message with a can signal")
        fields.append(Field(fname, ftype, unit, str(f.get("doc", "")), offset, sig))
        fmt += FIELD_TYPES[ftype][0]
        offset += FIELD_TYPES[ftype][1]
    _unique([f.name for f in fields], f"{w} field names")
    if offset > max_payload:
        raise ProtocolError(f"{w}: payload {offset} B exceeds max_payload {max_payload}")
    frames = tuple(
        CanFrameLayout(k, can_ids[k], (next_bit[k] + 7) // 8, tuple(frame_signals[k]))
        for k in range(len(can_ids))
    )
    for fr in frames:
        if len(fr.signals) == 1:
            raise ProtocolError(f"{w}: CAN frame {fr.index} carries no field")
    return Message(name, mid, str(m.get("doc", "")), senders, receivers, links, tuple(fields),
                   frames, struct.Struct(fmt))


@lru_cache(maxsize=8)
def _load_cached(path: Path, mtime_ns: int) -> Protocol:
    with open(path, "rb") as fh:
        try:
            data = tomllib.load(fh)
        except tomllib.TOMLDecodeError as exc:
            raise ProtocolError(f"{path}: {exc}") from exc
    return _parse(data, path)


def load_protocol(path: str | Path | None = None) -> Protocol:
    """Load and validate the protocol definition.

    Parameters
    ----------
    path : str or Path, optional
        The TOML file; default :func:`default_protocol_path`.

    Returns
    -------
    Protocol
        Cached per file and modification time.

    Raises
    ------
    ProtocolError
        An invalid definition (the message names the offending table / key).
    """
    global _DEFAULT
    if path is None:
        # the hot path (every encode/decode): resolve the default file once per process
        if _DEFAULT is None:
            p = default_protocol_path().resolve()
            _DEFAULT = _load_cached(p, p.stat().st_mtime_ns)
        return _DEFAULT
    p = Path(path).resolve()
    return _load_cached(p, p.stat().st_mtime_ns)


_DEFAULT: Protocol | None = None

