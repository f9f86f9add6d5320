"""The learning feedforward in ``piezoctl serve`` (issue 21): the served loop (run's Python
loop) runs ``[learning]`` with the pz_ilc C, and the controlling client freezes, unfreezes
and resets it through the HTTP API (``POST /api/learning``, ``Client.learning``); each
action is validated, read back from the loop and recorded in ``log.meta.json``
``live_changes`` with the sample it acted from (a reset at a period boundary of the table).
On 8e7f357 every action was refused ("does not run [learning]") and the loop ran without
the learning. One served run of ``scan_sine_10hz_strong_learn_fb`` (1.0 s, lockstep inproc,
10 000 samples, period 1000, learning from sample 1000)."""

from __future__ import annotations

import json
import time

import pytest
from piezoctl.client import ServerRefused, connect
from piezoctl.serve import serve_in_thread

EXP = "scan_sine_10hz_strong_learn_fb"
N = 1000


def _until_samples(c, n: int) -> None:
    end = time.monotonic() + 60
    # 20 looks a second: the server refuses a client that reads more than 50 times a second
    # (HTTP 429), which a 5 ms poll did on a quiet machine
    while c.state()["samples"] < n and time.monotonic() < end:
        time.sleep(0.05)


@pytest.fixture(scope="module")
def served(tmp_path_factory):
    out = tmp_path_factory.mktemp("serve_learn")
    with serve_in_thread(EXP, out, overrides=["experiment.duration=1.0"]) as srv:
        c = connect(srv.url, srv.token)
        c.claim()
        with pytest.raises(ServerRefused) as idle:  # no run yet: nothing to freeze
            c.learning("freeze")
        c.start()
        _until_samples(c, 1500)
        got = {"idle": idle.value}
        got["freeze"] = c.learning("freeze")
        with pytest.raises(ServerRefused) as ref:  # the table is learned for this reference
            c.set_params({"reference.amplitude": 4e-6})
        got["ref"] = ref.value
        with pytest.raises(ServerRefused) as bad:
            c.learning("restart")
        got["bad"] = bad.value
        got["reset"] = c.learning("reset")
        got["state"] = c.wait()
    run = out / "run001"
    return got, json.loads((run / "log.meta.json").read_text()), \
        json.loads((run / "metrics.json").read_text()), run


def test_freeze_and_reset_are_taken_read_back_and_recorded(served):
    got, meta, metrics, run = served
    assert got["state"]["state"] == "completed", got["state"]
    fr, rs = got["freeze"], got["reset"]
    kf, kr = fr["live"]["sample"], rs["live"]["sample"]
    assert fr["learning"]["frozen"] == "frozen by the loop"
    assert fr["learning"]["frozen_at_sample"] == kf >= 1500
    # the reset waits for the table's next period boundary, then learns from zero
    assert kr > kf and (kr - N) % N == 0, (kf, kr)
    assert rs["learning"] == {"updates": 0, "frozen": "learning", "frozen_at_sample": None,
                              "table_peak_m": 0.0}
    assert [(m["sample"], m["set"]) for m in meta["live_changes"]] == [
        (kf, {"learning": "freeze"}), (kr, {"learning": "reset"})]
    assert meta["live_changes"][1]["read_back"]["learning"]["updates"] == 0
    rec = metrics["learning"]
    assert rec["actions"] == [{"sample": kf, "do": "freeze"}, {"sample": kr, "do": "reset"}]
    # after the reset every whole period teaches: 10 000 samples
    assert rec["updates"] == (10 * N - kr) // N and rec["frozen"] == "still learning"
    assert (run / "learning_table.csv").is_file()


def test_actions_are_refused_with_the_reason(served):
    got = served[0]
    assert got["idle"].code == "running" and "no run is under way" in got["idle"].reason
    assert got["bad"].code == "malformed"
    assert got["ref"].code == "invalid" and "learned for this reference" in got["ref"].reason
