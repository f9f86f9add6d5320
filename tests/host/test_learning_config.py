"""An experiment's ``[learning]`` table (issue 21, docs/learning.md): the shipped scanning
experiments read as documented, and every bad value is one line naming the file and
``learning.<key>`` (the schema in piezoctl_core.schema.LEARNING_SCHEMA)."""

from __future__ import annotations

import numpy as np
import pytest
from piezoctl.laws.learning import IlcParams, convergence, harmonics_for
from piezoctl_core.config import ConfigError, config_dir
from piezoctl_core.experiment import Experiment

SINE = config_dir() / "experiments" / "scan_sine_10hz_strong_learn.toml"


def test_the_shipped_scan_experiments_learn_over_a_1000_sample_period():
    for name, kind in (("scan_sine_10hz_strong_learn", "sine"),
                       ("scan_triangle_10hz_strong_learn", "triangle")):
        exp = Experiment.load(name)
        assert exp.plant == "paper_strong" and exp.reference.kind == kind
        lr = exp.learning
        assert (lr["kind"], lr["n"], lr["periods"], lr["gain"], lr["lead"]) == \
            ("ilc", 1000, 20, 0.25, 0)
        assert harmonics_for(lr["filter"], 0.1, lr["n"]) == 10


def test_no_learning_table_and_kind_none_are_no_learning(tmp_path):
    assert Experiment.load("track_sine_5hz_strong").learning is None
    p = tmp_path / "x.toml"
    p.write_text(SINE.read_text().split("[learning]")[0] + '[learning]\nkind = "none"\n')
    assert Experiment.load(p).learning is None
    assert IlcParams.from_experiment(Experiment.load(p)) is None


@pytest.mark.parametrize("change,field,words", [
    ({"gian": "0.5"}, "learning.gian", "unknown field (allowed: "),
    ({"gain": "2.5"}, "learning.gain", "must be <= 2"),
    ({"gain": "0"}, "learning.gain", "must be > 0"),
    ({"lead": "1000"}, "learning.lead", "must be < the period's 1000 samples"),
    ({"freeze": "0.5"}, "learning.freeze", "must be 0 (never) or >= 1"),
    ({"periods": "-1"}, "learning.periods", "must be >= 0"),
    ({"inverse": "1"}, "learning.inverse", "must be true or false"),
    ({"kind": '"ddl"'}, "learning.kind", "'ddl' is not one of none, ilc"),
])
def test_a_bad_learning_value_is_one_line_naming_it(tmp_path, change, field, words):
    head, tail = SINE.read_text().split("[learning]")
    for k, v in change.items():  # the key replaced in [learning] only
        tail = "\n".join(ln for ln in tail.splitlines() if not ln.startswith(f"{k} ="))
        tail = f"\n{k} = {v}\n" + tail + "\n"
    text = head + "[learning]" + tail
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(ConfigError) as info:
        Experiment.load(p)
    msg = str(info.value)
    assert msg.startswith(f"{p}: field {field}: ") and words in msg and "\n" not in msg, msg


def test_learning_needs_a_whole_number_of_samples_per_period(tmp_path):
    p = tmp_path / "odd.toml"
    p.write_text(SINE.read_text().replace("frequency = 10.0", "frequency = 3.0"))
    with pytest.raises(ConfigError, match=r"field learning.kind: the reference's period "
                       r"0.333333 s is 3333.33 samples at 10000 Hz"):
        Experiment.load(p)
    p.write_text(SINE.read_text().replace('kind = "sine"', 'kind = "step"')
                 .replace("frequency = 10.0\n", ""))
    with pytest.raises(ConfigError, match="learning needs a periodic reference"):
        Experiment.load(p)


def test_the_convergence_condition_is_the_issue_formula():
    """|Q (1 - L P)| with L = gain e^{j w lead} (no model): 1 - gain at DC, and a lead that
    matches a pure delay of the loop makes every harmonic 1 - gain."""
    n, H, delay = 100, 10, 4
    h = np.arange(H + 1)
    P = np.exp(-1j * 2 * np.pi * h * delay / n)
    L = 0.5 * np.exp(1j * 2 * np.pi * h * delay / n)
    np.testing.assert_allclose(convergence(P, L, np.ones(H + 1)), 0.5)
    L0 = 0.5 * np.ones(H + 1)
    assert convergence(P, L0, np.ones(H + 1))[-1] > 1  # without the lead: diverges at h=10
