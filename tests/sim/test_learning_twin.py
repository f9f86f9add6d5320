"""The learning feedforward on the float32 twin of the target's servo (issue 21): the
shipped scan experiment learns (the error over the last period falls well below the
feedforward alone's), says why it froze, and its table, saved into a run folder, starts a
later run already learned. Ideal bench (deterministic), 6 learning periods, nominal plant."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from piezoctl.engines.learning_twin import learning_params, loop_response, run_learning
from piezoctl.laws.learning import Ilc, convergence, harmonics_for, save_table
from piezoctl_core.experiment import Experiment

OBS = "strong_kalman"


@pytest.fixture(scope="module")
def setup():
    exp = Experiment.load("scan_sine_10hz_strong_learn",
                          {"learning.robust": 0.0, "learning.periods": 6,
                           "learning.gain": 0.5})
    lr = exp.learning
    P = loop_response(exp, OBS, harmonics_for(lr["filter"], lr["n"] / exp.rate_hz, lr["n"]))
    return exp, P


def test_the_model_loop_is_one_at_dc_and_peaks_at_the_first_mode(setup):
    _, P = setup
    assert abs(P[0]) == pytest.approx(1.0, abs=0.02)  # the law's integral action
    assert int(np.argmax(np.abs(P))) == 3 and abs(P[3]) > 3  # ~35 Hz mode, harmonic 3


def test_learning_cuts_the_last_period_error_and_freezes_when_done(setup, tmp_path):
    exp, P = setup
    ff = run_learning(exp, observer=OBS, learn=False, P_model=P, periods=7)
    learn = run_learning(exp, observer=OBS, learn=True, P_model=P, periods=7)
    assert learn.convergence == pytest.approx(0.5)
    assert learn.ilc.updates == 6 and learn.ilc.frozen_why() == "done"
    assert learn.figures["peak_pct"] < 0.3 * ff.figures["peak_pct"], (learn.figures, ff.figures)
    # the table starts a later run already learned: its first period as good as the last
    path = save_table(tmp_path, learn.ilc.table(), exp.rate_hz)
    params, _ = learning_params(exp, OBS, P)
    later = dataclasses.replace(params, table=str(path))
    ilc = Ilc(later, "f32")
    np.testing.assert_allclose(ilc.table(), learn.ilc.table(), atol=1e-12)
    assert convergence(P, np.array(params.L), np.array(params.Q)).max() < 1


def test_the_correction_is_continuous_across_an_update():
    """Issue 21: the learned correction switched in one harmonic a sample over samples
    0..H (partial Fourier sums: a 1.4 um step of c, 0.84 V of u between samples 0 and 1 of
    the first updated period on the 5 um sine with the feedback law). Now the new table
    switches in whole at sample H + 1, its step blended out over n / 8 samples: across
    every update c moves no more per sample than the table's own slope elsewhere."""
    exp = Experiment.load("scan_sine_10hz_strong_learn_fb", {"learning.periods": 4})
    run = run_learning(exp, observer=OBS, periods=4)
    c, u, n = run.cols["c"], run.cols["u"], exp.learning["n"]
    assert run.ilc.updates == 4
    dc, du = np.abs(np.diff(c)), np.abs(np.diff(u))
    for j in range(2, len(c) // n):  # the periods after an update (the warm one first)
        s = j * n
        near = slice(s - 2, s + n // 8 + 20)
        inner = slice(s + n // 8 + 20, s + n - 2)
        assert dc[near].max() < 0.2e-6, (j, dc[near].max())  # was 1.43 um in period 2
        assert dc[near].max() <= 1.05 * dc[inner].max() or dc[near].max() < 0.01e-6, j
        assert du[near].max() < 0.15, (j, du[near].max())  # was 0.84 V
    assert run.per_period[-1] < 0.5 * run.per_period[1]  # and it still learns
