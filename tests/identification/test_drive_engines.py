"""The open-loop drive (``[controller.drive]``) on the C batch engine: the waveform is
precomputed (:func:`piezoctl.engines.batch.drive_series`) and clipped in C exactly as
``OpenLoop.step`` clips it, so the log equals the Python engine's to the last bit."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from piezoctl.engines.batch import drive_series, supported
from piezoctl.engines.sim import build_controller, simulate
from piezoctl.logs.recorder import COLUMNS
from piezoctl.open_loop import OpenLoop, OpenLoopParams
from piezoctl_core.experiment import Experiment

WALL = ("t_wall", "latency")


def _assert_same(a, b) -> None:
    for c in COLUMNS:
        if c not in WALL:
            np.testing.assert_array_equal(a.log[c], b.log[c], err_msg=c)
    assert a.metrics == b.metrics


@pytest.mark.parametrize("precision", ["f64", "f32"])
@pytest.mark.parametrize(("name", "duration"), [
    ("identify_chirp", 0.5),        # log chirp from 2 Hz, 2 V
    ("identify_hysteresis", 1.3),   # 0.5 Hz triangle: up to 10 V and back through 0
])
def test_driven_open_loop_c_engine_equals_python(name, duration, precision):
    exp = replace(Experiment.load(name), duration=duration, precision=precision)
    ctrl = build_controller(exp)
    assert isinstance(ctrl, OpenLoop) and ctrl.driven and supported(ctrl)
    a, b = simulate(exp, engine="c"), simulate(exp, engine="python")
    assert np.ptp(a.log["u"]) > 1.0  # the drive reached the plant
    _assert_same(a, b)


def test_drive_clipped_to_the_limit_in_c_like_in_python():
    """A drive beyond the controller's limit (u_limit 1 V under the 2 V chirp): u is
    clipped to +-1 V, u_unsat keeps the waveform, both engines bit-identical."""
    exp = replace(Experiment.load("identify_chirp"), duration=0.3)

    def factory(e: Experiment) -> OpenLoop:
        full = build_controller(e)
        return OpenLoop(OpenLoopParams(Ts=e.Ts, u_limit=1.0, drive=full.params.drive))

    a = simulate(exp, engine="c", controller_factory=factory)
    b = simulate(exp, engine="python", controller_factory=factory)
    _assert_same(a, b)
    assert np.max(np.abs(a.log["u"])) == 1.0
    assert np.max(np.abs(a.log["u_unsat"])) > 1.9
    w = drive_series(factory(exp), exp.n_steps)
    np.testing.assert_array_equal(a.log["u_unsat"], w)
    np.testing.assert_array_equal(a.log["u"], np.clip(w, -1.0, 1.0))


def test_undriven_open_loop_has_no_drive_series():
    exp = Experiment.load("fig15_initial_velocity_uncontrolled")
    ctrl = build_controller(exp)
    assert drive_series(ctrl, 10) is None and supported(ctrl)
