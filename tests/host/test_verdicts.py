"""Honest verdicts: a run says whether its loop is ok, unstable, saturated or not settled,
and the exit code says which (one table, in every --help and the README)."""

from __future__ import annotations

import json
import re
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from piezoctl.analysis.robust import PARAMETERS
from piezoctl.cli import main
from piezoctl.commands import COMMANDS
from piezoctl.engines.sim import simulate
from piezoctl.exitcodes import TABLE
from piezoctl.logs.recorder import read_log
from piezoctl.logs.verdict import sim_verdict
from piezoctl_core.config import config_dir
from piezoctl_core.experiment import Experiment, Reference
from piezoctl_emulator.presets import load_plant

ROOT = config_dir().parent


def _log(u, y=None):
    n = len(u)
    z = np.zeros(n)
    return {"u": np.asarray(u, float), "y": z if y is None else np.asarray(y, float),
            "q": z, "qdot": z, "Q": z, "Qdot": z}


def test_sim_verdict_rules():
    n = 1000
    assert sim_verdict(_log(np.zeros(n)), 80.0).kind == "ok"
    u = np.zeros(n)
    u[-100:][:60] = 80.0  # 60 % of the last 10 % at the rail
    assert sim_verdict(_log(u), 80.0).kind == "saturated"
    u[-100:][:60] = 0.0
    u[-100:][:40] = -80.0  # 40 %: not saturated
    assert sim_verdict(_log(u), 80.0).kind == "ok"
    y = np.zeros(n)
    y[500] = np.nan
    assert sim_verdict(_log(np.zeros(n), y), 80.0).kind == "unstable"
    y[500] = 1.5e-3  # beyond the ±1 mm sensor range
    assert sim_verdict(_log(np.zeros(n), y), 80.0).kind == "unstable"


def _exp_file(tmp_path: Path, rate: float) -> Path:
    text = (ROOT / "config/experiments/paper_step_disturbance.toml").read_text()
    text = re.sub(r"^rate_hz = .*$", f"rate_hz = {rate}", text, flags=re.M)
    p = tmp_path / f"paper_{int(rate)}.toml"
    p.write_text(text)
    return p


def test_sim_at_1khz_is_saturated_with_exit_7(tmp_path, capsys):
    """icsmc_paper at 1 kHz: the loop limit-cycles between the rails; not exit 0."""
    out = tmp_path / "o"
    assert main(["sim", str(_exp_file(tmp_path, 1000.0)), "--out", str(out), "--quiet"]) == 7
    assert "verdict: saturated" in capsys.readouterr().out
    m = json.loads((out / "metrics.json").read_text())
    assert m["verdict"] == "saturated" and m["verdict_exit_code"] == 7
    u = read_log(out / "log.csv")["u"][-500:]  # independently: the last 10 %
    assert np.mean(np.abs(u) >= 80.0 * (1 - 1e-6)) > 0.5
    assert u.max() == pytest.approx(80.0) and u.min() == pytest.approx(-80.0)


def test_sim_at_10khz_is_ok(tmp_path, capsys):
    text = _exp_file(tmp_path, 10000.0).read_text().replace("duration = 5.0", "duration = 0.5")
    (tmp_path / "short.toml").write_text(text)
    assert main(["sim", str(tmp_path / "short.toml"), "--out", str(tmp_path / "o"),
                 "--quiet"]) == 0
    assert json.loads((tmp_path / "o" / "metrics.json").read_text())["verdict"] == "ok"


def test_diverging_loop_is_unstable_with_exit_6(tmp_path, capsys):
    """A statically unstable plant (k1 k3 > k k2) left open loop runs away."""
    plant = (ROOT / "config/plants/paper.toml").read_text()
    plant = re.sub(r"^k3 = .*$", "k3 = -1.0e6", plant, flags=re.M)
    (tmp_path / "plant.toml").write_text(re.sub(r"^preset = .*$", 'preset = "none"', plant,
                                                flags=re.M))
    (tmp_path / "exp.toml").write_text(
        '[experiment]\nname = "diverging"\nplant = "plant.toml"\ncontroller = "open_loop"\n'
        'duration = 0.1\nrate_hz = 10000.0\n[reference]\nkind = "zero"\n'
        "[initial]\nx0 = [1.0e-6, 0.0, 0.0, 0.0]\n")
    out = tmp_path / "o"
    assert main(["sim", str(tmp_path / "exp.toml"), "--out", str(out), "--quiet"]) == 6
    assert "verdict: unstable" in capsys.readouterr().out
    assert json.loads((out / "metrics.json").read_text())["verdict"] == "unstable"
    assert np.max(np.abs(read_log(out / "log.csv")["y"])) > 1e-3


def test_robust_table5_tells_unstable_from_slow(tmp_path, capsys):
    """The Table 5 design: 64 corners linearly unstable, 64 stable but too slow for the
    2 s run (slowest pole ~0.48 rad/s), not "128 unstable"."""
    out = tmp_path / "r"
    assert main(["robust", "icsmc_paper", "--out", str(out), "--quiet"]) == 6
    text = capsys.readouterr().out
    assert "256 corners: 128 ok, 64 unstable, 0 saturated, 64 not settled" in text
    rows = [ln.split() for ln in (out / "corners.txt").read_text().splitlines()[2:]]
    slow = [r for r in rows if r[-2:] == ["not", "settled"]]
    bad = [r for r in rows if r[-1] == "unstable"]
    assert len(slow) == 64 and len(bad) == 64
    assert all(float(r[9]) < 1.0 and float(r[10]) < 1.0 for r in slow)  # rho < 1, < 1 rad/s
    assert all(float(r[9]) >= 1.0 for r in bad)
    # a "not settled" corner does settle when given the time its pole asks for
    labels = slow[0][1:9]
    factors = {p: (1.1 if s.endswith("+") else 0.9) for p, s in zip(PARAMETERS, labels,
                                                                      strict=True)}
    nominal, hyst = load_plant("paper")
    params = replace(nominal, **{p: getattr(nominal, p) * f for p, f in factors.items()})
    exp = replace(Experiment.load("paper_step_disturbance"), duration=14.0,
                  disturbance={"kind": "none"}, reference=Reference("step", 1e-5, 0.1))
    log = simulate(exp, plant=(params, hyst.copy())).log
    tail = log["t"] >= 12.6
    assert np.max(np.abs(log["r"] - log["y"])[tail]) < 0.02 * 1e-5
    assert sim_verdict(log, 80.0).kind == "ok"


def test_robust_only_slow_corners_exit_8(tmp_path, capsys):
    """The redesign is stable everywhere; a run too short to settle is 'not settled' (8)."""
    assert main(["robust", "icsmc_robust", "--duration", "0.13", "--out", str(tmp_path),
                 "--quiet"]) == 8
    assert "0 unstable, 0 saturated, 256 not settled" in capsys.readouterr().out


def test_exit_code_table_in_every_help_and_the_readme(capsys):
    readme = (ROOT / "README.md").read_text()
    for cmd in COMMANDS:
        assert main([cmd, "--help"]) == 0
        out = capsys.readouterr().out
        assert "exit codes:" in out, cmd
        for code, text in TABLE:
            assert re.search(rf"^\s+{code}\s+{re.escape(text)}$", out, re.M), (cmd, code)
    for code, text in TABLE:
        assert f"| {code} | {text} |" in readme, code
    codes = [c for c, _ in TABLE]
    assert len(set(codes)) == len(codes)


def test_run_gets_the_same_verdict(tmp_path, capsys, monkeypatch):
    """`run` over inproc at 1 kHz completes (exit 0 from the loop) but sits at the rails:
    the verdict turns it into exit 7. The bench's wall-clock watchdog is set to its 1 s
    maximum so a loaded machine cannot stop the lockstep run first (issue 8.1)."""
    import piezoctl_emulator.bench as bench

    orig = bench.EmulatedBench.__init__

    def init(self, experiment, devices=None, clock="lockstep", watchdog_ms=20.0, **k):
        orig(self, experiment, devices, clock, 1000.0, **k)

    monkeypatch.setattr(bench.EmulatedBench, "__init__", init)
    exp = _exp_file(tmp_path, 1000.0)
    exp.write_text(exp.read_text().replace("duration = 5.0", "duration = 1.0"))
    out = tmp_path / "o"
    assert main(["run", str(exp), "--transport", "inproc", "--out", str(out), "--quiet"]) == 7
    text = capsys.readouterr().out
    assert "exit 0: completed" in text and "verdict: saturated" in text
    m = json.loads((out / "metrics.json").read_text())
    assert m["verdict"] == "saturated" and m["exit_code"] == 0
