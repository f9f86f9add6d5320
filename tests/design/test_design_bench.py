"""design --bench / --observer (issue 20 points 1, 2, 4): noise gains of the observer loop
against a seeded run through the chain, the refusal of a noisy design, a quick --auto on
the realistic bench, and every shipped bench design on the realistic bench."""

from __future__ import annotations

import csv
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
PZ = [str(Path(sys.executable).with_name("piezoctl"))]


def _pz(*args: str, cwd: Path | None = None, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run([*PZ, *args], capture_output=True, text=True, cwd=cwd or ROOT,
                          timeout=timeout, check=False)


def _log(path: Path) -> dict[str, np.ndarray]:
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    return {k: np.array([float(r[k]) for r in rows]) for k in ("t", "r", "y", "u")}


def test_noise_gains_agree_with_a_seeded_run_through_the_chain(tmp_path: Path) -> None:
    """Zero reference, realistic bench, strong_kalman: the Lyapunov figures of
    piezoctl.analysis.design.noise against the steady part (after 0.3 s) of a 1 s seeded run of
    `piezoctl run --transport inproc` (measured: 43.6 vs 44.4 mV, 0.100 vs 0.101 V).
    Tolerance 15 % on u rms and |du| p99, 15 % on the measured tip rms."""
    from piezoctl.analysis.design.noise import controller_noise_gains, load_bench
    from piezoctl.laws.controller import load_controller

    Ts = 1e-4
    g = controller_noise_gains(lambda: load_controller("icsmc_bench_strong", Ts),
                               "paper_strong", Ts, "strong_kalman", load_bench("realistic"))
    exp = tmp_path / "zero.toml"
    exp.write_text('[experiment]\nname = "zero"\nplant = "paper_strong"\n'
                   'controller = "icsmc_bench_strong"\nduration = 1.0\nrate_hz = 10000.0\n'
                   '[reference]\nkind = "zero"\n[disturbance]\nkind = "none"\n')
    r = _pz("run", str(exp), "--transport", "inproc", "--bench", "realistic", "--observer",
            "strong_kalman", "--out", str(tmp_path / "out"))
    assert r.returncode == 0, r.stderr
    d = _log(tmp_path / "out" / "log.csv")
    u, y = d["u"][3000:], d["y"][3000:]
    u_rms = float(np.std(u))
    du99 = float(np.percentile(np.abs(np.diff(u)), 99))
    tip = float(np.sqrt(np.mean((y - y.mean()) ** 2)))
    assert u_rms == pytest.approx(g.u_rms_V, rel=0.15)
    assert du99 == pytest.approx(g.du_p99_V, rel=0.15)
    assert tip == pytest.approx(g.tip_meas_rms_m, rel=0.15)
    # the goal figures of issue 20 that this design meets at zero reference
    assert u_rms <= 0.05 and du99 <= 0.5


def test_icsmc_auto_strong_noise_gain_is_what_the_bench_showed() -> None:
    """The ideal-bench design's noise gain through paper_kalman: ~7 V rms, |du| p99 ~19 V
    (the issue measured 6.5-7.3 V and 20 V on the bench)."""
    from piezoctl.analysis.design.noise import controller_noise_gains, load_bench
    from piezoctl.laws.controller import load_controller

    Ts = 1e-4
    g = controller_noise_gains(lambda: load_controller("icsmc_auto_strong", Ts),
                               "paper_strong", Ts, "paper_kalman", load_bench("realistic"))
    assert 5.0 < g.u_rms_V < 9.0
    assert 15.0 < g.du_p99_V < 25.0


def test_design_refuses_a_noisy_design(tmp_path: Path) -> None:
    """icsmc_auto_strong's poles, lambda and delta on the realistic bench: refused (exit 1),
    nothing written; with --force written, the verdict says so."""
    out = tmp_path / "noisy.toml"
    args = ["design", "--plant", "paper_strong", "--poles=-463.249,-996.623,-1275.9,-1786.27",
            "--lambda", "6.52229974e-06", "--delta", "0.04494113337", "--delta-d",
            "0.04494113337", "--bench", "realistic", "--out", str(out)]
    r = _pz(*args)
    assert r.returncode == 1, r.stdout + r.stderr
    assert not out.exists()
    assert "refused: sensor noise alone drives u to" in r.stdout
    assert "the slew rate" in r.stdout
    r = _pz(*args, "--force")
    assert r.returncode == 0, r.stderr
    text = out.read_text()
    assert 'verdict = "failed (written with --force)"' in text
    assert 'bench = "realistic"' in text and 'observer = "paper_kalman"' in text


def test_design_bench_option_errors(tmp_path: Path) -> None:
    r = _pz("design", "--plant", "paper_strong", "--bench", "nosuch.toml")
    assert r.returncode == 2
    assert "--bench" in r.stderr and "Traceback" not in r.stderr
    r = _pz("design", "--plant", "paper_strong", "--bench", "realistic", "--observer", "nosuch")
    assert r.returncode == 2
    assert "--observer" in r.stderr and "Traceback" not in r.stderr


def test_design_auto_on_the_realistic_bench_quick(tmp_path: Path) -> None:
    """A reduced --auto (1 generation, population 2 per parameter, 2 corners) on the
    realistic bench. design writes only what the chain check (piezoctl.analysis.robust_chain, the
    check of `robust --bench --observer`) passes: the fast feedback's hard 10 um step peaks
    the current beyond the target's ±102.4 uA, so it is refused (exit 1, no file); with
    --force the file is written, its [checked] table names the bench, the observer, the
    chain's verdicts and noise gains within the limits."""
    out = tmp_path / "quick.toml"
    args = ["design", "--auto", "--plant", "paper_strong", "--bench", "realistic",
            "--observer", "strong_kalman", "--rel-uncertainty", "0", "--budget", "1",
            "--popsize", "2", "--box", "k=0.1", "--noise-limit", "0.04", "--out", str(out)]
    r = _pz(*args)
    assert "u noise" in r.stdout and "<- chosen" in r.stdout, r.stdout + r.stderr
    assert "chain check" in r.stdout
    if r.returncode == 1:
        assert not out.exists()
        assert "refused by the chain check" in r.stdout
        r = _pz(*args, "--force")
    assert r.returncode == 0, r.stdout + r.stderr
    import tomllib

    chk = tomllib.loads(out.read_text())["checked"]
    assert chk["bench"] == "realistic" and chk["observer"] == "strong_kalman"
    assert chk["chain"].startswith("2 corners:")
    assert chk["noise"]["u_rms_V"] <= 0.04
    assert chk["noise"]["du_p99_V"] < 20.0 / 3


#: Every shipped experiment whose controller is a bench design, with its observer.
BENCH_DESIGNED = [("track_sine_1hz_strong", "strong_kalman"),
                  ("track_sine_5hz_strong", "strong_kalman")]


@pytest.mark.parametrize(("experiment", "observer"), BENCH_DESIGNED)
def test_shipped_bench_designs_run_on_the_realistic_bench(tmp_path: Path, experiment: str,
                                                          observer: str) -> None:
    """0.5 s of each through the chain: exit 0 (no fault, not noisy, not at the rail)."""
    r = _pz("run", experiment, "--transport", "inproc", "--bench", "realistic", "--observer",
            observer, "--set", "experiment.duration=0.5", "--out", str(tmp_path / "o"))
    assert r.returncode == 0, r.stdout + r.stderr
    d = _log(tmp_path / "o" / "log.csv")
    assert float(np.max(np.abs(d["u"]))) < 80.0
    assert float(np.std(np.diff(d["u"]))) < 0.5


#: Shipped experiments naming a design made for the ideal bench (the paper's poles
#: icsmc_strong, icsmc_robust), labelled so: on the realistic bench they run without a
#: fault, their verdict is noisy (exit 10: 0.44 V and 1.06 V rms through paper_kalman).
IDEAL_DESIGNED = ["sine_icsmc_robust", "hysteresis_strong_icsmc",
                  "hysteresis_strong_icsmc_nofhat"]


@pytest.mark.parametrize("experiment", IDEAL_DESIGNED)
def test_ideal_bench_designs_run_on_the_realistic_bench_without_a_fault(
        tmp_path: Path, experiment: str) -> None:
    r = _pz("run", experiment, "--transport", "inproc", "--bench", "realistic", "--observer",
            "paper_kalman", "--set", "experiment.duration=0.5", "--out", str(tmp_path / "o"))
    assert r.returncode in (0, 10), r.stdout + r.stderr
    assert "fault" not in r.stderr.lower()
    d = _log(tmp_path / "o" / "log.csv")
    assert len(d["u"]) == 5000 and float(np.max(np.abs(d["u"]))) < 80.0


def test_design_loop_realtime_sets_the_command_delay(tmp_path: Path) -> None:
    """--loop realtime: one period of command delay in the noise loop, the check and the
    chain; the file records loop and command_delay (lockstep and target: 0)."""
    import tomllib

    out = tmp_path / "rt.toml"
    r = _pz("design", "--plant", "paper_strong",
            "--poles=-68.7055,-89.6841+200.755j,-89.6841-200.755j,-525.926", "--lambda",
            "1e-6", "--bench", "realistic", "--loop", "realtime", "--observer",
            "strong_kalman", "--box", "k=0.1", "--out", str(out))
    assert r.returncode == 0, r.stdout + r.stderr
    assert "(realtime, 1-period delay)" in r.stdout
    chk = tomllib.loads(out.read_text())["checked"]
    assert chk["loop"] == "realtime" and chk["command_delay"] == 1
