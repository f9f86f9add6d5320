"""One check through the chain (issue 20 point 3): the "noisy" and "out of range" verdicts
on synthetic logs just under and over each limit, the C loop with the bench's devices
giving the inproc bench's run to the bit, and the corners of a small box through the
realistic bench and paper_kalman: icsmc_auto_strong noisy (exit 10), lqr_paper ok."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest
from piezoctl.cli import main
from piezoctl.exitcodes import EXIT_NOISY, EXIT_OK, EXIT_OUT_OF_RANGE
from piezoctl.logs.verdict import (
    EXIT_CODES,
    NOISY,
    OUT_OF_RANGE,
    SATURATED,
    SLEW_FRACTION_LIMIT,
    U_NOISE_LIMIT_V,
    FrontEnd,
    Verdict,
    noise_verdict,
    range_verdict,
    u_noise_rms,
    with_flags,
    worst,
)

TS = 1e-4
N = 20_000
ROOT = Path(__file__).resolve().parents[2]


def _noisy_sine(rms: float, f: float = 50.0, amp: float = 60.0, seed: int = 1) -> np.ndarray:
    t = np.arange(N) * TS
    return amp * np.sin(2 * np.pi * f * t) + rms * np.random.default_rng(seed).standard_normal(N)


@pytest.mark.parametrize("scale,flagged", [(0.9, False), (1.1, True)])
def test_noise_limit_on_a_50hz_sine(scale: float, flagged: bool) -> None:
    """A 60 V, 50 Hz command (tracking) with white noise at 0.9 / 1.1 x the limit: the
    sine is not noise (the low-pass follows it), the noise is measured to within 5 %."""
    u = _noisy_sine(scale * U_NOISE_LIMIT_V)
    rms = u_noise_rms(u, TS, f_ref=50.0)
    assert rms == pytest.approx(scale * U_NOISE_LIMIT_V, rel=0.05)
    v = noise_verdict(u, TS, f_ref=50.0)
    assert (v is not None) == flagged
    if flagged:
        assert v.kind == NOISY and v.exit_code == EXIT_NOISY == 10


def test_noise_ignores_a_step_edge_and_counts_zero_reference_noise() -> None:
    """A 10 V step in u (a step reference) adds nothing; on a zero reference the figure is
    the rms of u."""
    rng = np.random.default_rng(2)
    w = 0.04 * rng.standard_normal(N)
    u = w + np.where(np.arange(N) >= N // 2, 10.0, 0.0)
    assert u_noise_rms(u, TS) == pytest.approx(0.04, rel=0.05)
    assert u_noise_rms(w, TS) == pytest.approx(float(np.sqrt(np.mean(w**2))), rel=0.05)
    assert noise_verdict(u, TS) is None
    assert noise_verdict(7.0 * rng.standard_normal(N), TS).kind == NOISY


@pytest.mark.parametrize("frac,flagged", [(SLEW_FRACTION_LIMIT / 2, False),
                                          (SLEW_FRACTION_LIMIT * 2, True)])
def test_slew_limit(frac: float, flagged: bool) -> None:
    """Jumps of 30 V per sample (beyond 0.2 V/us x 0.1 ms = 20 V) on 0.5 % / 2 % of the
    samples: out of range only above 1 %."""
    u = np.zeros(N)
    k = np.arange(0, N - 1, int(round(1 / frac)))[: int(frac * (N - 1))]
    u[k] = 30.0
    du_over = np.mean(np.abs(np.diff(u)) > 20.0)
    assert (du_over > SLEW_FRACTION_LIMIT) == flagged
    v = range_verdict(u, TS, slew_v_per_s=2e5)
    assert (v is not None) == flagged
    if flagged:
        assert v.kind == OUT_OF_RANGE and v.exit_code == EXIT_OUT_OF_RANGE == 11
    assert range_verdict(u, TS) is None  # an ideal amplifier has no slew rate


@pytest.mark.parametrize("channel,limit", [("tip", "tip_m"), ("charge", "charge_c"),
                                           ("current", "current_a")])
def test_front_end_ranges(channel: str, limit: str) -> None:
    """One reading just beyond the target front end's range is out of range; just inside
    is not."""
    fe = FrontEnd.target()
    lim = getattr(fe, limit)
    assert lim == pytest.approx({"tip_m": 25.6e-6, "charge_c": 10.24e-6,
                                 "current_a": 102.4e-6}[limit], rel=1e-3)
    u = np.zeros(N)
    x = np.zeros(N)
    x[N // 3] = -0.999 * lim
    assert range_verdict(u, TS, channels={channel: x}, front_end=fe) is None
    x[N // 2] = 1.001 * lim
    v = range_verdict(u, TS, channels={channel: x}, front_end=fe)
    assert v is not None and v.kind == OUT_OF_RANGE
    assert f"at sample {N // 2}" in v.reason and channel in v.reason


def test_precedence() -> None:
    """unstable > noisy > out of range > saturated > not settled; the exit code is the
    first's and the reason names the others."""
    sat, noisy = Verdict(SATURATED, "rails"), Verdict(NOISY, "7 V rms")
    oor = Verdict(OUT_OF_RANGE, "current")
    v = with_flags(sat, noisy, oor)
    assert v.kind == NOISY and "out of range: current" in v.reason and "saturated" in v.reason
    assert worst([sat, oor]) == OUT_OF_RANGE
    assert EXIT_CODES[worst([sat, oor, noisy])] == EXIT_NOISY
    assert with_flags(Verdict("ok", "fine"), None, None).kind == "ok"


def test_c_loop_with_devices_is_the_inproc_bench(tmp_path: Path) -> None:
    """The C loop with the realistic devices gives `piezoctl run --transport inproc
    --bench realistic` (lockstep, the README's command) to the bit: the commands, the tip
    readings and the estimates."""
    from piezoctl.engines.batch import disturbance_series, reference_series, run_batch
    from piezoctl.laws.controller import load_controller
    from piezoctl.observer import load_observer
    from piezoctl_core.experiment import Experiment
    from piezoctl_emulator.devices import DeviceConfig
    from piezoctl_emulator.disturbance import make_disturbance
    from piezoctl_emulator.presets import load_plant

    out = tmp_path / "run"
    sets = ["experiment.duration=0.3", "experiment.controller=lqr_paper",
            "experiment.plant=paper_strong"]
    code = main(["run", str(ROOT / "config/experiments/paper_step_disturbance_observer.toml"),
                 "--transport", "inproc", "--bench", "realistic", "--out", str(out), "-q",
                 *[a for s in sets for a in ("--set", s)]])
    assert code == EXIT_OK
    with (out / "log.csv").open() as f:
        rows = list(csv.DictReader(f))
    exp = Experiment.load("paper_step_disturbance_observer",
                          dict(s.split("=") for s in sets) | {"experiment.duration": 0.3})
    Ts, n = exp.Ts, exp.n_steps
    params, hyst = load_plant(exp.plant)
    obs = load_observer("paper_kalman", Ts)
    obs.reset()
    run = run_batch(load_controller(exp.controller, Ts), obs, params, hyst.copy(), Ts=Ts, n=n,
                    substeps=exp.substeps, x0=exp.x0, r=reference_series(exp.reference, n, Ts),
                    f_m=disturbance_series(make_disturbance(exp.disturbance, Ts), n, Ts),
                    devices=DeviceConfig.realistic(), timing=False)
    assert len(rows) == n
    log = run.log()
    for col, ours in (("u", log["u"]), ("y", run.meas[:, 0]), ("q", log["q"]),
                      ("Qdot", log["Qdot"])):
        theirs = np.array([float(r[col]) for r in rows])
        assert np.array_equal(theirs, ours), col
    assert np.max(np.abs(run.meas[:, 0] - log["y"])) > 0  # the readings are noisy


def test_chain_flags_the_noisy_design_and_passes_lqr() -> None:
    """Through realistic + paper_kalman on paper_strong, 4 corners (m, k at ±10 %):
    icsmc_auto_strong is noisy in every corner (7 V rms and more), lqr_paper ok in all
    (39 mV rms, under the 50 mV limit)."""
    from piezoctl.analysis.robust_chain import check_chain

    box = {"m": 0.1, "k": 0.1}
    noisy = check_chain("icsmc_auto_strong", "paper_strong", rel=box, duration_s=0.5)
    assert [c.verdict.kind for c in noisy.corners] == [NOISY] * 4
    assert min(c.u_noise_V for c in noisy.corners) > 5.0
    assert noisy.worst() == NOISY and EXIT_CODES[noisy.worst()] == EXIT_NOISY
    ok = check_chain("lqr_paper", "paper_strong", rel=box, duration_s=0.5)
    assert ok.passed, ok.table()
    assert all(0.03 < c.u_noise_V < U_NOISE_LIMIT_V for c in ok.corners)
    assert all(c.peak_current_A < FrontEnd.target().current_a for c in ok.corners)
    assert json.loads(json.dumps(ok.as_dict()))["verdict"] == "ok"
    assert not math.isnan(ok.wall_time_s)



@pytest.mark.parametrize("ctrl,code,kind", [("icsmc_auto_strong", EXIT_NOISY, NOISY),
                                            ("lqr_paper", EXIT_OK, "ok")])
def test_robust_cli_through_the_chain(tmp_path: Path, capsys: pytest.CaptureFixture,
                                      ctrl: str, code: int, kind: str) -> None:
    """`piezoctl robust CTRL --plant paper_strong --bench realistic --observer paper_kalman`
    (256 corners, short runs): exit 10 for the noisy design, 0 for lqr_paper; robust.json
    has every corner with its figures."""
    out = tmp_path / ctrl
    rc = main(["robust", ctrl, "--plant", "paper_strong", "--bench", "realistic",
               "--observer", "paper_kalman", "--duration", "1.0", "--out", str(out), "-q"])
    assert rc == code
    text = capsys.readouterr().out
    assert f"verdict: {kind} (256 corners:" in text
    data = json.loads((out / "robust.json").read_text())
    assert data["verdict"] == kind and len(data["corners"]) == 256
    assert data["bench"] == "realistic" and data["observer"] == "paper_kalman"
    noise = [c["u_noise_V"] for c in data["corners"]]
    assert (min(noise) > U_NOISE_LIMIT_V) if kind == NOISY else (max(noise) < U_NOISE_LIMIT_V)
    assert "through the chain" in (out / "corners.txt").read_text()


def test_robust_cli_bad_bench(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    """An unknown --bench is one line naming it, exit 2."""
    rc = main(["robust", "lqr_paper", "--bench", "lab.toml", "--out", str(tmp_path), "-q"])
    assert rc == 2
    err = capsys.readouterr().err
    assert "--bench" in err and "lab.toml" in err and "Traceback" not in err


ZERO_REF = ["experiment.duration=0.3", "experiment.plant=paper_strong",
            "reference.amplitude=0.0", "disturbance.amplitude=0.0"]


@pytest.mark.parametrize("ctrl,code,noisy", [("icsmc_auto_strong", EXIT_NOISY, True),
                                             ("lqr_paper", EXIT_OK, False)])
def test_run_reports_the_flags(tmp_path: Path, capsys: pytest.CaptureFixture, ctrl: str,
                               code: int, noisy: bool) -> None:
    """`piezoctl run ... --transport inproc --bench realistic` at zero reference through
    paper_kalman: icsmc_auto_strong commands 7 V rms of noise (noisy, exit 10), lqr_paper
    40 mV (ok); metrics.json and the summary carry the figures and the flags."""
    out = tmp_path / ctrl
    rc = main(["run", str(ROOT / "config/experiments/paper_step_disturbance_observer.toml"),
               "--transport", "inproc", "--bench", "realistic", "--out", str(out), "-q",
               *[a for s in [*ZERO_REF, f"experiment.controller={ctrl}"]
                 for a in ("--set", s)]])
    assert rc == code
    text = capsys.readouterr().out
    m = json.loads((out / "metrics.json").read_text())
    assert m["noisy"] is noisy and m["out_of_range"] is False
    assert m["flags"] == (["noisy"] if noisy else [])
    assert m["verdict"] == ("noisy" if noisy else "ok") and m["verdict_exit_code"] == code
    assert m["slew_limit_V_per_s"] == 2e5 and m["front_end"]["name"] == "host"
    if noisy:
        assert m["u_noise_V"] > 5.0 and "verdict: noisy (u noise" in text
    else:
        assert 0.03 < m["u_noise_V"] < U_NOISE_LIMIT_V
    assert "flags: " + ("noisy" if noisy else "none") in text


@pytest.mark.parametrize("front_end,code", [("host", EXIT_OK), ("target", EXIT_OUT_OF_RANGE)])
def test_sim_reports_the_flags(tmp_path: Path, front_end: str, code: int) -> None:
    """`piezoctl sim fig09_csmc_step_disturbance`: its CSMC draws 117 uA, within the host's
    range (exit 0, as before) and beyond the target board's ±102.4 uA (--front-end target:
    out of range, exit 11)."""
    out = tmp_path / front_end
    rc = main(["sim", "fig09_csmc_step_disturbance", "--out", str(out), "-q",
               "--front-end", front_end])
    assert rc == code
    m = json.loads((out / "metrics.json").read_text())
    assert m["peak_current_A"] == pytest.approx(117e-6, rel=0.01)
    assert m["out_of_range"] is (front_end == "target") and m["noisy"] is False
    assert m["u_noise_V"] < 1e-6 and m["flags"] == ([] if front_end == "host" else
                                                    ["out of range"])


def test_noise_is_measured_off_the_rails() -> None:
    """A rail-to-rail limit cycle after a quiet start is saturated, not noisy; 7 V rms of
    noise before the rails is noisy."""
    rng = np.random.default_rng(3)
    cycle = np.where(np.arange(N) % 2 == 0, 80.0, -80.0)
    quiet_then_cycle = np.concatenate([0.001 * rng.standard_normal(N // 4), cycle[N // 4:]])
    assert u_noise_rms(quiet_then_cycle, TS) > 50.0  # every sample counts: the cycle
    assert u_noise_rms(quiet_then_cycle, TS, u_limit=80.0) < 0.002
    assert noise_verdict(quiet_then_cycle, TS, u_limit=80.0) is None
    noisy_then_rails = np.concatenate([7.0 * rng.standard_normal(N // 4), cycle[N // 4:]])
    v = noise_verdict(noisy_then_rails, TS, u_limit=80.0)
    assert v is not None and v.kind == NOISY


def test_linearized_chain_agrees_with_the_full_state_loop() -> None:
    """On the ideal bench the linearized chain's spectral radius is the full-state loop's
    to 5e-5 (the observer's poles are faster than the loop's slowest): lqr_paper 0.99822;
    with one period of command delay icsmc_auto_strong is unstable in both (chain 1.12,
    full state 1.29 at -10 um)."""
    from piezoctl.analysis.robust import analyse
    from piezoctl.analysis.robust_chain import check_chain

    box = {"m": 0.1}
    for ctrl, delay in (("lqr_paper", 0), ("icsmc_auto_strong", 1)):
        ch = check_chain(ctrl, "paper_strong", rel=box, bench="ideal", duration_s=0.2,
                         delay=delay)
        fs = analyse(ctrl, "paper_strong", rel=box, nonlinear=False, delay=delay,
                     levels=(1e-5, -1e-5))
        for a, b in zip(ch.corners, fs.corners, strict=True):
            if delay == 0:
                assert a.spectral_radius == pytest.approx(b.spectral_radius, abs=5e-5)
                assert a.spectral_radius < 1
            else:
                assert a.spectral_radius > 1.05 and b.spectral_radius > 1.05
                assert a.verdict.kind == "unstable"


def test_design_check_refuses_the_noisy_design() -> None:
    """design's hook (robust_chain.design_check): refusals name the kind, the count and a
    corner with its reason; none for lqr_paper."""
    from piezoctl.analysis.robust_chain import design_check
    from piezoctl_emulator.devices import DeviceConfig

    kw = {"rate_hz": 1e4, "box": {"k": 0.1}, "bench": DeviceConfig.realistic(),
          "observer": None, "duration_s": 0.5}
    bad = design_check("icsmc_auto_strong", "paper_strong", **kw).refusals()
    assert len(bad) == 1 and bad[0].startswith("2 of 2 corners noisy through the chain")
    assert "u noise" in bad[0]
    assert design_check("lqr_paper", "paper_strong", **kw).refusals() == []


@pytest.mark.parametrize("extra,opt", [(["--linear-only"], "--linear-only"),
                                       (["--engine", "python"], "--engine")])
def test_robust_chain_refuses_what_it_does_not_take(tmp_path: Path, capsys, extra, opt) -> None:
    rc = main(["robust", "lqr_paper", "--bench", "realistic", "--out", str(tmp_path), "-q",
               *extra])
    assert rc == 2
    err = capsys.readouterr().err
    assert opt in err and "Traceback" not in err and len(err.strip().splitlines()) == 1
