"""The command-delay model: a bench that applies command k from a later period boundary
(host-in-the-loop real time: one period). ``[emulator] command_delay`` in sim (both
engines) and the lockstep bench, ``design --delay`` / ``robust --delay`` in the linearized
check (the loop augmented with the commands in flight, also linearized at the rest states
of the +-10 um step), and the verdicts of the two against each other."""

from __future__ import annotations

import cmath
import io
import math
import tomllib
from dataclasses import replace

import numpy as np
import pytest
from piezoctl.analysis.design.check import check_controller_design
from piezoctl.analysis.robust import closed_loop_matrix, controller_jacobian, equilibrium_state
from piezoctl.cli import build_parser, main
from piezoctl.engines.sim import simulate
from piezoctl.laws.controller import controller_kind, load_controller
from piezoctl.logs.verdict import sim_verdict
from piezoctl_core.experiment import Experiment
from piezoctl_emulator.bench import EmulatedBench
from piezoctl_emulator.plant import Plant
from piezoctl_emulator.presets import load_plant
from scipy.linalg import expm

TS = 1e-4
D1 = "icsmc_auto_strong_d1"


def _sine(freq: float, ctrl: str, delay: int, duration: float | None = None) -> Experiment:
    e = Experiment.load(f"track_sine_{freq:g}hz_strong")
    return replace(e, controller=ctrl, command_delay=delay,
                   duration=e.duration if duration is None else duration)


def _peak_err_last_period(log, freq: float, amp: float = 1e-5) -> float:
    t = log["t"]
    tail = t >= t[-1] - 1.0 / freq
    return float(np.max(np.abs((log["r"] - log["y"])[tail]))) / amp


# ------------------------------------------------------------------ the linear model
@pytest.mark.parametrize("delay", [0, 1, 3])
def test_delay_augmented_matrix_is_the_loop_with_a_queue(delay):
    """cl^k v against the loop written out with a FIFO of ``delay`` commands. Both do the
    same products (the matrix adds exact zeros; only the summation order may differ), so
    they agree to a few ulps per step of the largest term: 1e-10 of each component's scale
    over 60 steps is far above that."""
    p, h = load_plant("paper_strong")
    A, B, _ = p.linear_model(h.slope_at_origin())
    Jx, Jz = controller_jacobian(lambda: load_controller("icsmc_auto_strong", TS))
    cl = closed_loop_matrix(A, B, TS, p.phi_l, Jx, Jz, delay)
    assert cl.shape == (5 + delay, 5 + delay)
    M = np.zeros((5, 5))
    M[:4, :4], M[:4, 4:] = A, B
    E = expm(M * TS)
    Ad, Bd = E[:4, :4], E[:4, 4]
    x, z = np.array([1e-6, 1e-4, -2e-8, 1e-6]), 3e-9
    queue = [0.5 * (i + 1) for i in range(delay)]  # u_{k-1}, ..., u_{k-d}
    v = np.array([*x, z, *queue])
    ref, mat = [], []
    for _ in range(60):
        u = float(Jx @ x + Jz * z)
        if delay:
            x_new = Ad @ x + Bd * queue[-1]
            queue = [u, *queue[:-1]]
        else:
            x_new = Ad @ x + Bd * u
        z = z - TS * p.phi_l * x[0]
        x = x_new
        ref.append([*x, z, *queue])
        v = cl @ v
        mat.append(v.copy())
    ref_a, mat_a = np.array(ref), np.array(mat)
    scale = np.max(np.abs(ref_a), axis=0)
    assert np.all(np.abs(ref_a - mat_a) <= 1e-10 * scale)


def test_origin_jacobian_unchanged_and_operating_point_gain_higher():
    """The origin Jacobian is the robust machinery's (r = 0, z = 0); at the rest state of
    +10 um the ICSMC's switching gain (k_i x_i^2 + g_r r) is higher: the loop with the
    one-period delay is unstable there though stable at the origin."""
    p, h = load_plant("paper_strong")
    A, B, _ = p.linear_model(h.slope_at_origin())
    fac = lambda: load_controller("icsmc_auto_strong", TS)  # noqa: E731
    J0 = controller_jacobian(fac)
    Jop = controller_jacobian(fac, x_op=equilibrium_state(p, 1e-5), r_op=1e-5)

    def rho(J, d):
        return float(np.max(np.abs(np.linalg.eigvals(
            closed_loop_matrix(A, B, TS, p.phi_l, J[0], J[1], d)))))

    assert rho(J0, 0) < 1 and rho(J0, 1) < 1
    assert rho(Jop, 0) < 1 < rho(Jop, 1)


# ------------------------------------------------------------------ the run model
def test_python_loop_applies_the_command_of_k_minus_d():
    """The Python engine's plant input over period k is u_{k-d} (0 V before): replaying
    the logged commands shifted by d through a fresh plant gives the logged states to the
    last bit; the C engine's log equals the Python one (bit-identical, wall columns
    aside)."""
    d = 2
    exp = _sine(5, "icsmc_auto_strong", d, duration=0.03)
    py = simulate(exp, engine="python").log
    c = simulate(exp, engine="c").log
    for col in py:
        if col not in ("t_wall", "latency"):
            assert np.array_equal(py[col], c[col], equal_nan=True), col
    params, hyst = load_plant(exp.plant)
    plant = Plant(params, hyst, Ts=exp.Ts, substeps=exp.substeps)
    plant.reset(exp.x0)
    u = py["u"]
    for k in range(len(u) - 1):
        x = plant.step(u[k - d] if k >= d else 0.0, 0.0)
        assert np.array_equal(x, [py[col][k + 1] for col in ("q", "qdot", "Q", "Qdot")])
    # and the delay changes the run (the test above is not vacuous)
    assert not np.array_equal(simulate(replace(exp, command_delay=0), engine="c").log["u"], u)


def test_lockstep_bench_delays_the_command():
    """A lockstep bench with command_delay = 1 fed v_0, v_1, ... ends in the state of a
    bench without delay fed 0, v_0, v_1, ... (bit-identical)."""
    exp = _sine(5, "icsmc_auto_strong", 1, duration=0.01)
    volts = [3.0 * math.sin(0.3 * k) for k in range(40)]
    delayed = EmulatedBench(exp, clock="lockstep")
    plain = EmulatedBench(replace(exp, command_delay=0), clock="lockstep")
    for k, v in enumerate(volts):
        delayed.handle("VoltageCommand", {"voltage": v}, k, 0.0)
        plain.handle("VoltageCommand", {"voltage": 0.0 if k == 0 else volts[k - 1]}, k, 0.0)
        assert np.array_equal(delayed.true_state, plain.true_state)
    assert delayed.k == len(volts) and np.any(delayed.true_state != 0)


def test_experiment_field_validated(tmp_path):
    from piezoctl_core.config import ConfigError

    src = Experiment.load("track_sine_5hz_strong").source
    text = open(src).read()
    for bad in ("-1", "17", "1.5"):
        f = tmp_path / "e.toml"
        f.write_text(text + f"\n[emulator]\ncommand_delay = {bad}\n")
        with pytest.raises(ConfigError, match="command_delay"):
            Experiment.load(f)
    f.write_text(text + "\n[emulator]\ncommand_delay = 1\n")
    assert Experiment.load(f).command_delay == 1


# ------------------------------------------------------------------ check vs nonlinear
def test_fast_design_fails_the_delay_check_and_diverges_with_the_delay():
    """The finding, deterministically: icsmc_auto_strong passes the check without the
    delay and fails it with one period (nominal plant included); on the 5 Hz sine with
    the delay model it diverges or rides the rails, and without it it tracks."""
    assert check_controller_design("icsmc_auto_strong", "paper_strong", 1e4, 0.1).ok
    chk = check_controller_design("icsmc_auto_strong", "paper_strong", 1e4, 0.1, delay=1)
    assert not chk.ok and chk.nominal.corners[0].spectral_radius > 1
    assert chk.nominal_verdict == "unstable"
    delayed = simulate(_sine(5, "icsmc_auto_strong", 1)).log
    assert sim_verdict(delayed, 80.0).kind in ("unstable", "saturated")
    assert sim_verdict(simulate(_sine(5, "icsmc_auto_strong", 0)).log, 80.0).kind == "ok"


def _predicted_peak_error(poles, freq: float, delay: int) -> float:
    """|1 - prod 1/(1 + jw/|p_i|) e^{-jw d Ts}|: the ideal sliding dynamics (eq. 31-32)
    and the delay, for the peak error on a sine of frequency ``freq``."""
    w = 2 * math.pi * freq
    g = cmath.exp(-1j * w * delay * TS)
    for p in poles:
        g /= 1 + 1j * w / abs(p)
    return abs(1 - g)


@pytest.mark.parametrize("freq", [1, 5])
def test_delay_design_is_stable_everywhere_and_tracks_with_the_delay(freq):
    """The delay-aware preset: every corner (and the nominal plant) within the margin with
    the delay, the nominal step ok; with the delay model it tracks the 10 um sine with the
    peak error the ideal sliding dynamics predict (within 20 %: the boundary layer, the
    hysteresis estimate and the plant's transient are outside that prediction), and its
    recorded check is what the check gives."""
    path = controller_kind(D1)[0]
    rec = tomllib.loads(path.read_text())
    assert rec["checked"]["command_delay"] == 1 and rec["checked"]["verdict"] == "ok"
    chk = check_controller_design(D1, "paper_strong", 1e4, 0.1, delay=1, eps=1e-4)
    assert chk.ok and len(chk.corners.corners) == 256
    assert chk.worst.spectral_radius == pytest.approx(
        rec["checked"]["worst_spectral_radius"], rel=1e-9)
    log = simulate(_sine(freq, D1, 1)).log
    assert sim_verdict(log, 80.0).kind == "ok"
    poles = [float(v) for v in rec["controller"]["description"].split("{")[1]
             .split("}")[0].split(",")]
    err = _peak_err_last_period(log, freq)
    pred = _predicted_peak_error(poles, freq, 1)
    assert abs(err - pred) <= 0.2 * pred, (err, pred)


def test_linear_delay_check_agrees_with_nonlinear_runs():
    """For the two designs, the delay-augmented check's nominal verdict (stable or not)
    is the nonlinear 5 Hz sine's with the delay model (ok vs unstable/saturated)."""
    for ctrl in ("icsmc_auto_strong", D1):
        chk = check_controller_design(ctrl, "paper_strong", 1e4, {}, delay=1,
                                      nonlinear_nominal=False)
        lin_stable = chk.corners.corners[0].linear_stable
        nl = sim_verdict(simulate(_sine(5, ctrl, 1)).log, 80.0).kind
        assert lin_stable == (nl == "ok"), (ctrl, lin_stable, nl)


# ------------------------------------------------------------------ the CLI
def _run(argv: list[str]) -> tuple[int, str]:
    args = build_parser().parse_args(argv)
    buf = io.StringIO()
    args.stdout = buf
    return args.func(args), buf.getvalue()


def test_design_records_the_delay_and_refuses_a_bad_one(tmp_path, capsys):
    out = tmp_path / "d.toml"
    poles = ["--poles", "-40,-120,-600,-840", "--plant", "paper_strong", "--box", "m=0.1"]
    rc, text = _run(["design", *poles, "--delay", "1", "--force", "--out", str(out)])
    assert "1-period command delay" in text
    rec = tomllib.loads(out.read_text())["checked"]
    assert rec["command_delay"] == 1 and rc in (0, 1)
    for bad in ("-1", "17"):
        assert main(["design", "--plant", "paper_strong", "--delay", bad, "--quiet"]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "--delay" in err[0] and bad in err[0]
    assert main(["robust", "icsmc_auto_strong", "--delay", "-2", "--quiet"]) == 2
    assert "--delay" in capsys.readouterr().err


def test_sim_warns_when_the_delay_is_not_the_checked_one():
    from piezoctl.preflight import design_rate_warning

    assert "command delay" in design_rate_warning(_sine(5, "icsmc_auto_strong", 1))
    assert design_rate_warning(_sine(5, "icsmc_auto_strong", 0)) is None
    assert design_rate_warning(_sine(5, D1, 1)) is None
    assert "command delay" in design_rate_warning(_sine(5, D1, 0))
