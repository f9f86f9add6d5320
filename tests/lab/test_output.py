"""Clean output: run.log has piezoctl's messages and nobody's debug noise; -q / -v on
every command."""

from __future__ import annotations

import pytest
from piezoctl.cli import build_parser, main


def test_run_log_has_no_third_party_debug(tmp_path):
    out = tmp_path / "o"
    assert main(["sim", "paper_step_disturbance", "--out", str(out), "-q", "--duration",
                 "0.2"]) == 0
    text = (out / "run.log").read_text()
    assert "INFO piezoctl.sim" in text  # piezoctl's own messages are there
    lines = text.splitlines()
    assert all(" piezoctl" in ln.split(":", 3)[-2] or " WARNING " in ln or " ERROR " in ln
               for ln in lines if ln[:4].isdigit()), text
    assert "matplotlib" not in text and "findfont" not in text
    assert len(text) < 2000


@pytest.mark.parametrize("command", ["sim", "run", "robust", "design", "report", "sweep",
                                     "target"])
def test_every_command_has_quiet_and_verbose(command):
    sub = next(a for a in build_parser()._actions if a.dest == "command")
    opts = {s for a in sub.choices[command]._actions for s in a.option_strings}
    assert {"-q", "--quiet", "-v", "--verbose"} <= opts, command
