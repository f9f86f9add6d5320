"""Link budget: does one period's traffic fit the serial line, classic CAN or CAN FD?"""

from __future__ import annotations

from .parser import load_protocol
from .schema import Protocol

__all__ = ["can_classic_frame_bits", "link_capacity"]


def can_classic_frame_bits(n_bytes: int) -> int:
    """Worst-case bits of a classic CAN base frame (11-bit id) with bit stuffing.

    ``47 + 8n + floor((34 + 8n - 1) / 4)``: 47 fixed bits (incl. 3 bits interframe space),
    and at most one stuff bit per 4 bits of the 34 + 8n stuffed bits.
    """
    return 47 + 8 * n_bytes + (34 + 8 * n_bytes - 1) // 4


_FD_SIZES = (0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64)


def _canfd_frame_time(n_bytes: int, nominal: float, data: float) -> float:
    """Worst-case duration (s) of a CAN FD base frame with bit-rate switching (estimate)."""
    n = next(s for s in _FD_SIZES if s >= n_bytes)
    # nominal phase: SOF, 11 id, RRS, IDE, FDF, res, BRS = 17 bits (+ stuffing), then
    # CRC delimiter, ACK, ACK delimiter, EOF 7, IFS 3 = 13 bits.
    arb = 17 + (17 - 1) // 4 + 13
    crc = 17 if n <= 16 else 21
    dyn = 1 + 4 + 8 * n  # ESI, DLC, data (dynamically stuffed)
    fixed = 4 + crc  # stuff count + CRC (fixed stuff bit every 4 bits)
    data_bits = dyn + (dyn - 1) // 4 + fixed + (fixed + 3) // 4
    return arb / nominal + data_bits / data


def link_capacity(link: str, bitrate: float, rate_hz: float, *,
                  messages: tuple[str, ...] = ("VoltageCommand", "Measurement"),
                  nominal_bitrate: float = 1e6,
                  protocol: Protocol | None = None) -> tuple[bool, str]:
    """Does one period's traffic (by default one VoltageCommand + one Measurement) fit?

    Parameters
    ----------
    link : {"serial", "can", "canfd"}
        ``serial``: UART 8N1, 10 bit-times per framed byte; command and measurement are
        counted together because in a closed loop the measurement must arrive, and then
        the command leave, within one period. ``can``: classic CAN, worst-case stuffed
        bits per frame (:func:`can_classic_frame_bits`) of every CAN frame of the messages.
        ``canfd``: CAN FD with bit-rate switching, one frame per message holding all its
        signals (an estimate; the DBC describes classic CAN only).
    bitrate : float
        Baud rate (serial), bitrate (classic CAN) or data-phase bitrate (CAN FD), bit/s.
    rate_hz : float
        Control / sample rate.
    messages : tuple of str, optional
        The messages sent once per period.
    nominal_bitrate : float, optional
        CAN FD arbitration-phase bitrate.
    protocol : Protocol, optional
        Default :func:`load_protocol`.

    Returns
    -------
    fits : bool
        True if the traffic needs at most the whole period (no margin is added; keep
        the bus below ~70 % in practice).
    explanation : str
        The numbers: bytes or bits per period, bus load and the maximum rate.
    """
    if bitrate <= 0 or rate_hz <= 0:
        raise ValueError("bitrate and rate_hz must be > 0")
    proto = protocol or load_protocol()
    msgs = [proto.message(n) for n in messages]
    period = 1.0 / rate_hz
    if link == "serial":
        sizes = [m.framed_size() for m in msgs]
        nbytes = sum(sizes)
        t = nbytes * 10 / bitrate
        parts = " + ".join(f"{m.name} {s} B" for m, s in zip(msgs, sizes))
        what = f"serial {bitrate:.0f} baud 8N1: {parts} = {nbytes} B = {nbytes * 10} bit-times"
    elif link == "can":
        frames = [(m.name, fr.dlc) for m in msgs for fr in m.can_frames]
        if any(not m.can_frames for m in msgs):
            raise ValueError("a message of `messages` is serial-only")
        bits = [can_classic_frame_bits(n) for _, n in frames]
        t = sum(bits) / bitrate
        parts = " + ".join(f"{name}[{n} B] {b}" for (name, n), b in zip(frames, bits))
        what = (f"classic CAN {bitrate:.0f} bit/s: {len(frames)} frames/period, worst-case "
                f"stuffed bits {parts} = {sum(bits)} bit")
    elif link == "canfd":
        nb = [(m.name, (proto.can_seq_bits + sum(s.bits for s in m.can_signals()) + 7) // 8)
              for m in msgs]
        t = sum(_canfd_frame_time(n, nominal_bitrate, bitrate) for _, n in nb)
        parts = " + ".join(f"{name}[{n} B]" for name, n in nb)
        what = (f"CAN FD {nominal_bitrate:.0f}/{bitrate:.0f} bit/s: {parts}, "
                f"{t * 1e6:.1f} us worst case")
    else:
        raise ValueError(f"link must be 'serial', 'can' or 'canfd', not {link!r}")
    fits = t <= period
    expl = (f"{what}; needs {t * 1e6:.1f} us of a {period * 1e6:.1f} us period at "
            f"{rate_hz:g} Hz (load {100 * t / period:.0f} %): "
            f"{'fits' if fits else 'does NOT fit'}; max rate {1 / t:.0f} Hz")
    return fits, expl

