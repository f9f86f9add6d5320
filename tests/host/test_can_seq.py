"""CAN carries the sequence number mod 256: a gap is measured from the arrival times (the
sample period is known), so gaps of more than 128 samples no longer stop a real-time run
as "stale" or get misread as a small step."""

from __future__ import annotations

import numpy as np
import pytest
from piezoctl.link.transport import CanSeqUnwrapper, CanTransport
from piezoctl_core.protocol import CanCodec

TS = 1e-4  # 10 kHz


def _stream(gaps: dict[int, int], n: int, jitter: float, seed: int = 0):
    """(true index, seq mod 256, arrival time) of a stream that loses gaps[i] samples
    after its i-th frame; arrival = index * TS + uniform jitter in [-jitter, jitter]."""
    rng = np.random.default_rng(seed)
    k, out = 0, []
    for i in range(n):
        out.append((k, k & 0xFF, k * TS + rng.uniform(-jitter, jitter)))
        k += 1 + gaps.get(i, 0)
    return out


@pytest.mark.parametrize("gap", [1, 127, 128, 129, 255, 256, 300, 1000, 5000])
def test_gap_of_any_length_is_measured(gap):
    stream = _stream({10: gap, 20: 3, 30: gap}, 40, jitter=2e-3)  # +-20 periods of jitter
    u = CanSeqUnwrapper(TS)
    assert [u.unwrap(s8, t) for _, s8, t in stream] == [k & 0xFFFF for k, _, _ in stream]


def test_without_the_period_a_long_gap_is_misread():
    """The old rule (nearest to the last index) takes a 300-sample gap for 44."""
    stream = _stream({5: 300}, 8, jitter=0.0)
    u = CanSeqUnwrapper(None)
    got = [u.unwrap(s8, t) for _, s8, t in stream]
    assert got[6] == stream[5][0] + 1 + 300 - 256 and got[6] != stream[6][0]


def test_stale_duplicate_does_not_move_the_base():
    u = CanSeqUnwrapper(TS)
    assert [u.unwrap(k & 0xFF, k * TS) for k in range(5)] == [0, 1, 2, 3, 4]
    assert u.unwrap(2, 5 * TS) == 2  # a late duplicate of sample 2: reported as 2 (stale)
    assert u.unwrap(5, 5.2 * TS) == 5


class _FakeBus:
    """Frames with the adapter's timestamps, as python-can delivers them."""

    def __init__(self, frames):
        self.frames = list(frames)

    def recv(self, timeout=None):
        return self.frames.pop(0) if self.frames else None

    def shutdown(self):
        pass


def test_can_transport_delivers_the_full_index_across_a_300_sample_gap(monkeypatch):
    codec = CanCodec()
    frames = []
    for k in [0, 1, 2, 303, 304, 1304]:
        for f in codec.encode("Measurement", {"tip_displacement": 1e-6, "charge": 1e-7,
                                              "current": 1e-4, "amp_voltage": 1.0,
                                              "status": 0}, k, node="daq"):
            m = f.to_python_can()
            m.timestamp = 1000.0 + k * TS + 3e-4  # any origin; 3 periods of latency
            frames.append(m)
    tr = CanTransport("virtual", "piezoctl-seq-test")
    tr._bus.shutdown()
    tr._bus = _FakeBus(frames)
    tr.set_sample_period(TS)
    seqs = [tr.read_measurement(0.1).seq for _ in range(6)]
    assert seqs == [0, 1, 2, 303, 304, 1304]
