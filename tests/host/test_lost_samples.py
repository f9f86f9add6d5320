"""Lost samples are never "ok" (issue 18 point 4): the verdict's thresholds on synthetic
logs, a run that really loses samples (a real-time bench on bench time that drops
Measurement frames by index: deterministic, no wall-time dependence) ending degraded with
exit 9 and its count in the summary and metrics.json, the gaps in the plot, and one
definition of a deadline miss (0 in lockstep, in the live view as in the summary)."""

from __future__ import annotations

import json
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import replace

import numpy as np
import pytest
from piezoctl.cli import main
from piezoctl.exitcodes import EXIT_DEGRADED, EXIT_OK
from piezoctl.logs.verdict import (
    MISSED_FRACTION_LIMIT,
    MISSED_GAP_LIMIT,
    deadline_misses,
    run_verdict,
    sample_loss,
    sim_verdict,
)
from piezoctl_core.experiment import Experiment

TS = 1e-4
N = 10_000


def _log(k: np.ndarray) -> dict[str, np.ndarray]:
    """A quiet log (everything 0) with rows at the sample indices ``k``."""
    z = np.zeros(k.size)
    return {"t": k * TS, "r": z, "y": z, "u": z, "q": z, "qdot": z, "Q": z, "Qdot": z}


def _without(*gaps: tuple[int, int]) -> np.ndarray:
    k = np.ones(N, bool)
    for k0, length in gaps:
        k[k0:k0 + length] = False
    return np.flatnonzero(k)


def test_thresholds_are_the_stated_ones():
    assert MISSED_FRACTION_LIMIT == 0.01 and MISSED_GAP_LIMIT == 10


@pytest.mark.parametrize(("gaps", "kind"), [
    ((), "ok"),
    # the fraction: 1 % of 10000 = 100 missed in gaps of 10 is allowed, 101 is not
    (tuple((100 + 200 * i, 10) for i in range(10)), "ok"),
    (tuple((100 + 200 * i, 10) for i in range(10)) + ((5000, 1),), "degraded"),
    # the longest gap: 10 periods is allowed, 11 is not (however few samples in all)
    (((4000, 10),), "ok"),
    (((4000, 11),), "degraded"),
])
def test_verdict_on_synthetic_logs(gaps, kind):
    k = _without(*gaps)
    v = run_verdict(_log(k), 80.0, TS, N)
    assert v.kind == kind, v.reason
    assert v.exit_code == (EXIT_DEGRADED if kind == "degraded" else EXIT_OK)
    loss = sample_loss(k * TS, TS, N)
    assert loss.missed == sum(g for _, g in gaps) and loss.gaps == tuple(sorted(gaps))


def test_a_lost_tail_and_head_count():
    """Samples that never came at the start or the end of a completed run are missed."""
    loss = sample_loss(np.arange(3, N - 20) * TS, TS, N)
    assert (loss.missed, loss.gaps, loss.longest_gap) == (23, ((0, 3), (N - 20, 20)), 20)
    assert run_verdict(_log(np.arange(3, N - 20)), 80.0, TS, N).kind == "degraded"


def test_one_deadline_miss_definition():
    lat = np.array([0.5, 1.5, 2.0, 0.9]) * TS
    assert deadline_misses(lat, TS, "realtime") == 2
    assert deadline_misses(lat, TS, "lockstep") == 0  # no deadlines in lockstep


def test_live_view_counts_misses_as_the_summary():
    """The live view's count is :func:`deadline_misses` (it counted latency > Ts in
    lockstep too: 46-100 misses where the summary said 0)."""
    from piezoctl.logs.live import LiveFeed

    block = np.zeros((4, 16))
    block[:, 15] = np.array([0.5, 1.5, 2.0, 0.9]) * TS
    for clock, want in (("lockstep", 0), ("realtime", 2)):
        live = LiveFeed("status", TS, "test", clock=clock, quiet=True)
        try:
            live(block)
            assert live.misses == want
        finally:
            live.close()


def test_lockstep_live_view_misses_zero_as_summary(tmp_path):
    png = tmp_path / "live.png"
    out = tmp_path / "run"
    assert main(["run", "paper_step_disturbance", "--transport", "inproc", "--duration",
                 "0.2", "--out", str(out), "--quiet", "--live", str(png)]) == 0
    live = json.loads((tmp_path / "live.png.json").read_text())
    m = json.loads((out / "metrics.json").read_text())
    assert live["samples"] == m["n_samples"] == 2000
    assert live["deadline_misses"] == m["deadline_misses"] == 0


# --- a run that really loses samples ----------------------------------------------------

@contextmanager
def _served_path(bench) -> Iterator[str]:
    """``bench`` behind a pty served from a thread of this process; yields the pty path."""
    from piezoctl_emulator.servers import SerialServer

    server = SerialServer(bench, "pty", exit_after_idle=30.0)
    th = threading.Thread(target=server.serve_forever, daemon=True)
    th.start()
    try:
        yield server.path
    finally:
        server.stop()
        th.join(10)


def _lossy_run(tmp_path, skip: dict[int, int], capsys) -> tuple[int, str, dict]:
    """`piezoctl run --clock realtime` against a real-time bench on bench time that loses
    ``skip[k]`` Measurements after command k (tests.host.test_rtloop._Lossy)."""
    from piezoctl_emulator.bench import EmulatedBench
    from piezoctl_emulator.devices import DeviceConfig

    from tests.host.test_rtloop import _Lossy

    exp = replace(Experiment.load("paper_step_disturbance"), duration=0.5)
    bench = EmulatedBench(exp, DeviceConfig.ideal(), clock="lockstep", watchdog_ms=1000)
    out = tmp_path / "run"
    capsys.readouterr()
    with _served_path(_Lossy(bench, skip)) as path:
        code = main(["run", "paper_step_disturbance", "--duration", "0.5", "--transport",
                     f"serial:{path}@4000000", "--clock", "realtime", "--link-timeout", "5",
                     "--out", str(out), "--quiet"])
    return code, capsys.readouterr().out, json.loads((out / "metrics.json").read_text())


def test_lost_samples_end_degraded_with_the_count(tmp_path, capsys):
    skip = {k: 3 for k in range(50, 4900, 97)}  # 50 gaps of 3: 150 of 5000 = 3 %
    missed = 3 * len(skip)
    assert missed == 150
    code, text, m = _lossy_run(tmp_path, skip, capsys)
    assert code == EXIT_DEGRADED, text  # was 0, "verdict: ok"
    assert f"missed samples {missed} (3.00%, longest gap 3 periods), queue overflows 0" in text
    assert "verdict: degraded" in text
    assert (m["missed_samples"], m["longest_gap_periods"], m["sample_gaps"]) == \
        (missed, 3, len(skip))
    assert m["verdict"] == "degraded" and m["verdict_exit_code"] == EXIT_DEGRADED
    assert m["bench"]["clock"] == "realtime"


def test_one_long_gap_is_degraded_a_few_short_ones_are_not(tmp_path, capsys):
    code, text, m = _lossy_run(tmp_path, {1000: 2, 2000: 3}, capsys)
    assert code == EXIT_OK and "verdict: ok" in text, text
    assert "missed samples 5 (0.10%, longest gap 3 periods)" in text
    code, text, m = _lossy_run(tmp_path, {1000: 2, 2000: 11}, capsys)
    assert code == EXIT_DEGRADED, text
    assert m["missed_samples"] == 13 and m["longest_gap_periods"] == 11


def test_plot_shades_gaps_and_not_an_unapplied_disturbance():
    from piezoctl.logs.plots import run_figure

    base = Experiment.load("paper_step_disturbance")
    exp = replace(base, disturbance={**base.disturbance, "t0": 0.5})  # inside the 1 s log
    k = _without((100, 5), (3000, 20))
    log = _log(k)
    fig = run_figure(log, "t", 80.0, exp=exp, gaps=sample_loss(log["t"], TS).gaps, Ts=TS,
                     show_disturbance=False)
    gids = [a.get_gid() for ax in fig.axes for a in ax.get_children()]
    assert gids.count("gap") == 2 * 3  # two gaps on each of the three time axes
    assert "onset" not in gids and "F_m" not in [ax.get_gid() for ax in fig.axes]
    with_dist = run_figure(log, "t", 80.0, exp=exp)
    assert "onset" in [a.get_gid() for ax in with_dist.axes for a in ax.get_children()]


def test_sim_verdict_judges_only_logged_columns():
    """Point 5: a column the engine does not log is not read; NaN in a logged one is
    divergence."""
    log = _log(np.arange(100))
    for c in ("q", "qdot", "Q", "Qdot"):
        log[c] = np.full(100, np.nan)
    assert sim_verdict(log, 80.0).kind == "unstable"
    assert sim_verdict(log, 80.0, ("q", "qdot", "Q", "Qdot")).kind == "ok"
    log["y"] = log["y"].copy()
    log["y"][50] = np.nan
    assert sim_verdict(log, 80.0, ("q", "qdot", "Q", "Qdot")).kind == "unstable"
    log["y"][50] = 0.0
    log["q"] = np.zeros(100)
    log["q"][7] = np.nan
    assert sim_verdict(log, 80.0, ("qdot", "Q", "Qdot")).kind == "unstable"
