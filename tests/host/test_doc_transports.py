"""Every `--transport` spelling the README and docs/*.md show is one `piezoctl run` takes
(issue 18 point 10: realtime.md's `socket://HOST:PORT` was refused; the form is
`serial:socket://HOST:PORT`)."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest
from piezoctl.commands.run import check_transport_spec
from piezoctl_core.config import ConfigError

ROOT = Path(__file__).resolve().parents[2]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]
#: the placeholders the docs use, and a value of their kind
PLACEHOLDERS = {"PATH": "/dev/pts/0", "HOST": "127.0.0.1", "PORT": "4321", "N": "0",
                "BAUD": "921600", "INTERFACE": "virtual", "CHANNEL": "bench"}


def _specs() -> list[tuple[str, str]]:
    found = []
    for doc in DOCS:
        for m in re.finditer(r"--transport[ =]([^\s`]+)", doc.read_text(encoding="utf-8")):
            for alt in m.group(1).replace("\\|", "|").split("|"):
                if alt and alt != "...":
                    spec = re.sub(r"\b(" + "|".join(PLACEHOLDERS) + r")\b",
                                  lambda w: PLACEHOLDERS[w.group(1)], alt)
                    found.append((doc.relative_to(ROOT).as_posix(), spec))
    return found


def test_the_docs_show_transports():
    specs = {s for _, s in _specs()}
    assert "serial:socket://127.0.0.1:4321" in specs  # realtime.md's TCP form
    assert len(specs) >= 5


@pytest.mark.parametrize(("doc", "spec"), _specs())
def test_doc_transport_parses(doc, spec):
    check_transport_spec(spec)


def test_bare_socket_url_is_refused_with_the_form_that_works():
    with pytest.raises(ConfigError) as exc:
        check_transport_spec("socket://127.0.0.1:4321")
    assert "a TCP link is serial:socket://127.0.0.1:4321" in str(exc.value)


def test_the_cli_says_it_in_one_line():
    r = subprocess.run([str(Path(sys.executable).parent / "piezoctl"), "run",
                        "paper_step_disturbance", "--transport", "socket://127.0.0.1:4321"],
                       capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert r.returncode == 2 and r.stderr.count("\n") == 1, r.stderr
    assert "serial:socket://127.0.0.1:4321" in r.stderr
