"""Experiment files for tests: the paper experiment with another duration and, if given,
another ``[reference]`` table (shared by the host and the firmware tests)."""

from __future__ import annotations

import re
from pathlib import Path

PAPER = Path(__file__).resolve().parent.parent / "config/experiments/paper_step_disturbance.toml"


def paper_variant(tmp_path: Path, duration: float, reference: str | None = None) -> Path:
    """Write the paper experiment shortened to ``duration`` s (and with ``reference``, a
    whole ``[reference]`` table, instead of its own) under ``tmp_path``; return the path."""
    text = re.sub(r"(?m)^duration\s*=.*$", f"duration = {duration!r}", PAPER.read_text())
    if reference is not None:
        text = re.sub(r"(?ms)^\[reference\].*?(?=^\[disturbance\])", reference + "\n", text)
    p = tmp_path / f"exp_{duration}_{abs(hash(reference)) % 10**6}.toml"
    p.write_text(text)
    return p
