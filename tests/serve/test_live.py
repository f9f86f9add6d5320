"""Live changes during a served run (issue 24: "watch and tune the loop"): the loop takes a
validated change at a sample boundary, logs it with that sample in ``log.meta.json``, and
the record is bit for bit a run without the change before it and what the new parameters
give after it (replayed through the same C law on the logged state estimate)."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from piezoctl.client import ServerRefused, connect
from piezoctl.serve import serve_in_thread
from piezoctl_core.experiment import Experiment

EXP = "sine_icsmc_paper"
SETS = ["experiment.duration=1.5", "controller.u_limit=60"]
BASE = {"experiment.duration": 1.5, "controller.u_limit": 60.0}


def _log(run_dir: Path) -> dict[str, np.ndarray]:
    t = pq.read_table(run_dir / "log.parquet")
    return {c: t.column(c).to_numpy() for c in t.column_names}


def _until_samples(c, n: int) -> None:
    end = time.monotonic() + 30
    while c.state()["samples"] < n and time.monotonic() < end:
        time.sleep(0.01)


def _replay(law, log: dict[str, np.ndarray], ks: range, ref) -> np.ndarray:
    """The law's commands over samples ``ks`` from the logged state estimate."""
    x = np.column_stack([log[c] for c in ("q", "qdot", "Q", "Qdot")])
    return np.array([law.step(x[k], ref(log["t"][k])).u for k in ks])


def test_a_live_change_takes_effect_at_its_sample_and_is_refused_when_invalid(tmp_path):
    from piezoctl.engines.sim import build_controller

    with serve_in_thread(EXP, tmp_path, overrides=SETS) as srv:
        c = connect(srv.url, srv.token)
        c.claim()
        c.start()  # run 1: no change, the baseline
        assert c.wait()["state"] == "completed"
        c.start()  # run 2: changed live
        _until_samples(c, 300)
        # refused, with the reason, and nothing changes
        for bad, why in (({"controller.u_limit": 95.0}, "(0, 80]"),
                         ({"controller.u_limit": 70.0}, "above the run's start value"),
                         ({"reference.amplitude": 2e-3}, "tip sensor range"),
                         ({"experiment.rate_hz": 5000}, "not taken during a run"),
                         ({"gains.lambda": -1.0}, "positive")):
            with pytest.raises(ServerRefused) as e:
                c.set_params(bad)
            assert e.value.code == "invalid" and why in e.value.reason, e.value.reason
        got = c.set_params({"reference.amplitude": 3e-6, "reference.offset": 1e-6,
                            "controller.u_limit": 30.0})
        lam = got["live"]["read_back"]["gains.lambda"]
        got2 = c.set_params({"gains.lambda": 2 * lam})  # the law's gain, on top of the first
        st = c.wait()
        assert st["state"] == "completed", st
    k0, k1 = got["live"]["sample"], got2["live"]["sample"]
    assert got["live"]["read_back"] == {"reference.amplitude": 3e-6, "reference.offset": 1e-6,
                                        "reference.frequency": got["values"][
                                            "reference.frequency"], "controller.u_limit": 30.0,
                                        "gains.lambda": lam, "gains.delta_d": got["live"][
                                            "read_back"]["gains.delta_d"]}
    assert got2["live"]["read_back"]["gains.lambda"] == 2 * lam
    assert got2["live"]["read_back"]["controller.u_limit"] == 30.0
    meta = json.loads((tmp_path / "run002" / "log.meta.json").read_text())
    assert [m["sample"] for m in meta["live_changes"]] == [k0, k1]  # the refused: absent
    assert json.loads((tmp_path / "run001" / "log.meta.json").read_text())["live_changes"] == []
    a, b = _log(tmp_path / "run001"), _log(tmp_path / "run002")
    n = a["t"].size
    assert b["t"].size == n and 300 <= k0 < k1 < n
    for col in ("t", "r", "y", "u", "q", "qdot", "Q", "Qdot", "z", "status"):
        assert np.array_equal(a[col][:k0], b[col][:k0]), col  # before: bit for bit
    assert not np.array_equal(a["u"][k0:], b["u"][k0:])
    new = Experiment.load(EXP, {**BASE, "reference.amplitude": 3e-6,
                                "reference.offset": 1e-6, "controller.u_limit": 30.0})
    assert np.array_equal(b["r"][k0:], [new.reference(t) for t in b["t"][k0:]])
    # after: the new law (re-initialised at k0) on the loop's own state estimate
    law = build_controller(new)
    assert law.params.u_limit == 30.0
    assert np.array_equal(_replay(law, b, range(k0, k1), new.reference), b["u"][k0:k1])
    law2 = type(law)(law.params.with_(lam=2 * lam), law.precision)  # re-initialised at k1
    assert np.array_equal(_replay(law2, b, range(k1, n), new.reference), b["u"][k1:])
    assert not np.array_equal(_replay(law, b, range(k1, n), new.reference), b["u"][k1:])
    assert np.abs(b["u"][k0:]).max() <= 30.0
    # and the old law replays the samples before it
    old = Experiment.load(EXP, BASE)
    assert np.array_equal(_replay(build_controller(old), b, range(k0), old.reference),
                          b["u"][:k0])


def test_learning_freeze_and_reset_are_refused_with_the_reason(tmp_path):
    # without [learning] the client hears why instead of a change that did nothing (the
    # served learning itself: tests/serve/test_learning_serve.py)
    for exp, why in ((EXP, "has no [learning] table"),):
        with serve_in_thread(exp, tmp_path / exp, overrides=["experiment.duration=0.1"]) as srv:
            c = connect(srv.url, srv.token)
            for action in ("freeze", "reset"):
                with pytest.raises(ServerRefused) as e:
                    c.learning(action)
                assert e.value.code == "invalid" and why in e.value.reason, e.value.reason
            with pytest.raises(ServerRefused) as e:
                c.learning("forget")
            assert e.value.code == "malformed"


def test_a_change_the_loop_did_not_take_is_withdrawn():
    from piezoctl.serve.live import LiveChange, LiveChanges

    live = LiveChanges(1e-4)
    live.bind("ref", "law")
    live.closed = True  # the loop is past its last sample
    assert live.post(LiveChange({"reference.offset": 1e-6}, "new", None), lambda: True) is None
    assert not live.slot and live.applied == [] and live.reference == "ref"
    live.closed = False
    live.slot.append(LiveChange({"reference.offset": 1e-6}, "new", None))
    assert live.take(7) == ("new", "law")
    assert live.applied[0]["sample"] == 7 and live.applied[0]["t"] == 7e-4
