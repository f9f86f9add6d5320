"""The chain check runs a feedforward law (kind ``icsmc_ff``) as sim and run run it: the
step smoothed over ``[feedforward] smooth_s`` with its derivatives and the nominal inverse
(issue 20: robust, design and sim agree for the ff kinds). On 5bafb77 the chain fed the
ff law the hard step with zero derivatives: icsmc_bench_strong_ff peaked the current at
~475 uA in every corner (256 out of range) while ``run`` of the same step gave 62 uA."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

import pytest
from piezoctl.cli import main
from piezoctl.exitcodes import EXIT_OK

ROOT = Path(__file__).resolve().parents[2]
CHAIN = ["--plant", "paper_strong", "--bench", "realistic", "--observer", "strong_kalman"]


def test_robust_ff_through_the_chain_agrees_with_run(tmp_path: Path) -> None:
    """``robust icsmc_bench_strong_ff`` through the chain (256 corners of 0.5 s) against
    ``run --transport inproc --bench realistic`` of the same 10 um step on the nominal
    plant: every corner ok, its peak current within 20 % of the run's (measured: corners
    58-72 uA, run 61.7 uA; on 5bafb77 434-475 uA, 0/256 ok); the nominal corner of
    check_chain is the run's loop to the bit (the same peak |u|, 9.7407 V, and u noise)."""
    from piezoctl.analysis.robust_chain import check_chain

    rob = tmp_path / "rob"
    rc = main(["robust", "icsmc_bench_strong_ff", *CHAIN, "--duration", "0.5",
               "--out", str(rob), "-q"])
    res = json.loads((rob / "robust.json").read_text())
    run = tmp_path / "run"
    rc_run = main(["run", "paper_step_disturbance", "--transport", "inproc",
                   "--bench", "realistic", "--observer", "strong_kalman", "--front-end",
                   "target", "--set", "experiment.controller=icsmc_bench_strong_ff",
                   "--set", "experiment.plant=paper_strong",
                   "--set", "disturbance.amplitude=0", "--duration", "0.5",
                   "--out", str(run), "-q"])
    m = json.loads((run / "metrics.json").read_text())
    assert rc_run == EXIT_OK and m["verdict"] == "ok"
    i_run = m["peak_current_A"]
    assert 50e-6 < i_run < 80e-6
    peaks = [c["peak_current_A"] for c in res["corners"]]
    assert len(peaks) == 256
    assert max(peaks) <= 1.2 * i_run and min(peaks) >= 0.8 * i_run, (min(peaks), max(peaks),
                                                                    i_run)
    assert res["counts"]["ok"] == 256 and rc == EXIT_OK
    nom = check_chain("icsmc_bench_strong_ff", "paper_strong", bench="realistic",
                      observer="strong_kalman", rel={}, duration_s=0.5)
    assert len(nom.corners) == 1
    assert nom.corners[0].peak_abs_u_V == pytest.approx(m["peak_abs_u_V"], rel=1e-12)
    assert nom.corners[0].u_noise_V == pytest.approx(m["u_noise_V"], rel=1e-9)


# the stiffer --auto design of 5ec52c6 (0.11 / 0.34 / 0.41 % at 1 / 10 / 50 Hz): its
# feedback's hard 10 um step peaks the current at 181 uA, the feedforward law's smoothed
# step at ~64 uA
STIFF = ["--poles=-170.713,-38.6479+225.451j,-38.6479-225.451j,-444.446",
         "--lambda", "3.298016806e-07", "--delta", "0.6713620111",
         "--delta-d", "0.6713620111", "--rel-uncertainty", "0", "--box", "k=0.1"]


def test_design_feedforward_chain_checks_the_law_it_writes(tmp_path: Path) -> None:
    """``design --feedforward`` chain-checks the icsmc_ff file it writes: the stiff design
    passes (written, [checked] chain 2 of 2 ok; on 5bafb77 refused, exit 1: the chain ran
    its feedback's hard step, 181 uA); without --feedforward the same feedback law is
    refused (exit 1, out of range, nothing written)."""
    ff = tmp_path / "ff.toml"
    rc = main(["design", *CHAIN, *STIFF, "--feedforward", "--ff-smooth", "0.08",
               "--out", str(ff)])
    assert rc == EXIT_OK and ff.exists()
    doc = tomllib.loads(ff.read_text())
    assert doc["controller"]["kind"] == "icsmc_ff"
    assert doc["checked"]["chain"].startswith("2 corners: 2 ok")
    fb = tmp_path / "fb.toml"
    rc_fb = main(["design", *CHAIN, *STIFF, "--out", str(fb)])
    assert rc_fb == 1 and not fb.exists()


def test_auto_step_current_judges_the_law_written(tmp_path: Path) -> None:
    """``design --auto --feedforward``'s step-current limit (90 % of the target's
    ±102.4 uA) runs the feedforward law along its smoothed step, the step the chain check
    gives it: the stiff design passes with it (61 uA, full state) and is refused as
    feedback alone (its hard step, 177 uA). On 5bafb77 the limit always ran the hard
    step."""
    from types import SimpleNamespace

    from piezoctl.analysis.design import Uncertainty
    from piezoctl.analysis.design.auto import _Evaluator
    from piezoctl.analysis.design.icsmc import write_controller_toml
    from piezoctl.logs.verdict import FrontEnd
    from piezoctl_core.experiment import Reference

    poles = (-170.713, complex(-38.6479, 225.451), complex(-38.6479, -225.451), -444.446)
    chain = SimpleNamespace(bench=SimpleNamespace(front_end=FrontEnd.target()))
    ev = _Evaluator("paper_strong", 1e4, {"k": 0.1}, Reference("sine", 1e-5, 0.0, 10.0), 2.0,
                    {"u_limit": 80.0, "uncertainty": Uncertainty.uniform(0.0)}, tmp_path,
                    chain=chain,
                    ff_smooth=0.08)
    ev._last_design = ev.design(poles, 3.298016806e-07, 0.6713620111)
    path = write_controller_toml(tmp_path / "c.toml", ev._last_design)
    assert ev._step_current(path) == ()
    ev.ff_smooth = None
    (why,) = ev._step_current(path)
    assert "hard 10 um step peaks the current at 1" in why, why
