"""`piezoctl report --bench realistic --observer paper_kalman` (issue 20 point 5): every
case study also through the chain, both verdicts side by side in report.md and
claims.json, every change explained from the figures. A reduced case list (--only) keeps
it short: Fig. 9, whose claim changes (CSMC 3.9 nm before the disturbance on the ideal
bench, 186 nm through the chain), and Fig. 7, an analysis not run through it."""

from __future__ import annotations

import json
from pathlib import Path

from piezoctl.cli import main


def test_report_through_the_chain_gives_both_verdicts(tmp_path: Path,
                                                      capsys) -> None:
    out = tmp_path / "rep"
    assert main(["report", "--out", str(out), "--quiet", "--bench", "realistic",
                 "--observer", "paper_kalman", "--only", "fig09_csmc_step_disturbance",
                 "fig07_bode"]) == 0
    printed = capsys.readouterr().out
    assert "fig09_csmc_step_disturbance -> not reproduced (chain)" in printed
    text = (out / "report.md").read_text()
    assert ("| # | Figure | Claim (quoted from the paper) | Measured: full state, ideal bench "
            "| Verdict | Measured: through the chain | Verdict through the chain | Changed |"
            ) in text
    assert "1 of 3 verdicts change through the chain." in text
    assert "### Why the verdicts change" in text
    assert "The verdict goes from reproduced to not reproduced through the chain" in text
    assert "csmc noisy (u noise" in text  # the run's own verdict, with its figure
    claims = json.loads((out / "claims.json").read_text())
    fig9 = [c for c in claims if c["case"] == "fig09_csmc_step_disturbance"]
    assert len(fig9) == 1
    c = fig9[0]
    assert c["verdict"] == "reproduced" and c["chain"]["verdict"] == "not reproduced"
    assert c["changed"] is True and c["chain"]["observer"] == "paper_kalman"
    assert c["values"]["csmc_before_m"] < 1e-8 < 1e-7 < c["chain"]["values"]["csmc_before_m"]
    assert "csmc_before_m" in c["change_explained"]
    assert c["chain"]["runs"]["csmc"]["verdict"] == "noisy"
    bode = [c for c in claims if c["case"] == "fig07_bode"]
    assert bode and all(b["chain"]["verdict"] is None and not b["changed"] for b in bode)
    assert all("not run through the chain" in b["chain"]["note"] for b in bode)


def test_report_without_a_chain_is_unchanged(tmp_path: Path) -> None:
    """Without --bench/--observer the claims table and claims.json are as before."""
    out = tmp_path / "rep"
    assert main(["report", "--out", str(out), "--quiet", "--only", "fig07_bode"]) == 0
    assert "| # | Figure | Claim (quoted from the paper) | Measured | Verdict | Why |" in \
        (out / "report.md").read_text()
    assert all("chain" not in c for c in json.loads((out / "claims.json").read_text()))
