#!/usr/bin/env python3
# ruff: noqa: E501, UP031  (C / DBC template lines are kept whole for readability)
"""Generate the protocol twins from config/protocol/piezoctl_protocol.toml.

Writes (all committed; tests/protocol/test_generated_up_to_date.py re-runs this with
``--check`` and fails on any byte of difference):

  controller_c/include/pz/pz_protocol.h   ids, sizes, offsets, codes, CAN layout, prototypes
  controller_c/src/pz_protocol.c          payload encode / decode per message
  config/can/piezoctl.dbc                 classic CAN database, written by cantools (dbc_database)
  docs/protocol_tables.md                 the tables of docs/protocol.md

``--vectors`` additionally (re)writes tests/protocol/vectors.json, the test vectors shared
by the Python and the C codec. Do that only when the wire bytes change on purpose.

Usage: python tools/gen_protocol.py [--check] [--vectors] [--root DIR]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "core_py" / "src"))

from gen_protocol_c import (  # noqa: E402,F401  (the C twin; names also read as gen_protocol.X)
    BANNER,
    C_TYPES,
    TOML_REL,
    c_float,
    gen_header,
    gen_source,
    macro,
    num,
    snake,
)
from gen_protocol_vectors import corrupted_streams, gen_vectors, sample_values, words  # noqa: E402,F401
from piezoctl_core.protocol import (  # noqa: E402
    Message,
    Protocol,
    link_capacity,
    load_protocol,
)


# ----------------------------------------------------------------------------------------- DBC
def dbc_node(name: str) -> str:
    return name.upper()


def dbc_message_name(m: Message, frame_index: int, sender: str) -> str:
    part = "" if len(m.can_frames) == 1 else str(frame_index)
    return f"{m.name}{part}_{dbc_node(sender)}"


def dbc_database(p: Protocol):
    """The CAN database of the protocol as a :class:`cantools.database.can.Database`.

    One message per CAN frame and sender (``<Message>[<frame>]_<SENDER>``, arbitration id
    ``(can_id << node_bits) | node id``), the signals in wire order with their scaling,
    range, unit, receivers and comment, the error-code value tables, the ``NodeId`` node
    attribute and the banner as the bus comment.

    Parameters
    ----------
    p : Protocol
        The loaded protocol definition.

    Returns
    -------
    cantools.database.can.Database
        The database :func:`gen_dbc` dumps.
    """
    from collections import OrderedDict

    from cantools.database.can import Bus, Database, Node
    from cantools.database.can import Message as DbcMessage
    from cantools.database.can import Signal as DbcSignal
    from cantools.database.can.formats.dbc import DbcSpecifics
    from cantools.database.can.formats.dbc.dbc_attribute import DbcAttribute
    from cantools.database.can.formats.dbc.dbc_attribute_definition import DbcAttributeDefinition
    from cantools.database.conversion import BaseConversion

    senders_all = [n for n in p.nodes if n != "broadcast"]
    node_id = DbcAttributeDefinition("NodeId", default_value=0, kind="BU_", type_name="INT",
                                     minimum=0, maximum=15)
    nodes = [Node(dbc_node(n), comment=f"node id {p.nodes[n]}",
                  dbc_specifics=DbcSpecifics(attributes=OrderedDict(
                      NodeId=DbcAttribute(p.nodes[n], node_id))))
             for n in senders_all]
    error_choices = {e.code: e.name for e in p.errors}
    messages = []
    for m in p.messages:
        if not m.can_frames:
            continue
        recv = [dbc_node(r) for r in m.receivers if r != "broadcast"] or None
        for sender in m.senders:
            for fr in m.can_frames:
                arb = (fr.can_id << p.can_node_bits) | p.nodes[sender]
                signals = []
                for k, s in enumerate(fr.signals):
                    comment = None
                    if k:
                        res = "" if s.is_float else f" Resolution {num(s.scale)} {s.unit}".rstrip()
                        comment = f"{m.field(s.name).doc}.{res}"
                    choices = error_choices if s.name in ("code", "result") else None
                    signals.append(DbcSignal(
                        s.name, s.start, s.bits, byte_order="little_endian", is_signed=s.signed,
                        conversion=BaseConversion.factory(
                            scale=1 if s.is_float else s.scale, offset=0 if s.is_float else s.offset,
                            choices=choices, is_float=s.is_float),
                        minimum=None if s.is_float else s.phys_min,
                        maximum=None if s.is_float else s.phys_max,
                        unit=s.unit or None, comment=comment, receivers=recv))
                part = f" (frame {fr.index + 1} of {len(m.can_frames)})" if len(m.can_frames) > 1 else ""
                messages.append(DbcMessage(arb, dbc_message_name(m, fr.index, sender), fr.dlc,
                                           signals, comment=f"{m.doc}{part}",
                                           senders=[dbc_node(sender)], sort_signals=None))
    banner = (f"{BANNER} Arbitration id = (can_id << {p.can_node_bits}) | sender node id. "
              f"Every frame starts with seq mod {1 << p.can_seq_bits}.")
    return Database(messages=messages, nodes=nodes, buses=[Bus("", comment=banner)],
                    version=f"piezoctl-protocol-{p.version}", sort_signals=None,
                    dbc_specifics=DbcSpecifics(attribute_definitions=OrderedDict(NodeId=node_id)))


def gen_dbc(p: Protocol) -> str:
    """The DBC text of :func:`dbc_database`, written by cantools (LF line ends, signals in
    wire order)."""
    text = dbc_database(p).as_dbc_string(sort_signals=None)
    return text.replace("\r\n", "\n")


# -------------------------------------------------------------------------------- Markdown
def gen_tables(p: Protocol) -> str:
    L = ["# piezoctl protocol tables", "", f"<!-- {BANNER} -->", "",
         f"Protocol version **{p.version}**, CRC {p.crc}, max payload {p.max_payload} B, "
         f"largest frame on the wire {p.max_encoded_frame + 1} B, "
         f"watchdog default **{p.watchdog_ms} ms**. See [protocol.md](protocol.md).", ""]
    L += ["## Nodes", "", "| node | id |", "|---|---|"]
    L += [f"| {k} | {v} |" for k, v in p.nodes.items()]
    L += ["", "## Messages", "",
          "| id | message | senders -> receivers | links | payload B | framed B | CAN frames (id: dlc) |",
          "|---|---|---|---|---|---|---|"]
    for m in p.messages:
        cf = ", ".join(f"0x{fr.can_id:02X}: {fr.dlc}" for fr in m.can_frames) or "-"
        L.append(f"| 0x{m.id:02X} | {m.name} | {', '.join(m.senders)} -> {', '.join(m.receivers)} "
                 f"| {', '.join(m.links)} | {m.payload_size} | {m.framed_size()} | {cf} |")
    for m in p.messages:
        L += ["", f"### {m.name} (0x{m.id:02X})", "", m.doc, ""]
        L += ["| field | type | unit | offset | CAN frame | start | bits | scale | range (saturation) | description |",
              "|---|---|---|---|---|---|---|---|---|---|"]
        for f in m.fields:
            s = f.can
            if s is None:
                can = "| - | - | - | - | - "
            elif s.is_float:
                can = f"| {s.frame} | {s.start} | 32 | float32 | - "
            else:
                can = (f"| {s.frame} | {s.start} | {s.bits}{'s' if s.signed else 'u'} | {num(s.scale)} "
                       f"| {num(s.phys_min)} .. {num(s.phys_max)} ")
            L.append(f"| {f.name} | {f.type} | {f.unit} | {f.offset} {can}| {f.doc} |")
        for fr in m.can_frames:
            L.append("")
            arbs = ", ".join(f"{n}: 0x{(fr.can_id << p.can_node_bits) | p.nodes[n]:03X}" for n in m.senders)
            L.append(f"CAN frame {fr.index}: seq at bits 0..{p.can_seq_bits - 1}, {fr.bits} bits used, "
                     f"DLC {fr.dlc}; arbitration ids {arbs}.")
    L += ["", "## Error codes", "", "| code | name | meaning |", "|---|---|---|"]
    L += [f"| {e.code} | {e.name} | {e.doc} |" for e in p.errors]
    L += ["", "## Status word bits", "", "| bit | name | defined in | meaning |", "|---|---|---|---|"]
    L += [f"| 0x{b.value:04X} | PZ_{b.name} | {'pz_types.h' if b.in_pz_types else 'pz_protocol.h'} | {b.doc} |"
          for b in p.status_bits]
    L += ["", "## Parameters", "", "| id | name | unit | access | meaning |", "|---|---|---|---|---|"]
    L += [f"| 0x{q.id:04X} | {q.name} | {q.unit} | {'ro' if q.read_only else 'rw'} | {q.doc} |"
          for q in p.params]
    L += ["", "## Link capacity (one VoltageCommand + one Measurement per period)", "",
          "Computed by `piezoctl_core.protocol.link_capacity`.", "",
          "| link | bitrate | rate | fits | numbers |", "|---|---|---|---|---|"]
    for link, br, rate in (("serial", 921600, 10000), ("serial", 921600, 2000),
                           ("serial", 3000000, 10000), ("can", 1e6, 10000), ("can", 1e6, 3000),
                           ("can", 1e6, 2500), ("canfd", 5e6, 10000), ("canfd", 8e6, 10000)):
        fits, expl = link_capacity(link, br, rate, protocol=p)
        L.append(f"| {link} | {br:.0f} | {rate} Hz | {'yes' if fits else 'no'} | {expl} |")
    return "\n".join(L) + "\n"


# -------------------------------------------------------------------------------------- main
def outputs(p: Protocol) -> dict[str, str]:
    return {
        "controller_c/include/pz/pz_protocol.h": gen_header(p),
        "controller_c/src/pz_protocol.c": gen_source(p),
        "config/can/piezoctl.dbc": gen_dbc(p),
        "docs/protocol_tables.md": gen_tables(p),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="compare, write nothing; exit 1 on drift")
    ap.add_argument("--vectors", action="store_true", help="also write tests/protocol/vectors.json")
    ap.add_argument("--root", type=Path, default=ROOT, help="repository root")
    args = ap.parse_args(argv)
    p = load_protocol(args.root / TOML_REL)
    files = outputs(p)
    drift = []
    for rel, text in files.items():
        path = args.root / rel
        old = path.read_bytes() if path.exists() else None
        if old != text.encode():
            drift.append(rel)
            if not args.check:
                path.parent.mkdir(parents=True, exist_ok=True)
                path.write_bytes(text.encode())
    if args.vectors and not args.check:
        vpath = args.root / "tests" / "protocol" / "vectors.json"
        vpath.parent.mkdir(parents=True, exist_ok=True)
        vpath.write_text(gen_vectors(p))
    if args.check:
        for rel in drift:
            print(f"out of date: {rel} (run python tools/gen_protocol.py)", file=sys.stderr)
        return 1 if drift else 0
    for rel in drift:
        print(f"wrote {rel}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
