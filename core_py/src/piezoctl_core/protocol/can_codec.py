"""CAN codec on top of ``config/can/piezoctl.dbc`` (cantools).

Arbitration id (11-bit standard): ``(can_id << 4) | sender_node``. A message may use
several CAN frames (Measurement: two); every frame carries ``seq mod 256`` at bit 0 so the
receiver can pair them (:class:`CanAssembler`).

Scaling and saturation are done by :mod:`.definition` (round half away from zero, clip to
the signal range, NaN is an error); cantools packs the raw integers and decodes with the
DBC's own scale/offset, so a DBC that drifted from the TOML shows up in the tests.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cantools

from .codec import ProtocolError
from .parser import load_protocol
from .schema import Message, Protocol

__all__ = ["CanAssembler", "CanCodec", "CanDecoded", "CanFrame", "default_dbc_path"]


def default_dbc_path() -> Path:
    """``config/can/piezoctl.dbc`` of the repository."""
    from piezoctl_core.config import config_dir

    return config_dir() / "can" / "piezoctl.dbc"


@dataclass(frozen=True)
class CanFrame:
    """One classic CAN frame.

    Attributes
    ----------
    arbitration_id : int
        11-bit identifier.
    data : bytes
        0..8 bytes.
    """

    arbitration_id: int
    data: bytes

    def to_python_can(self) -> Any:
        """A ``can.Message`` (python-can) with a standard identifier."""
        import can

        return can.Message(arbitration_id=self.arbitration_id, data=self.data,
                           is_extended_id=False)


@dataclass(frozen=True)
class CanDecoded:
    """One decoded CAN frame.

    Attributes
    ----------
    message : str
        Protocol message name.
    frame_index : int
        Index of this frame within the message.
    node : int
        Sender node id.
    seq : int
        ``seq mod 256``.
    fields : dict
        The fields this frame carries (physical values).
    """

    message: str
    frame_index: int
    node: int
    seq: int
    fields: dict[str, int | float]


class CanCodec:
    """Encode / decode protocol messages as classic CAN frames using the DBC.

    Parameters
    ----------
    dbc_path : str or Path, optional
        Default :func:`default_dbc_path`.
    protocol : Protocol, optional
        Default :func:`load_protocol`.
    """

    def __init__(self, dbc_path: str | Path | None = None,
                 protocol: Protocol | None = None) -> None:
        self.protocol = protocol or load_protocol()
        self.db = cantools.database.load_file(str(dbc_path or default_dbc_path()),
                                              database_format="dbc")
        self._node_bits = self.protocol.can_node_bits
        self._by_can_id = {fr.can_id: (m, fr) for m in self.protocol.messages
                           for fr in m.can_frames}

    def arbitration_id(self, can_id: int, node: int) -> int:
        """``(can_id << 4) | node``.

        Parameters
        ----------
        can_id : int
            The message's CAN id (7 bits).
        node : int
            The node (4 bits).
        """
        if not 0 <= node < (1 << self._node_bits):
            raise ProtocolError(f"node id {node} does not fit {self._node_bits} bits")
        return (can_id << self._node_bits) | node

    def split_arbitration_id(self, arbitration_id: int) -> tuple[int, int]:
        """Arbitration id -> ``(can_id, node)``."""
        return arbitration_id >> self._node_bits, arbitration_id & ((1 << self._node_bits) - 1)

    def message_of(self, arbitration_id: int) -> tuple[Message, int, int]:
        """Arbitration id -> ``(message, frame index, node)``.

        Raises
        ------
        ProtocolError
            ``UNKNOWN_MSG``: no such CAN id, or a node that is not a sender of it.
        """
        can_id, node = self.split_arbitration_id(arbitration_id)
        if can_id not in self._by_can_id:
            raise ProtocolError(f"UNKNOWN_MSG: arbitration id {arbitration_id:#05x}")
        m, fr = self._by_can_id[can_id]
        if node not in {self.protocol.nodes[s] for s in m.senders}:
            raise ProtocolError(f"UNKNOWN_MSG: node {node} does not send {m.name}")
        return m, fr.index, node

    def _node(self, node: int | str) -> int:
        return self.protocol.nodes[node] if isinstance(node, str) else int(node)

    def encode(self, message: str | int, values: Mapping[str, Any], seq: int,
               node: int | str) -> list[CanFrame]:
        """A message -> its CAN frames.

        Parameters
        ----------
        message : str or int
            Message name or id.
        values : mapping
            One physical value per field; scaled values saturate to the signal range.
        seq : int
            Sequence number (sent modulo 256).
        node : int or str
            Sender node (id or name); must be one of the message's senders.

        Returns
        -------
        list of CanFrame
            One per CAN frame of the message, in order.

        Raises
        ------
        ProtocolError
            Serial-only message, unknown sender, missing fields, NaN in a scaled signal.
        """
        m = self.protocol.message(message)
        if not m.can_frames:
            raise ProtocolError(f"{m.name} is serial-only")
        nid = self._node(node)
        if nid not in {self.protocol.nodes[s] for s in m.senders}:
            raise ProtocolError(f"node {node} is not a sender of {m.name}")
        m.encode(values)  # same field / integer-range checks as on serial
        out = []
        seq_raw = seq % (1 << self.protocol.can_seq_bits)
        for fr in m.can_frames:
            raw: dict[str, int | float] = {"seq": seq_raw}
            for s in fr.signals[1:]:
                raw[s.name] = s.to_raw(values[s.name])
            arb = self.arbitration_id(fr.can_id, nid)
            data = self.db.get_message_by_frame_id(arb).encode(raw, scaling=False, strict=True)
            out.append(CanFrame(arb, bytes(data)))
        return out

    def decode(self, arbitration_id: int, data: bytes) -> CanDecoded:
        """One CAN frame -> :class:`CanDecoded` (DBC scaling applied by cantools).

        Parameters
        ----------
        arbitration_id : int
            The frame's 11-bit id.
        data : bytes
            Its payload.

        Raises
        ------
        ProtocolError
            Unknown arbitration id or a wrong data length (``BAD_LENGTH``).
        """
        m, k, node = self.message_of(arbitration_id)
        fr = m.can_frames[k]
        if len(data) != fr.dlc:
            raise ProtocolError(f"BAD_LENGTH: {m.name} frame {k}: {len(data)} B, expected {fr.dlc}")
        dbm = self.db.get_message_by_frame_id(arbitration_id)
        sig = dbm.decode(bytes(data), decode_choices=False, scaling=True)
        fields_: dict[str, int | float] = {}
        for s in fr.signals[1:]:
            v = sig[s.name]
            fields_[s.name] = float(v) if m.field(s.name).is_float else int(round(float(v)))
        return CanDecoded(m.name, k, node, int(sig["seq"]), fields_)


@dataclass
class CanAssembler:
    """Pairs the frames of multi-frame messages by ``(message, node, seq)``.

    Parameters
    ----------
    codec : CanCodec
        The codec.

    Notes
    -----
    Only the latest partial message per ``(message, node)`` is kept (bounded memory);
    a frame with another seq replaces it and counts as ``incomplete``.
    """

    codec: CanCodec
    incomplete: int = 0
    errors: int = 0
    _partial: dict[tuple[str, int], tuple[int, dict[int, CanDecoded]]] = field(
        default_factory=dict)

    def feed(self, arbitration_id: int, data: bytes) -> tuple[str, int, int, dict] | None:
        """Feed one frame; ``(message, node, seq, fields)`` once a message is complete.

        Undecodable frames are counted in ``errors`` and dropped (no exception).

        Parameters
        ----------
        arbitration_id : int
            The frame's 11-bit id, ``(can_id << 4) | node``.
        data : bytes
            Its payload (0-8 bytes).
        """
        try:
            d = self.codec.decode(arbitration_id, data)
        except ProtocolError:
            self.errors += 1
            return None
        m = self.codec.protocol.message(d.message)
        key = (d.message, d.node)
        seq, parts = self._partial.get(key, (d.seq, {}))
        if seq != d.seq:
            self.incomplete += 1
            seq, parts = d.seq, {}
        parts[d.frame_index] = d
        if len(parts) < len(m.can_frames):
            self._partial[key] = (seq, parts)
            return None
        self._partial.pop(key, None)
        merged: dict[str, int | float] = {}
        for k in sorted(parts):
            merged.update(parts[k].fields)
        return d.message, d.node, seq, {n: merged[n] for n in m.field_names}
