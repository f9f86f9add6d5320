"""Generated twins of config/protocol/piezoctl_protocol.toml are committed up to date."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent.parent


def test_generator_reproduces_committed_files_byte_for_byte():
    res = subprocess.run([sys.executable, str(ROOT / "tools" / "gen_protocol.py"), "--check"],
                         capture_output=True, text=True)
    assert res.returncode == 0, res.stderr + res.stdout


def test_vectors_reproduce(tmp_path):
    """The committed vectors are what the generator would write now (wire bytes stable)."""
    sys.path.insert(0, str(ROOT / "tools"))
    try:
        import gen_protocol
    finally:
        sys.path.remove(str(ROOT / "tools"))
    from piezoctl_core.protocol import load_protocol

    now = gen_protocol.gen_vectors(load_protocol(ROOT / gen_protocol.TOML_REL))
    assert now == (ROOT / "tests" / "protocol" / "vectors.json").read_text(), (
        "wire bytes changed: if on purpose, run python tools/gen_protocol.py --vectors")
