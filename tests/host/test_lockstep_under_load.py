"""Lockstep is deterministic whatever the load (issue 8.1): the paper experiment, run as
the README runs it (``piezoctl-emulator ... --serial pty|tcp:0 / --can slcan-pty`` and
``piezoctl run ... --transport ...`` with their defaults, i.e. the 20 ms amplifier
watchdog), over pty, TCP, slcan and inproc while four busy loops overload the machine,
gives logs identical bit for bit (every column but the two wall-clock ones) to the
unloaded runs. The runs are cut to the first second (``--duration 1``, the README's
override: 10,000 samples through the reference step) so that the loaded phase fits in CI
on two cores; determinism does not depend on the length, and the full 5 s experiment
over TCP runs in tests/emulator/test_hostile_clients.py.

pty and TCP carry the same bytes, so they share one unloaded reference; slcan (scaled
integers) and inproc (no wire, float64) have their own. Runs of one phase go in
parallel to keep the cost down (the loaded phase is also loaded by its own runs).
"""

from __future__ import annotations

import csv
import subprocess
import sys
import time
from pathlib import Path

BIN = Path(sys.executable).parent
EXP = "config/experiments/paper_step_disturbance.toml"
WALL_COLUMNS = ("t_wall", "latency")
DURATION = ("--duration", "1")
N_SAMPLES = 10_000
RUN_TIMEOUT = 400.0
# Busy until killed, until its parent (the test) is gone, or 600 s at most: a test killed
# by a timeout must not leave a core spinning.
BUSY_LOOP = ("import os, time\nparent = os.getppid()\nend = time.monotonic() + 600\n"
             "while time.monotonic() < end and os.getppid() == parent: pass")


def _emulator(*link: str) -> tuple[subprocess.Popen, list[str]]:
    proc = subprocess.Popen([str(BIN / "piezoctl-emulator"), EXP, *link],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    line = proc.stdout.readline().split()
    assert line[:1] == ["PIEZOCTL-EMULATOR"], (line, proc.stderr.read())
    return proc, line


def _start(out: Path, emulators: list) -> dict[str, subprocess.Popen]:
    """Start the emulators and the hosts of one phase; {transport name: host process}."""
    specs = {"inproc": "inproc"}
    for name, link in (("pty", ("--serial", "pty")), ("tcp", ("--serial", "tcp:0")),
                       ("slcan", ("--can", "slcan-pty"))):
        if name not in out.name.split("+"):
            continue
        proc, line = _emulator(*link)
        emulators.append(proc)
        specs[name] = {"pty": f"serial:{line[3]}", "tcp": f"serial:socket://{line[3]}:"
                       f"{line[4] if name == 'tcp' else ''}", "slcan": f"can:slcan:{line[3]}"
                       }[name]
    return {name: subprocess.Popen(
        [str(BIN / "piezoctl"), "run", EXP, *DURATION, "--transport", spec, "--out",
         str(out / name), "--quiet"], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
        text=True) for name, spec in specs.items() if name in out.name.split("+")}


def _phase(out: Path) -> dict[str, Path]:
    emulators: list[subprocess.Popen] = []
    results = {}
    try:
        hosts = _start(out, emulators)
        for name, h in hosts.items():
            results[name] = (h.communicate(timeout=RUN_TIMEOUT)[0], h.returncode)
    finally:
        summaries = []
        for p in emulators:
            p.terminate()
            try:
                summaries.append(p.communicate(timeout=10)[1])
            except subprocess.TimeoutExpired:
                p.kill()
    for name, (stdout, code) in results.items():
        assert code == 0 and f"{N_SAMPLES} samples, exit 0: completed" in stdout, \
            (name, stdout, summaries)
    return {name: out / name / "log.csv" for name in hosts}


def _columns(log: Path) -> tuple[list[str], list[tuple[str, ...]]]:
    """The log's rows as text without the wall-clock columns (repr: bit-exact floats)."""
    with log.open(newline="") as f:
        rows = list(csv.reader(f))
    keep = [i for i, c in enumerate(rows[0]) if c not in WALL_COLUMNS]
    return [rows[0][i] for i in keep], [tuple(r[i] for i in keep) for r in rows[1:]]


def test_lockstep_identical_under_overload(tmp_path):
    ref = _phase(tmp_path / "pty+slcan+inproc")
    # Bounded by the loop itself, and killed directly: a `timeout` wrapper killed with
    # SIGKILL cannot pass the signal on and leaves its busy child running.
    busy = [subprocess.Popen([sys.executable, "-c", BUSY_LOOP]) for _ in range(4)]
    try:
        time.sleep(0.5)  # the busy loops are running before the hosts start
        loaded = _phase(tmp_path / "pty+tcp+slcan+inproc")
        assert all(b.poll() is None for b in busy), "the overload ended before the runs did"
    finally:
        for b in busy:
            b.kill()
            b.wait()
    expected = {"pty": "pty", "tcp": "pty", "slcan": "slcan", "inproc": "inproc"}
    for name, ref_name in expected.items():
        head, rows = _columns(loaded[name])
        ref_head, ref_rows = _columns(ref[ref_name])
        assert head == ref_head and "y" in head and "u" in head
        assert len(rows) == len(ref_rows) == N_SAMPLES, name
        diff = [k for k, (a, b) in enumerate(zip(rows, ref_rows, strict=True)) if a != b]
        assert not diff, f"{name}: {len(diff)} rows differ from the unloaded {ref_name} " \
                         f"run, first at sample {diff[0]}"
