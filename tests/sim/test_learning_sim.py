"""The learning feedforward (``[learning]``, docs/learning.md) in ``piezoctl sim`` (issue 21:
"the same C in sim"): on 8e7f357 sim ignored the table silently (no correction, no
learning_table.csv, nothing said). Now the batch engine steps the servo's ``pz_ilc`` C per
sample (host_py/csrc/pz_batch.c), the Python engine the same C through cffi.

On the shipped ``scan_sine_10hz_strong_learn_fb`` (the feedback law with ``strong_kalman``,
a 5 um, 10 Hz sine, the period 1000 samples; full state from ideal sensors): the CLI as
the README runs it learns 96 % -> 0.35 % in 20 updates (at 847b178's pz_ilc: < 0.5 %
asserted) and says it froze (done); the C
batch's table equals an independent numpy replay of the update from the run's own errors;
its table agrees with the float32 twin's (``piezoctl learn``) within 0.1 % of the table's
peak (the twin runs the target's ADC / DAC front end and the emulator's Python plant, sim
ideal sensors and the C plant: 4.4e-4 measured); the C and Python engines give the same log
and table to the bit; ``--set learning.table=DIR`` starts learned, as the twin does from
the same file. CLI run ~10 s, the rest ~8 s."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from piezoctl.engines.learning_host import prepare
from piezoctl.engines.servo_reference import simulate_servo
from piezoctl.engines.sim import simulate
from piezoctl.laws.learning import Ilc, load_table
from piezoctl.setup import resolve
from piezoctl_core.experiment import Experiment

from tests.reference.ilc_reference import ReferenceIlc

PIEZOCTL = str(Path(sys.executable).parent / "piezoctl")
EXP = "scan_sine_10hz_strong_learn_fb"
N = 1000  # samples per period


def _setup(duration: float, precision: str = "f64", **over):
    exp = Experiment.load(EXP, {"experiment.duration": duration, **over})
    return resolve(exp, precision=precision)


@pytest.fixture(scope="module")
def cli_run(tmp_path_factory):
    """``piezoctl sim EXP --out DIR`` with its defaults: 2.2 s, 20 learning periods."""
    out = tmp_path_factory.mktemp("sim_learn") / "run"
    r = subprocess.run([PIEZOCTL, "sim", EXP, "--out", str(out), "-q"], capture_output=True,
                       text=True, timeout=300)
    return r, out


@pytest.fixture(scope="module")
def short_run():
    """0.6 s in process (f64, C engine): the warm period and 5 learning periods."""
    setup = _setup(0.6)
    return setup, simulate(setup)


def test_sim_learns_and_says_when_and_why_it_froze(cli_run):
    r, out = cli_run
    assert r.returncode == 0, r.stderr
    line = next(ln for ln in r.stdout.splitlines() if "learning:" in ln)
    assert "20 updates, done after sample 20999" in line, line
    rec = json.loads((out / "metrics.json").read_text())["learning"]
    per = rec["per_period_peak_pct"]
    assert len(per) == 22 and rec["start_sample"] == N and rec["frozen"] == "done"
    # the first learned period (the feedback law alone) vs the last, % of the amplitude
    assert per[1] > 90 and per[-1] < 0.5, per  # measured 96.1 -> 0.351
    table = load_table(out, N, 1.5e-5)
    assert np.max(np.abs(table)) > 1e-6  # the learned correction, ~6.3 um


def test_a_later_sim_starts_from_the_saved_table(cli_run):
    _, out = cli_run
    setup = _setup(0.3, **{"learning.table": str(out)})
    res = simulate(setup)
    per = res.metrics["learning"]["per_period_peak_pct"]
    fresh = simulate(_setup(0.3)).metrics["learning"]["per_period_peak_pct"]
    assert res.metrics["learning"]["started_from"] == str(out)
    # the first period after the warm one switches the saved table on (the feedback law's
    # transient), the next runs it: below the run from a zero table (83.7 and 47.0 % against
    # 95.1 and 94.5 % at this commit's pz_ilc)
    assert per[1] < 0.9 * fresh[1] and per[2] < 0.6 * fresh[2], (per, fresh)
    # ... and as the float32 twin started from the same file
    lr = prepare(setup)
    ilc = Ilc(lr.params, "f32")
    assert ilc.params.table == str(out)
    cols = simulate_servo(setup.experiment, None, observer="strong_kalman", learning=ilc,
                          n=3 * N, learn_from=lr.start)
    twin = np.max(np.abs((cols["y_true"] - cols["r"]).reshape(-1, N)), axis=1) / 5e-6 * 100
    np.testing.assert_allclose(per, twin, rtol=0.01)


def test_the_c_batch_update_equals_a_numpy_replay(short_run):
    setup, res = short_run
    lr = prepare(setup)  # the same filter (made once per process)
    p = lr.params
    ref = ReferenceIlc(N, np.array(p.L), np.array(p.Q), p.limit, p.grow, p.periods)
    log = res.log
    e = log["r"] - log["y"]  # ideal sensors: the tip the learning reads is the log's y
    held = np.concatenate([[False], (log["status"].astype(int) & 0x0100) != 0])
    for k in range(lr.start, len(e)):
        ref.step(float(e[k]), bool(held[k]))
    rec = res.metrics["learning"]
    assert rec["updates"] == ref.updates == 5
    sim_table = res.meta["learning_table"]
    np.testing.assert_allclose(sim_table, ref.table(), rtol=0, atol=1e-15)


def test_sim_table_agrees_with_the_float32_twin(short_run):
    setup, res = short_run
    lr = prepare(setup)
    twin_ilc = Ilc(lr.params, "f32")
    exp = setup.experiment
    cols = simulate_servo(exp, None, observer="strong_kalman", learning=twin_ilc,
                          n=exp.n_steps, learn_from=lr.start)
    twin = twin_ilc.table()
    sim = res.meta["learning_table"]
    assert twin_ilc.updates == res.metrics["learning"]["updates"] == 5
    # different plant engine (Python vs C), front end (the target's ADC / DAC vs ideal)
    # and precision (f32 vs f64): the tables agree within 0.1 % of their peak
    assert np.max(np.abs(sim - twin)) < 1e-3 * np.max(np.abs(twin))
    per_twin = np.max(np.abs((cols["y_true"] - cols["r"]).reshape(-1, N)), axis=1) / 5e-6
    per_sim = np.array(res.metrics["learning"]["per_period_peak_pct"]) / 100
    np.testing.assert_allclose(per_sim, per_twin, rtol=0.01)


def test_c_and_python_engines_learn_the_same_to_the_bit():
    logs, tables = {}, {}
    for engine in ("c", "python"):
        setup = _setup(0.3, "f32")
        res = simulate(setup, engine=engine)
        logs[engine], tables[engine] = res.log, res.meta["learning_table"]
        assert res.metrics["learning"]["updates"] == 2
    for col in ("u", "y", "q", "s", "z"):
        np.testing.assert_array_equal(logs["c"][col], logs["python"][col])
    np.testing.assert_array_equal(tables["c"], tables["python"])



def test_a_learned_triangle_is_not_judged_noisy():
    # a 10 Hz triangle learned up to 100 Hz (filter): the command carries a 1 V harmonic at
    # 90 Hz by design; the u noise's 100 Hz low-pass counted it as 226 mV rms (noisy,
    # exit 10) until its cut-off took the learned band in (4.3 mV)
    exp = Experiment.load("scan_triangle_10hz_strong_learn")
    res = simulate(resolve(exp))
    assert res.metrics["learning"]["updates"] == 20
    assert res.verdict.kind == "ok", res.verdict.line()
    assert res.meta["verdict_figures"]["u_noise_V"] < 0.01
