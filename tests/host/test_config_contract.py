"""The config contract, for every file and every command.

An invalid file ends ``sim``, ``run``, ``robust`` and ``design`` with exit 2 and ONE line on
stderr that names the file and the field, no traceback, and nothing written (no output
folder, no run.log, no controller file). The malformed files are made here from the shipped
presets by one named mutation each. The experiment names its plant, controller and observer
by paths relative to its own folder, and those name their hysteresis file the same way: the
suite runs from another working directory, so it also checks that paths resolve relative to
the naming file.

Most cases call ``main()`` in process (cheap); a handful go through a real subprocess.
"""

# ruff: noqa: E501  (the case table reads best one case per line)
from __future__ import annotations

import os
import re
import subprocess
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import pytest
from piezoctl.cli import main
from piezoctl_core.config import config_dir

BIN = Path(sys.executable).parent
CFG = config_dir()
FILES = ("exp.toml", "plant.toml", "hyst.toml", "ctrl.toml", "obs.toml")


def _valid_tree(d: Path) -> None:
    """Valid copies of the presets, naming each other by relative path."""
    exp = (CFG / "experiments" / "paper_step_disturbance_observer.toml").read_text()
    exp = (exp.replace('plant = "paper"', 'plant = "plant.toml"')
           .replace('controller = "icsmc_paper"', 'controller = "ctrl.toml"')
           .replace('observer = "paper_kalman"', 'observer = "obs.toml"')
           .replace("duration = 5.0", "duration = 0.05"))
    plant = (CFG / "plants" / "paper.toml").read_text().replace(
        'preset = "table1"', 'preset = "hyst.toml"')
    ctrl = ((CFG / "controllers" / "icsmc_paper.toml").read_text()
            .replace('nominal_plant = "paper"', 'nominal_plant = "plant.toml"')
            .replace('preset = "table1"', 'preset = "hyst.toml"'))
    obs = ((CFG / "observers" / "paper_kalman.toml").read_text()
           .replace('plant = "paper"', 'plant = "plant.toml"')
           .replace('preset = "table1"', 'preset = "hyst.toml"'))
    for name, text in (("exp.toml", exp), ("plant.toml", plant), ("ctrl.toml", ctrl),
                       ("obs.toml", obs),
                       ("hyst.toml", (CFG / "hysteresis" / "table1.toml").read_text())):
        (d / name).write_text(text)
    for needle in ('"plant.toml"', '"ctrl.toml"', '"obs.toml"'):
        assert needle in exp
    assert '"hyst.toml"' in plant and '"hyst.toml"' in ctrl and '"hyst.toml"' in obs


Mutation = Callable[[bytes], bytes]


def sub(old: str, new: str) -> Mutation:
    """Replace the first line matching ``old`` (a regex, multiline) by ``new``."""
    def f(b: bytes) -> bytes:
        text, n = re.subn(old, new, b.decode(), count=1, flags=re.M)
        assert n == 1, f"mutation {old!r} found nothing"
        return text.encode()
    return f


def append(text: str) -> Mutation:
    return lambda b: b + text.encode()


def raw(fn: Callable[[bytes], bytes]) -> Mutation:
    return fn


NOT_UTF8 = raw(lambda b: b.replace(b"#", b"# \xff\xfe latin-1 caf\xe9", 1))
DEEP = append("\ndeep = " + "[" * 5000 + "]" * 5000 + "\n")


@dataclass(frozen=True)
class Case:
    name: str
    mutations: tuple[tuple[str, Mutation], ...]  # (file, mutation)
    file: str  # the file the message must name
    field: str | None  # the field it must name (None: a file-level error)
    commands: tuple[str, ...]

    @property
    def id(self) -> str:
        return self.name


ALL = ("sim", "run", "robust", "design")
EXP_CMDS = ("sim", "run")
CTRL_CMDS = ("sim", "run", "robust")


def case(name, file, mutation, field, commands=None, extra=()):
    cmds = commands or {"exp.toml": EXP_CMDS, "plant.toml": ALL, "hyst.toml": ALL,
                        "ctrl.toml": CTRL_CMDS, "obs.toml": EXP_CMDS}[file]
    return Case(name, ((file, mutation), *extra), file, field, cmds)


CASES = [
    # ---- experiment file
    case("exp_not_utf8", "exp.toml", NOT_UTF8, None),
    case("exp_5000_deep_nesting", "exp.toml", DEEP, None),
    case("exp_toml_syntax", "exp.toml", append("\n[experiment\n"), None),
    case("exp_int_beyond_64_bit", "exp.toml", sub(r"^rate_hz = .*$", "rate_hz = 99999999999999999999"), None),
    case("exp_rate_1e-300", "exp.toml", sub(r"^rate_hz = .*$", "rate_hz = 1e-300"), "experiment.rate_hz"),
    case("exp_rate_1e9", "exp.toml", sub(r"^rate_hz = .*$", "rate_hz = 1e9"), "experiment.rate_hz"),
    case("exp_rate_10_hz", "exp.toml", sub(r"^rate_hz = .*$", "rate_hz = 10.0"), "experiment.rate_hz"),
    case("exp_rate_nan", "exp.toml", sub(r"^rate_hz = .*$", "rate_hz = nan"), "experiment.rate_hz"),
    case("exp_rate_inf", "exp.toml", sub(r"^rate_hz = .*$", "rate_hz = inf"), "experiment.rate_hz"),
    case("exp_rate_string", "exp.toml", sub(r"^rate_hz = .*$", 'rate_hz = "fast"'), "experiment.rate_hz"),
    case("exp_duration_zero", "exp.toml", sub(r"^duration = .*$", "duration = 0.0"), "experiment.duration"),
    case("exp_duration_1e5_s", "exp.toml", sub(r"^duration = .*$", "duration = 1e5"), "experiment.duration"),
    case("exp_duration_one_step", "exp.toml", sub(r"^duration = .*$", "duration = 1e-4"), "experiment.duration"),
    case("exp_reference_amplitude_1e300", "exp.toml", sub(r"^amplitude = 1.0e-5$", "amplitude = 1e300"), "reference.amplitude"),
    case("exp_reference_beyond_sensor", "exp.toml", sub(r"^amplitude = 1.0e-5$", "amplitude = 2.0e-3"), "reference.amplitude"),
    case("exp_reference_offset_plus_amplitude", "exp.toml", sub(r"^amplitude = 1.0e-5$", "amplitude = 6.0e-4\noffset = 6.0e-4"), "reference.amplitude"),
    case("exp_reference_kind_typo", "exp.toml", sub(r'^kind = "step"$', 'kind = "stpe"'), "reference.kind"),
    case("exp_reference_t0_negative", "exp.toml", sub(r"^t0 = 0.1$", "t0 = -1.0"), "reference.t0"),
    case("exp_sine_above_nyquist", "exp.toml", sub(r'^kind = "step"$', 'kind = "sine"\nfrequency = 6000.0'), "reference.frequency"),
    case("exp_reference_table_missing", "exp.toml", raw(lambda b: b.replace(b"[reference]", b"[reference_]")), None),
    case("exp_unknown_field", "exp.toml", sub(r"^rate_hz = ", 'colour = "red"\nrate_hz = '), "experiment.colour"),
    case("exp_unknown_table", "exp.toml", append('\n[plotting]\nstyle = "dark"\n'), "plotting"),
    case("exp_plant_file_missing", "exp.toml", sub(r'^plant = .*$', 'plant = "no_such_plant.toml"'), "experiment.plant"),
    case("exp_controller_preset_unknown", "exp.toml", sub(r'^controller = .*$', 'controller = "icsmc_papr"'), "experiment.controller"),
    case("exp_observer_file_missing", "exp.toml", sub(r'^observer = .*$', 'observer = "nope/obs.toml"'), "experiment.observer"),
    case("exp_precision_typo", "exp.toml", sub(r"^rate_hz = ", 'precision = "f16"\nrate_hz = '), "experiment.precision"),
    case("exp_override_u_limit_500", "exp.toml", sub(r"^rate_hz = ", "controller_overrides = { u_limit = 500.0 }\nrate_hz = "), "experiment.controller_overrides.u_limit"),
    case("exp_override_unknown", "exp.toml", sub(r"^rate_hz = ", "controller_overrides = { gain = 2.0 }\nrate_hz = "), "experiment.controller_overrides.gain"),
    case("exp_override_wrong_type", "exp.toml", sub(r"^rate_hz = ", "controller_overrides = { use_fhat = 1 }\nrate_hz = "), "experiment.controller_overrides.use_fhat"),
    case("exp_disturbance_1e3", "exp.toml", sub(r"^amplitude = 1.0e-5$\n(?=t0 = 2.5)", "amplitude = 1.0e3\n"), "disturbance.amplitude"),
    case("exp_disturbance_seed_negative", "exp.toml", sub(r'^kind = "step"\namplitude = 1.0e-5\nt0 = 2.5', 'kind = "gaussian"\nstd = 1e-6\nseed = -1'), "disturbance.seed"),
    case("exp_x0_two_entries", "exp.toml", append("\n[initial]\nx0 = [0.0, 0.0]\n"), "initial.x0"),
    case("exp_substeps_zero", "exp.toml", append("\n[emulator]\nsubsteps = 0\n"), "emulator.substeps"),
    # ---- plant file (read by every command)
    case("plant_not_utf8", "plant.toml", NOT_UTF8, None),
    case("plant_5000_deep_nesting", "plant.toml", DEEP, None),
    case("plant_m_negative", "plant.toml", sub(r"^m = .*$", "m = -4.6e-4"), "plant.m"),
    case("plant_L_zero", "plant.toml", sub(r"^L = .*$", "L = 0.0"), "plant.L"),
    case("plant_phi_zero", "plant.toml", sub(r"^phi_l = .*$", "phi_l = 0.0"), "plant.phi_l"),
    case("plant_k_missing", "plant.toml", sub(r"^k = .*$", ""), "plant.k"),
    case("plant_R_string", "plant.toml", sub(r"^R = .*$", 'R = "high"'), "plant.R"),
    case("plant_m_bool", "plant.toml", sub(r"^m = .*$", "m = true"), "plant.m"),
    case("plant_k_f32_overflow", "plant.toml", sub(r"^k = .*$", "k = 4.8e39"), "plant.k"),
    case("plant_unknown_table", "plant.toml", append("\n[thermal]\ncoefficient = 1.0\n"), "thermal"),
    case("plant_unknown_field", "plant.toml", sub(r"^g = ", "mass = 1.0\ng = "), "plant.mass"),
    case("plant_patch_width_negative", "plant.toml", sub(r"^w_p = .*$", "w_p = -0.0343"), "patch.w_p"),
    # valid numbers, absurd physics: a 2.3e6 rad/s mode the emulator's RK4 cannot resolve
    case("plant_mass_1e-12_kg", "plant.toml", sub(r"^m = .*$", "m = 4.6e-12"), None, CTRL_CMDS),
    case("plant_hysteresis_file_missing", "plant.toml", sub(r'^preset = .*$', 'preset = "no_hyst.toml"'), "hysteresis.preset"),
    # ---- hysteresis file (named by the plant, the controller and the observer)
    case("hyst_not_utf8", "hyst.toml", NOT_UTF8, None),
    case("hyst_beta_negative", "hyst.toml", sub(r"^beta = .*$", "beta = [-0.30868e6, 0.23188e6, 0.18356e6, 0.41700e6]"), "hysteresis.beta"),
    case("hyst_e_rc_short", "hyst.toml", sub(r"^e_rc = .*$", "e_rc = [0.08996e6]"), "hysteresis.e_rc"),
    case("hyst_beta_string", "hyst.toml", sub(r"^beta = .*$", 'beta = ["a", "b", "c", "d"]'), "hysteresis.beta"),
    case("hyst_unknown_field", "hyst.toml", append("\nalpha = 1.0\n"), "hysteresis.alpha"),
    # ---- controller file
    case("ctrl_not_utf8", "ctrl.toml", NOT_UTF8, None),
    case("ctrl_5000_deep_nesting", "ctrl.toml", DEEP, None),
    case("ctrl_u_limit_500", "ctrl.toml", sub(r"^u_limit = .*$", "u_limit = 500.0"), "output.u_limit"),
    case("ctrl_alpha_bar_f32_overflow", "ctrl.toml", sub(r"^alpha_bar = .*$", "alpha_bar = [4.8e39, 1.5651e3, 2.4198e8, 2.6946e5]"), "bounds.alpha_bar[0]"),
    case("ctrl_c4_zero", "ctrl.toml", sub(r"^c = .*$", "c = [23.174, 1.20028, 3581.8, 0.0, -3959.7]"), "manifold.c"),
    case("ctrl_c_four_entries", "ctrl.toml", sub(r"^c = .*$", "c = [23.174, 1.20028, 3581.8, 1.0]"), "manifold.c"),
    case("ctrl_lambda_negative", "ctrl.toml", sub(r"^lambda = .*$", "lambda = -1e-5"), "gains.lambda"),
    case("ctrl_delta_zero", "ctrl.toml", sub(r"^delta = .*$", "delta = [0.1, 0.0, 0.1, 0.1]"), "gains.delta[1]"),
    case("ctrl_kind_unknown", "ctrl.toml", sub(r'^kind = "icsmc"$', 'kind = "pdq"'), "controller.kind"),
    case("ctrl_nominal_plant_missing", "ctrl.toml", sub(r'^nominal_plant = .*$', 'nominal_plant = "gone.toml"'), "controller.nominal_plant"),
    case("ctrl_hysteresis_preset_missing", "ctrl.toml", sub(r'^preset = .*$', 'preset = "gone.toml"'), "hysteresis_estimate.preset"),
    case("ctrl_unknown_table", "ctrl.toml", append("\n[tuning]\nk = 1.0\n"), "tuning"),
    # a value that only overflows once derived (cb_bar = c4 / L = 6.8e38 > float32 max),
    # rejected by controller_c's f32 init: the message names the controller file
    case("ctrl_derived_cb_bar_f32_overflow", "ctrl.toml",
         sub(r"^c = .*$", "c = [23.174, 1.20028, 3581.8, 3.4e38, -3959.7]"), None, EXP_CMDS,
         extra=(("exp.toml", sub(r"^rate_hz = ", 'precision = "f32"\nrate_hz = ')),
                ("plant.toml", sub(r"^L = .*$", "L = 0.5")))),
    # ---- observer file
    case("obs_not_utf8", "obs.toml", NOT_UTF8, None),
    case("obs_channel_unknown", "obs.toml", sub(r"^channels = .*$", 'channels = ["tip", "strain"]'), "observer.channels"),
    case("obs_tip_noise_zero", "obs.toml", sub(r"^tip = .*$", "tip = 0.0"), "sensor_noise.tip"),
    case("obs_kind_typo", "obs.toml", sub(r'^kind = "kalman".*$', 'kind = "kalmann"'), "observer.kind"),
    case("obs_plant_missing", "obs.toml", sub(r'^plant = .*$', 'plant = "gone.toml"'), "observer.plant"),
    case("obs_force_noise_nan", "obs.toml", sub(r"^force = .*$", "force = nan"), "process_noise.force"),
]

RUNS = [(c, cmd) for c in CASES for cmd in c.commands]


def argv(cmd: str, d: Path) -> list[str]:
    out = str(d / "out")
    return {
        "sim": ["sim", str(d / "exp.toml"), "--out", out, "--quiet"],
        "run": ["run", str(d / "exp.toml"), "--transport", "inproc", "--out", out, "--quiet"],
        "robust": ["robust", str(d / "ctrl.toml"), "--plant", str(d / "plant.toml"),
                   "--linear-only", "--out", out, "--quiet"],
        "design": ["design", "--plant", str(d / "plant.toml"), "--out", str(d / "out.toml"),
                   "--force"],  # Table 5 poles fail the +-10 % check (exit 1 without)
    }[cmd]


@pytest.fixture
def tree(tmp_path, monkeypatch):
    d = tmp_path / "cfg"
    d.mkdir()
    _valid_tree(d)
    cwd = tmp_path / "elsewhere"  # not the files' folder: relative paths must not use it
    cwd.mkdir()
    monkeypatch.chdir(cwd)
    return d


def _apply(d: Path, c: Case) -> None:
    for name, mutate in c.mutations:
        p = d / name
        p.write_bytes(mutate(p.read_bytes()))


def _check(c: Case, d: Path, code: int, err: str) -> None:
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert code == 2, (c.name, code, err)
    assert len(lines) == 1, (c.name, err)
    assert "Traceback" not in err
    assert c.file in lines[0], (c.name, lines[0])
    if c.field is not None:
        assert f"field {c.field}" in lines[0], (c.name, lines[0])
    assert not (d / "out").exists() and not (d / "out.toml").exists(), c.name
    assert not any((d.parent / "elsewhere").iterdir()), c.name  # no runs/<name> either


def test_the_valid_tree_runs_everywhere(tree, capsys):
    """The unmutated files pass: every failure below is the mutation's."""
    for cmd in ALL:
        code = main(argv(cmd, tree))
        err = capsys.readouterr().err
        # `run` gets past validation (not 2); it may still stop on the emulated watchdog
        # while the lockstep watchdog counts wall time on a loaded machine (issue 8.1)
        # robust: the Table 5 design has linearly unstable corners (exit 6)
        want = {"run": code if code != 2 else 0, "robust": 6}.get(cmd, 0)
        assert code == want, (cmd, code, err)
        out = tree / ("out.toml" if cmd == "design" else "out")
        assert out.exists()
        (out.unlink() if out.is_file() else __import__("shutil").rmtree(out))


def test_the_suite_is_big_enough():
    assert len(CASES) >= 50 and len({c.name for c in CASES}) == len(CASES)
    per_cmd = {cmd: sum(cmd in c.commands for c in CASES) for cmd in ALL}
    assert min(per_cmd.values()) >= 15, per_cmd
    assert {c.file for c in CASES} == set(FILES)


@pytest.mark.parametrize("c,cmd", RUNS, ids=[f"{c.name}-{cmd}" for c, cmd in RUNS])
def test_malformed_file_is_refused_per_the_contract(tree, capsys, c, cmd):
    _apply(tree, c)
    code = main(argv(cmd, tree))
    _check(c, tree, code, capsys.readouterr().err)


SUBPROCESS = ["plant_not_utf8-sim", "ctrl_alpha_bar_f32_overflow-robust",
              "plant_unknown_table-design", "exp_5000_deep_nesting-run",
              "exp_override_u_limit_500-sim"]


@pytest.mark.parametrize("which", SUBPROCESS)
def test_malformed_file_through_a_real_process(tree, which):
    name, cmd = which.rsplit("-", 1)
    c = next(x for x in CASES if x.name == name)
    _apply(tree, c)
    p = subprocess.run([str(BIN / "piezoctl"), *argv(cmd, tree)], capture_output=True,
                       text=True, timeout=120)
    _check(c, tree, p.returncode, p.stderr)


# ------------------------------------------------------------ transports and options
@pytest.mark.parametrize("spec,needle", [
    ("serial:/dev/pts/0@abc", "baud 'abc' is not a positive integer"),
    ("serial:/dev/pts/0@-5", "baud '-5'"),
    ("can:slcan:/dev/pts/0@fast", "bit rate 'fast'"),
    ("can:nosuchiface:0", "unknown python-can interface 'nosuchiface'"),
    ("can:slcan", "CAN needs can:INTERFACE:CHANNEL"),
    ("can", "python-can's own configuration"),
    ("tcp:4321", "unknown transport 'tcp:4321'"),
])
def test_transport_spec_errors_exit_2_with_the_allowed_forms(tree, capsys, monkeypatch, spec,
                                                             needle):
    for var in ("CAN_INTERFACE", "CAN_CHANNEL", "CAN_BITRATE", "CAN_CONFIG"):
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setenv("HOME", str(tree))  # no ~/.canrc
    code = main(["run", str(tree / "exp.toml"), "--transport", spec, "--out",
                 str(tree / "out"), "--quiet"])
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1, err
    assert needle in err and "Traceback" not in err, err
    if spec != "can":
        assert "inproc" in err  # the allowed forms
    assert not (tree / "out").exists()


@pytest.mark.parametrize("args,needle", [
    (["robust", "icsmc_paper", "--rel", "1.5"], "--rel"),
    (["robust", "icsmc_paper", "--duration", "nan"], "--duration"),
    (["robust", "icsmc_paper", "--settle-tol", "-1"], "--settle-tol"),
    (["design", "--lambda", "inf"], "--lambda"),
    (["design", "--rel-uncertainty", "2"], "--rel-uncertainty"),
    (["sim", "nope_no_such_experiment"], "no experiments preset named"),
    (["sim", "paper_step_disturbance", "--precision", "f16"], "invalid choice"),
    (["frobnicate"], "invalid choice"),
])
def test_bad_options_are_one_line_exit_2(tmp_path, capsys, monkeypatch, args, needle):
    monkeypatch.chdir(tmp_path)
    code = main(args)
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1 and needle in err, err
    assert not any(tmp_path.iterdir())


def test_inproc_bench_typo_is_refused(tree, capsys):
    code = main(["run", str(tree / "exp.toml"), "--transport", "inproc", "--bench", "realstic",
                 "--out", str(tree / "out"), "--quiet"])
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1, err
    assert "'realstic' is not one of ideal, realistic" in err and not (tree / "out").exists()


def test_emulator_cli_bench_typo_lists_the_allowed_forms(tree):
    p = subprocess.run([str(BIN / "piezoctl-emulator"), str(tree / "exp.toml"), "--serial",
                        "pty", "--bench", "realstic"], capture_output=True, text=True,
                       timeout=60)
    assert p.returncode == 2 and "Traceback" not in p.stderr, p.stderr
    assert len(p.stderr.strip().splitlines()) == 1
    assert "realistic" in p.stderr and "ideal" in p.stderr


@pytest.mark.parametrize("name", ["plant_not_utf8", "exp_rate_1e9", "hyst_beta_negative"])
def test_emulator_cli_names_the_file_and_field(tree, name):
    c = next(x for x in CASES if x.name == name)
    _apply(tree, c)
    p = subprocess.run([str(BIN / "piezoctl-emulator"), str(tree / "exp.toml"), "--serial",
                        "pty"], capture_output=True, text=True, timeout=60,
                       env={**os.environ, "PYTHONWARNINGS": "ignore"})
    assert p.returncode == 2 and "Traceback" not in p.stderr, p.stderr
    assert len(p.stderr.strip().splitlines()) == 1 and c.file in p.stderr, p.stderr


def test_emulator_cli_bench_file_not_utf8(tree):
    bench = tree / "bench.toml"
    bench.write_bytes(b'[bench]\npreset = "ideal"\n# caf\xe9\n')
    p = subprocess.run([str(BIN / "piezoctl-emulator"), str(tree / "exp.toml"), "--serial",
                        "pty", "--bench", str(bench)], capture_output=True, text=True,
                       timeout=60)
    assert p.returncode == 2 and "Traceback" not in p.stderr, p.stderr
    assert len(p.stderr.strip().splitlines()) == 1
    assert "bench.toml" in p.stderr and "UTF-8" in p.stderr, p.stderr


# ------------------------------------------------------------------------- sweep
SWEEP = """[sweep]
name = "s"
experiment = "exp.toml"
controller = "ctrl.toml"
plant = "plant.toml"
n = 2
seed = 1
[random]
k = { dist = "uniform", rel = 0.1 }
"""


@pytest.mark.parametrize("name", ["ctrl_u_limit_500", "plant_not_utf8", "obs_kind_typo",
                                  "hyst_beta_negative", "exp_rate_1e9"])
def test_sweep_validates_every_file_it_names_before_writing(tree, capsys, name):
    """A sweep file names its experiment, controller and plant relative to itself."""
    c = next(x for x in CASES if x.name == name)
    (tree / "sweep.toml").write_text(SWEEP)
    _apply(tree, c)
    code = main(["sweep", str(tree / "sweep.toml"), "--out", str(tree / "out"), "--workers",
                 "0", "--quiet"])
    _check(c, tree, code, capsys.readouterr().err)


@pytest.mark.parametrize("text,field", [
    (SWEEP.replace("n = 2", "n = 100000000000"), "sweep.n"),
    (SWEEP.replace("seed = 1", "seed = 1\nduration = 1e6"), "sweep.duration"),
    (SWEEP.replace('plant = "plant.toml"', 'plant = "elsewhere.toml"'), "sweep.plant"),
])
def test_sweep_bounds(tree, capsys, text, field):
    (tree / "sweep.toml").write_text(text)
    code = main(["sweep", str(tree / "sweep.toml"), "--out", str(tree / "out"), "--workers",
                 "0", "--quiet"])
    _check(Case("sweep", (), "sweep.toml", field, ("sweep",)), tree, code,
           capsys.readouterr().err)
