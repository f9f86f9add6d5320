"""``piezoctl design`` checks the sampled loop at --rate over --box before writing
(issue 15.1), and ``sim`` warns when the experiment's rate is not the design's."""

from __future__ import annotations

import io
import re
import tomllib

import pytest
from piezoctl.analysis.design.check import parse_box
from piezoctl.analysis.robust import box_corners
from piezoctl.cli import build_parser
from piezoctl.preflight import design_rate_warning


def _run(argv: list[str]) -> tuple[int, str]:
    args = build_parser().parse_args(argv)
    buf = io.StringIO()
    args.stdout = buf
    return args.func(args), buf.getvalue()


def _mk30(tmp_path):
    """The paper plant with m and k +30 % (the issue's new user's plant)."""
    from pathlib import Path

    import piezoctl_core.config as cfg

    text = (Path(cfg.config_dir()) / "plants" / "paper.toml").read_text()
    text = re.sub(r'^name = "paper"', 'name = "paper_mk30"', text, flags=re.M)
    for key in ("m", "k"):
        text = re.sub(rf"^{key} = ([0-9.eE+-]+)",
                      lambda mt: f"{key} = {float(mt.group(1)) * 1.3:.8g}", text, flags=re.M)
    p = tmp_path / "paper_mk30.toml"
    p.write_text(text)
    return p


def test_box_corners_and_parse():
    assert len(box_corners(0.1)) == 256
    per = box_corners({"m": 0.3, "k": 0.1})
    assert len(per) == 4 and {c["m"] for c in per} == {0.7, 1.3} and all(
        c["L"] == 1.0 for c in per)
    assert parse_box("0.2") == 0.2
    assert parse_box("m=0.3,k=0.3") == {"m": 0.3, "k": 0.3}
    for bad in ("1.5", "x=0.1", "m=abc", "nan"):
        with pytest.raises(ValueError):
            parse_box(bad)


def test_paper_poles_on_mk30_refused_with_failing_corners(tmp_path):
    plant = _mk30(tmp_path)
    out = tmp_path / "c.toml"
    rc, text = _run(["design", "--plant", str(plant), "--out", str(out)])
    assert rc == 1 and not out.exists()
    assert "FAILED" in text and "failing corner #" in text and "to change:" in text
    assert "--auto" in text


def test_good_poles_pass_and_record_rate_and_box(tmp_path):
    out = tmp_path / "c.toml"
    rc, text = _run(["design", "--poles", "-100,-300,-1500,-2000", "--rate", "10000",
                     "--box", "0.1", "--out", str(out)])
    assert rc == 0, text
    assert "check at 10000 Hz" in text and ": ok (256/256" in text
    rec = tomllib.loads(out.read_text())["checked"]
    assert rec["rate_hz"] == 10000.0 and rec["box_rel"] == 0.1 and rec["verdict"] == "ok"
    assert rec["worst_spectral_radius"] < 1.0


def test_rate_matters_and_force_writes(tmp_path):
    """The design that passes at 10 kHz is unstable at 1 kHz; --force writes it anyway
    and says so in the file."""
    out = tmp_path / "c.toml"
    argv = ["design", "--poles", "-100,-300,-1500,-2000", "--rate", "1000", "--out", str(out)]
    rc, text = _run(argv)
    assert rc == 1 and not out.exists() and "unstable" in text
    rc, _ = _run([*argv, "--force"])
    assert rc == 0
    rec = tomllib.loads(out.read_text())["checked"]
    assert rec["rate_hz"] == 1000.0 and rec["verdict"].startswith("failed")


def test_sim_warns_on_rate_mismatch(tmp_path):
    from dataclasses import replace

    from piezoctl_core.experiment import Experiment

    out = tmp_path / "c.toml"
    assert _run(["design", "--poles", "-100,-300,-1500,-2000", "--rate", "10000",
                 "--out", str(out)])[0] == 0
    exp = replace(Experiment.load("sine_icsmc_robust"), controller=str(out))
    assert design_rate_warning(exp) is None
    msg = design_rate_warning(replace(exp, rate_hz=5000.0))
    assert msg and "10000 Hz" in msg and "5000 Hz" in msg
    # a controller without [checked] (the shipped presets): no warning
    assert design_rate_warning(replace(exp, controller="icsmc_paper", rate_hz=5000.0)) is None


@pytest.mark.parametrize("argv, field", [(["--rate", "0"], "--rate"),
                                         (["--rate", "nan"], "--rate"),
                                         (["--box", "2"], "--box"),
                                         (["--box", "q=0.1"], "--box"),
                                         (["--margin", "-1"], "--margin")])
def test_bad_options_exit_2(argv, field, capsys):
    rc, _ = _run(["design", *argv])
    assert rc == 2
    assert field in capsys.readouterr().err


def test_auto_on_mk30_passes_every_corner(tmp_path):
    """Issue 15 goal: --auto on the plant with m and k +30 % gives a design that passes
    every corner of the +-10 % box at 10 kHz, with no hand-chosen pole."""
    plant = _mk30(tmp_path)
    out = tmp_path / "auto.toml"
    rc, text = _run(["design", "--auto", "--plant", str(plant), "--out", str(out)])
    assert rc == 0, text
    assert "trade-off" in text and "<- chosen" in text
    assert ": ok (256/256 corners" in text
    rec = tomllib.loads(out.read_text())
    assert rec["checked"]["verdict"] == "ok" and "seed 0" in rec["checked"]["auto"]
    assert rec["checked"]["worst_spectral_radius"] <= 1 - 1e-4
    assert (tmp_path / "auto_tradeoff.png").stat().st_size > 10_000


def test_auto_is_deterministic_for_a_seed():
    from piezoctl.analysis.design.auto import auto_design

    a, b = (auto_design("paper", maxiter=1, popsize=2, seed=3) for _ in range(2))
    assert a.candidates == b.candidates and a.best == b.best
    c = auto_design("paper", maxiter=1, popsize=2, seed=4)
    assert c.candidates != a.candidates
