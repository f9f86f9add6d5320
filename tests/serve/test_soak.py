"""A short soak of ``piezoctl serve`` (benchmarks/bench_serve.py runs the full one: 10
viewers x 10 min): 60 s of bench time at 2 kHz in lockstep, 4 viewers on the stream and a
misbehaving client every 0.1 s of wall time (dropped, stalled, flooding, garbage,
oversized, no token, a second controller), side by side with ``piezoctl run`` of the same
experiment. Nothing is lost in the record, the loop misses nothing more than without the
server (lockstep: the two records are the same to the bit), every viewer got the whole
run, every misbehaving client was refused and logged."""

from __future__ import annotations

from benchmarks.bench_serve import BAD_KINDS, soak


def test_short_soak_nothing_lost_nothing_changed(tmp_path):
    r = soak(tmp_path, seconds=60.0, rate_hz=2000.0, clock="lockstep", viewers=4, every=0.1)
    assert r["misbehaving_errors"] == []
    assert all(r["misbehaving_clients"][k] >= 1 for k in BAD_KINDS), r["misbehaving_clients"]
    assert r["served"]["exit_code"] == r["run"]["exit_code"] == 0
    assert r["served_rows"] == r["run_rows"] == r["samples_planned"] == 120_000
    assert r["served"]["missed_samples"] == r["run"]["missed_samples"] == 0
    assert r["served_gaps_vs_count"] == 0
    assert r["records_equal"] is True
    assert r["viewer_last_samples"] == [120_000] * 4 and r["viewer_seq_gaps"] == [0] * 4
    assert r["refusals_logged"] >= sum(r["misbehaving_clients"].values())
    assert r["server_exit"] == 130 and r["final_state"] == "completed"
