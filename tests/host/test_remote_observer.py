"""``run --remote firmware:...`` uploads the observer the run asked for (issue 22 point 2a:
``open_remote`` used to upload ``paper_kalman`` whatever ``--observer`` said). The target is
replaced by a stand-in that records what it was given: no QEMU."""

from __future__ import annotations

import numpy as np
import pytest
from piezoctl.engines import remote
from piezoctl.observer import load_observer_design
from piezoctl.setup import resolve


class _Recorder(remote.FirmwareStepper):
    """A FirmwareStepper without a link: answers the rate, records the uploads."""

    uploaded: list = []

    def __init__(self, url, baudrate=0, timeout=0.0, connect_timeout=0.0):  # noqa: D107
        self.link = None
        self.u_limit = 80.0

    def heartbeat(self):
        return {}

    def get_param(self, pid):
        return 10000.0  # SAMPLE_RATE

    def upload_controller(self, params):
        pass

    def upload_observer(self, design):
        _Recorder.uploaded.append(design)


@pytest.mark.parametrize("observer", ["strong_kalman", "paper_kalman"])
def test_remote_uploads_the_observer_asked_for(monkeypatch, observer):
    monkeypatch.setattr(remote, "FirmwareStepper", _Recorder)
    _Recorder.uploaded = []
    setup = resolve("paper_step_disturbance", {"experiment.plant": "paper_strong"},
                    observer=observer)
    remote.open_remote("firmware:socket://127.0.0.1:1", setup)
    (got,) = _Recorder.uploaded
    want = load_observer_design(observer, setup.experiment.Ts)
    np.testing.assert_array_equal(got.L, want.L)
    other = load_observer_design("paper_kalman" if observer != "paper_kalman"
                                 else "strong_kalman", setup.experiment.Ts)
    assert not np.array_equal(got.L, other.L)
