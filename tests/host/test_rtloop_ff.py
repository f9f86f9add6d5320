"""`piezoctl run` with the feedforward ICSMC (kind icsmc_ff): both host loops feed the
controller the feedforward reference `sim` gives it (r_f and its first four derivatives,
precomputed per sample: piezoctl.engines.runner.feedforward_table, the C loop's cfg.rd table).

Over a pty in lockstep (the emulated bench served from this process, on its own sample
time, so a loaded machine cannot trip its watchdog) the C loop and the Python loop give
the same log to the last bit, and the run tracks the 5 Hz 10 um sine on paper_strong as
the in-process `sim` with the same observer does, within the float32 quantisation of the
wire. Before this, both loops gave the controller r with derivatives 0 (the static
inverse): 4.7 % peak error over the last period and the 80 V rail, against 0.028 %."""

from __future__ import annotations

import re
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from piezoctl.engines.runner import EXIT_OK, run_experiment
from piezoctl.engines.sim import simulate
from piezoctl.logs.recorder import read_log
from piezoctl_core.experiment import Experiment

from tests.host.test_rtloop import assert_same_log, lockstep_run, served

FF = "icsmc_auto_strong_ff"
OBSERVER = "paper_kalman"
AMPLITUDE = 1e-5


def _exp(duration: float, precision: str = "f64") -> Experiment:
    """The 5 Hz 10 um sine on paper_strong (2 periods at 0.4 s) with the feedforward ICSMC
    and the Kalman observer."""
    return replace(Experiment.load("track_sine_5hz_strong"), controller=FF, observer=OBSERVER,
                   duration=duration, precision=precision)


def _run(exp: Experiment, out, loop: str):
    return lockstep_run(exp, out, OBSERVER, loop)[0]


def _tail_peak_error(log: dict, f: float) -> float:
    tail = log["t"] >= log["t"][-1] - 1.0 / f
    return float(np.max(np.abs((log["r"] - log["y"])[tail]))) / AMPLITUDE


@pytest.fixture(scope="module")
def ff_runs(tmp_path_factory) -> dict:
    exp = _exp(0.4)
    out = tmp_path_factory.mktemp("ff")
    return {loop: _run(exp, out / loop, loop) for loop in ("c", "python")}


def test_c_loop_is_bit_identical_to_the_python_loop(ff_runs):
    assert len(ff_runs["c"]["t"]) == _exp(0.4).n_steps
    assert_same_log(ff_runs["c"], ff_runs["python"])


def test_f32_c_loop_is_bit_identical_to_the_python_loop(tmp_path):
    """float32 (as on the MCU): the double table is rounded to pz_real in C, the same
    conversion cffi makes for the Python loop's step_ff."""
    exp = _exp(0.2, "f32")
    assert_same_log(_run(exp, tmp_path / "c", "c"), _run(exp, tmp_path / "python", "python"))


def _l1_gains(exp: Experiment, y0: np.ndarray, k0s: tuple[int, ...]) -> np.ndarray:
    """l1 norms of the closed loop's impulse responses from each measurement channel (tip,
    Q, dQ/dt) to the tip, with `sim`'s perturbation hook at samples k0s along the sine
    (the loop is time-varying through the MRC estimate): one row per k0."""
    gains = []
    for k0 in k0s:
        row = []
        for ch, d in enumerate((1e-9, 1e-10, 1e-6)):
            def pert(k: int, ch=ch, d=d, k0=k0) -> tuple[float, float, float]:
                v = [0.0, 0.0, 0.0]
                if k == k0:
                    v[ch] = d
                return tuple(v)

            row.append(float(np.sum(np.abs(simulate(exp, perturb=pert).log["y"] - y0))) / d)
        gains.append(row)
    return np.array(gains)


def test_run_tracks_like_sim(ff_runs):
    """Against the in-process `sim` (same experiment, observer, plant, C engine, no wire).

    Tolerance: the wire carries float32, so every measurement is off by at most half an
    ulp, <= 2^-24 of the channel's peak in the run; the tip deviation is then bounded by
    the sum over channels of the l1 gain of the impulse response to the tip times that
    (exact for the linearized loop). The gains are measured on this loop at 6 points along
    the sine (they vary by 5 % between them: 2.2-2.3 m/m, 0.69-0.74 m/C, 1.2-1.3e-4 m/A),
    the largest taken; a factor 2 covers the float32 voltage commands (half ulp ~5e-7 V)
    and the variation between the sampled points. Measured 7.1e-13 m, bound 3.0e-12 m.
    The reference logged is `sim`'s (r, not r_f), so r - y is comparable sample for sample.
    """
    exp = _exp(0.4)
    log = ff_runs["c"]
    ref = simulate(exp).log
    assert np.array_equal(log["r"], ref["r"])
    gains = _l1_gains(exp, ref["y"], (300, 800, 1300, 1800, 2300, 2800)).max(axis=0)
    half_ulp = 2.0**-24 * np.array([np.max(np.abs(ref[c])) for c in ("y", "Q", "Qdot")])
    bound = 2.0 * float(gains @ half_ulp)
    dy = float(np.max(np.abs(log["y"] - ref["y"])))
    assert dy <= bound, (dy, bound)
    assert bound < 1e-11  # i.e. a 1e-6 agreement relative to the 10 um amplitude
    # and that tracking is the feedforward's: the last period within 0.1 % (measured
    # 0.028 %, as sim), where the static inverse (derivatives 0) leaves 4.7 % and the
    # feedback alone (icsmc_auto_strong) 14 %
    err, sim_err = _tail_peak_error(log, 5.0), _tail_peak_error(ref, 5.0)
    assert abs(err - sim_err) <= bound / AMPLITUDE
    assert err <= 1e-3
    assert np.max(np.abs(log["u"])) < 20.0  # far from the rail (sim: 9.3 V)


@pytest.fixture(scope="module")
def paper_pole_ff(tmp_path_factory) -> str:
    """The paper's poles on paper_strong with the feedforward, made by `piezoctl design
    --feedforward` (the icsmc_strong feedback). Written with --force: it fails the +-10 %
    box check at 10 kHz (55 corners), but its nominal loop, unlike the --auto design's,
    tolerates the one-period command delay of a real-time bench (icsmc_auto_strong
    diverges there, icsmc_auto_strong_ff rails at 80 V), which the gap test needs."""
    from piezoctl.cli import main

    out = tmp_path_factory.mktemp("design") / "strong_ff.toml"
    assert main(["design", "--plant", "paper_strong", "--feedforward", "--force", "--out",
                 str(out), "--quiet"]) == 0
    return str(out)


def test_realtime_gap_reads_the_table_at_the_newest_sample(tmp_path, paper_pole_ff):
    """Real time with lost samples: the controller is stepped once, on the newest sample k,
    with row k of the feedforward table (not the next row of a counter). Both loops give
    the same log, and an independent replay of the rule (the C observer and controller
    through Python, the reference by piezoctl.laws.ffref at k Ts) gives the logged
    estimate and command at every sample."""
    from piezoctl.laws.controller import load_controller
    from piezoctl.laws.ffref import feedforward_reference
    from piezoctl.observer import load_observer
    from piezoctl_emulator.bench import EmulatedBench
    from piezoctl_emulator.devices import DeviceConfig

    from tests.host.test_rtloop import _Lossy

    exp = replace(_exp(0.2), controller=paper_pole_ff)
    skip = {k: 3 for k in range(50, exp.n_steps - 100, 97)}
    logs, lossy = {}, {}
    for loop in ("c", "python"):
        bench = EmulatedBench(exp, DeviceConfig.ideal(), clock="lockstep", watchdog_ms=1000)
        lossy[loop] = _Lossy(bench, skip)
        with served(lossy[loop]) as tr:
            r = run_experiment(exp, tr, tmp_path / loop, OBSERVER, clock="realtime",
                               read_timeout=5.0, progress=False, loop=loop, rt_priority=0,
                               lock_memory=False)
        assert r.exit_code == EXIT_OK, r.reason
        assert r.metrics["missed_samples"] == 3 * len(skip)
        logs[loop] = read_log(tmp_path / loop / "log.csv")
    assert_same_log(logs["c"], logs["python"])
    log = logs["c"]
    ks = np.rint(log["t"] / exp.Ts).astype(int)
    assert np.count_nonzero(np.diff(ks) == 4) == len(skip)  # the gaps are in the log
    obs = load_observer(OBSERVER, exp.Ts, exp.precision)
    obs.reset()
    ctrl = load_controller(exp.controller, exp.Ts, exp.precision)
    sent, u_last, k_prev = lossy["c"].sent, 0.0, -1
    for i, k in enumerate(ks):
        for _ in range(k - k_prev - 1):
            obs.predict(u_last)
        est = obs.correct(sent[k])
        rf = feedforward_reference(exp.reference, k * exp.Ts, ctrl.params.smooth_s)
        o = ctrl.step_ff(est.x, rf[0], rf[1:])
        assert (est.x[0], o.u) == (log["q"][i], log["u"][i]), k
        obs.predict(u_last)  # the period after sample k still had the previous command
        u_last, k_prev = o.u, k
    assert np.max(np.abs(log["u"])) < 20.0  # the loop rode through (no rail)


def test_feedforward_table_is_sims(ff_runs):
    """The table both loops read is the one `sim` steps the controller with."""
    from piezoctl.engines.runner import feedforward_table
    from piezoctl.laws.controller import load_controller
    from piezoctl.laws.ffref import feedforward_reference

    exp = _exp(0.4)
    ctrl = load_controller(exp.controller, exp.Ts, exp.precision)
    table = feedforward_table(ctrl, exp)
    assert table.shape == (exp.n_steps, 5)
    for k in (0, 1, 100, 199, 200, 3999):
        assert tuple(table[k]) == feedforward_reference(exp.reference, k * exp.Ts,
                                                        ctrl.params.smooth_s)
    assert feedforward_table(load_controller("icsmc_auto_strong", exp.Ts), exp) is None


def test_remote_refuses_the_feedforward_kind_the_target_servo_takes_it(tmp_path, capsys):
    """`run --remote` (the co-processor steps the feedback law only) refuses icsmc_ff with
    one line, exit 2, before any port is opened; `target run` / `target upload` (the
    servo runs it, issue 21.1) take it and get as far as the port (which does not exist)."""
    from piezoctl.cli import main

    exp = tmp_path / "ff.toml"
    text = Path(Experiment.load("track_sine_5hz_strong").source).read_text()
    exp.write_text(re.sub(r'(?m)^controller = ".*"$', f'controller = "{FF}"', text))
    code = main(["run", str(exp), "--transport", "inproc", "--remote",
                 "firmware:/nonexistent/tty", "--out", str(tmp_path / "r"), "--quiet"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2, err
    assert len(err) == 1 and "icsmc_ff" in err[0] and FF in err[0], err
    assert "co-processor" in err[0] and "piezoctl target run" in err[0], err
    for argv in (["target", "run", str(exp), "--port", "/nonexistent/tty", "--out",
                  str(tmp_path / "t")],
                 ["target", "upload", str(exp), "--port", "/nonexistent/tty"]):
        code = main(argv)
        err = capsys.readouterr().err
        assert code != 0 and "icsmc_ff" not in err and "/nonexistent/tty" in err, (argv, err)
    assert not (tmp_path / "t").exists() and not (tmp_path / "r").exists()
