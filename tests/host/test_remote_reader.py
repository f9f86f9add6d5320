"""FirmwareStepper keeps the frames that arrive after an awaited reply in the same read.

The link is pyserial's ``loop://`` (what is written is read back): the test writes the
firmware's frames into it, so one read holds a ParamValue and the ControlOutput behind it.
"""

from __future__ import annotations

import pytest
from piezoctl.engines.remote import FirmwareStepper
from piezoctl.link.transport import LinkError
from piezoctl_core.protocol import encode_message, load_protocol


@pytest.fixture
def fw():
    """A FirmwareStepper on ``loop://``, with a short answer timeout."""
    f = FirmwareStepper("loop://", timeout=0.3)
    yield f
    f.close()


def _firmware_sends(fw: FirmwareStepper, *frames: tuple[str, dict, int]) -> None:
    proto = load_protocol()
    fw.link.write(b"".join(encode_message(m, v, seq, proto) for m, v, seq in frames))


def test_a_reply_behind_the_awaited_one_is_not_lost(fw):
    _firmware_sends(fw,
                    ("ParamValue", {"param": 3, "value": 10000.0, "result": 0}, 1),
                    ("Fault", {"code": 1, "status": 0, "detail": 0}, 7),
                    ("ControlOutput", {"u": 12.5, "status": 0, "tick": 42}, 5))
    assert fw.get_param(0x0003) == 10000.0
    # the Fault and the ControlOutput came in the same read as the ParamValue
    out = fw.step(5, 0.0, 0.0, 0.0, 0.0)
    assert out.u == 12.5
    assert fw.last_tick == 42
    assert [f["seq"] for f in fw.faults] == [7]


def test_a_missing_reply_is_a_link_error(fw):
    _firmware_sends(fw, ("ControlOutput", {"u": 1.0, "status": 0, "tick": 1}, 4))
    with pytest.raises(LinkError, match="no ControlOutput for sample 5"):
        fw.step(5, 0.0, 0.0, 0.0, 0.0)
