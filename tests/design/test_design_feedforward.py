"""``piezoctl design --feedforward`` writes the feedforward ICSMC (kind ``icsmc_ff``, with
its ``[feedforward]`` table) around the designed feedback; the check is the feedback's.
Given the inputs the shipped preset was made with (``--auto --plant paper_strong``), the
written file loads to the parameters of config/controllers/icsmc_auto_strong_ff.toml."""

from __future__ import annotations

import dataclasses
import io
import tomllib

import pytest
from piezoctl.cli import build_parser, main
from piezoctl.laws.controller import controller_kind
from piezoctl.laws.icsmc_ff import IcsmcFfParams

TS = 1e-4


def _run(argv: list[str]) -> tuple[int, str]:
    args = build_parser().parse_args(argv)
    buf = io.StringIO()
    args.stdout = buf
    return args.func(args), buf.getvalue()


def _law(params) -> dict:
    """Every parameter but the preset's own name and file."""
    return {f.name: getattr(params, f.name) for f in dataclasses.fields(params)
            if f.name not in ("name", "source")}


def test_auto_feedforward_equals_the_shipped_preset(tmp_path):
    out = tmp_path / "auto_ff.toml"
    rc, text = _run(["design", "--auto", "--plant", "paper_strong", "--feedforward",
                     "--out", str(out)])
    assert rc == 0, text
    assert controller_kind(out)[1] == "icsmc_ff"
    rec = tomllib.loads(out.read_text())
    assert rec["feedforward"] == {"model": "paper_strong", "smooth_s": 0.02}
    assert rec["checked"]["verdict"] == "ok"
    written = IcsmcFfParams.from_toml(out, TS)
    shipped = IcsmcFfParams.from_toml("icsmc_auto_strong_ff", TS)
    assert _law(written) == _law(shipped)
    # the check printed and recorded is the feedback design's (the same corners)
    fb = tomllib.loads(controller_kind("icsmc_auto_strong")[0].read_text())["checked"]
    assert rec["checked"]["worst_spectral_radius"] == fb["worst_spectral_radius"]


def test_feedforward_wraps_the_same_feedback(tmp_path):
    """Without --auto: the paper's poles on paper_strong. The file is the ICSMC design
    with kind icsmc_ff and [feedforward] (model = the nominal plant, smooth_s as given);
    its feedback equals the plain design's, and the check is the same (it fails the box at
    10 kHz: not written without --force, exit 1, as the plain design)."""
    base = ["design", "--plant", "paper_strong", "--quiet"]
    fb, ff = tmp_path / "fb.toml", tmp_path / "ff.toml"
    assert main([*base, "--out", str(fb)]) == 1 and not fb.exists()
    assert main([*base, "--feedforward", "--out", str(ff)]) == 1 and not ff.exists()
    assert main([*base, "--force", "--out", str(fb)]) == 0
    assert main([*base, "--force", "--feedforward", "--ff-smooth", "0.005", "--out",
                 str(ff)]) == 0
    a, b = tomllib.loads(fb.read_text()), tomllib.loads(ff.read_text())
    assert b["controller"]["kind"] == "icsmc_ff" and a["controller"]["kind"] == "icsmc"
    assert b["feedforward"] == {"model": "paper_strong", "smooth_s": 0.005}
    for table in ("manifold", "bounds", "gains", "hysteresis_estimate", "output", "checked"):
        assert a[table] == b[table], table
    p = IcsmcFfParams.from_toml(ff, TS)
    assert p.smooth_s == 0.005
    from piezoctl.laws.controller import IcsmcParams

    assert _law(IcsmcParams.from_toml(fb, TS)) == _law(p.feedback())


@pytest.mark.parametrize(("argv", "word"), [
    (["--feedforward", "--kind", "csmc"], "--feedforward"),
    (["--feedforward", "--ff-smooth", "-1"], "--ff-smooth"),
    (["--feedforward", "--ff-smooth", "nan"], "--ff-smooth"),
])
def test_bad_feedforward_options_exit_2(argv, word, capsys, tmp_path):
    code = main(["design", "--plant", "paper_strong", *argv, "--out", str(tmp_path / "x.toml")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and word in err[0], err
    assert not (tmp_path / "x.toml").exists()
