"""docs/api.md works as written: its Python blocks run, in order, in one namespace, in a
fresh working directory (the files they write land there), within the doc's time budget
(each example is short: 0.5 s runs, 4 draws, 2 chain corners; ~5 s in all)."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_api_doc_examples_run(capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("PIEZOCTL_TARGET", raising=False)  # the target part needs one
    text = (ROOT / "docs" / "api.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, re.S)
    assert len(blocks) == 11
    ns: dict = {}
    for block in blocks:
        exec(compile(block, "docs/api.md", "exec"), ns)  # noqa: S102 - the doc's own code
    out = capsys.readouterr().out
    # 1. load: the validated overrides, and the one error naming the field
    assert "paper icsmc_paper 10000.0 5000" in out
    assert "5000.0 2500" in out
    assert "--set: field experiment.rate_hz: 1e+09 Hz is outside 100..100000 Hz" in out
    assert ns["exp"].rate_hz == 10_000.0 and ns["slow"].n_steps == 2500
    # 2-3. simulate, read
    assert ns["res"].log["t"].size == 5000
    assert f"{ns['res'].metrics['peak_abs_u_V']:.3f} V" in out
    # 4. host loop: inproc (Python loop) and a pty (C loop), the same run as sim
    assert "0 completed 5000 python" in out
    assert (ns["run"].exit_code, ns["wired"].exit_code, ns["wired"].metrics["loop"]) == (0, 0, "c")
    assert (tmp_path / "runs/inproc/metrics.json").is_file()
    assert (tmp_path / "runs/pty/log.csv").is_file()
    # 5. target: the wave it would be given (a step of 10 um, no table)
    assert ns["wave"]["WAVE_KIND"] == 1 and ns["wave"]["WAVE_AMPLITUDE"] == 1e-5
    assert ns["table"] is None and not (tmp_path / "runs/target").exists()
    # 6. identify: k and R of the paper plant within 1 %
    geom, found = ns["geom"], ns["found"]
    assert abs(found["k"] / geom.k - 1) < 0.01 and abs(found["R"] / geom.R - 1) < 0.01
    # 7. design: a preset file that runs
    assert (tmp_path / "my_icsmc.toml").is_file() and ns["mine"].controller.endswith(
        "my_icsmc.toml")
    # 8. robust: 256 linearized corners, 2 chain corners both ok
    assert len(ns["box"].corners) == 256
    assert len(ns["chain"].corners) == 2 and ns["chain"].passed
    # 9. sweep: 4 points computed, files written
    assert ns["swept"].computed == 4 and sum(ns["swept"].summary["counts"].values()) == 4
    assert (tmp_path / "runs/sweep/results.parquet").is_file()
    # 10. plots
    assert (tmp_path / "run.png").stat().st_size > 10_000
    assert (tmp_path / "robust.png").stat().st_size > 10_000
    # 11. served: the change read back, the refusal, a completed run's record downloaded
    assert "idle\n3e-06\ninvalid\n" in out and "completed 3000 0" in out
    assert len(ns["frames"]) == 1 and (tmp_path / "served.parquet").stat().st_size > 10_000
