"""docs/api.md works as written: its Python blocks run, in order, in one namespace."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_api_doc_examples_run(capsys):
    text = (ROOT / "docs" / "api.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, re.S)
    assert len(blocks) == 3
    ns: dict = {}
    for block in blocks:
        exec(compile(block, "docs/api.md", "exec"), ns)  # noqa: S102 - the doc's own code
    out = capsys.readouterr().out
    assert "paper icsmc_paper 10000.0 5000" in out
    assert ns["res"].log["t"].size == 5000
    assert f"{ns['res'].metrics['peak_abs_u_V']:.3f} V" in out
