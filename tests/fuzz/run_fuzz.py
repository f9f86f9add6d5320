"""Build and run piezoctl's fuzzers; print the count of inputs and of defects.

  * the libFuzzer harness over controller_c (fuzz_controller_c.c, clang 14, ASan + UBSan),
    in both precisions, from a seed corpus of valid frames (tests/protocol/vectors.json)
    and one seed per target;
  * the Python loop over framing, message and CAN decoders and the emulator's input path
    (fuzz_py.py).

Usage: python tests/fuzz/run_fuzz.py [--runs N] [--py-runs N] [--build DIR]
(`make fuzz` runs 10,000,000 per C build and 10,000,000 Python inputs; CI runs 100,000.)
Exit 0 when no defect was found, 1 otherwise, 2 when clang/libFuzzer is missing.
"""

from __future__ import annotations

import argparse
import json
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
N_TARGETS = 9  # the switch in fuzz_controller_c.c


def clang() -> str | None:
    """The clang to build with (clang-14 preferred), or None."""
    return shutil.which("clang-14") or shutil.which("clang")


def build(build_dir: Path) -> dict[str, Path]:
    """Both harness builds; {precision: binary}."""
    cc = clang()
    if cc is None:
        raise FileNotFoundError("clang (14) with libFuzzer is needed: apt-get install clang-14 "
                                "libclang-rt-14-dev")
    res = subprocess.run(["make", "-s", "-C", str(HERE), f"BUILD={build_dir}", f"CLANG={cc}",
                          f"PYTHON={sys.executable}"], capture_output=True, text=True,
                         timeout=600)
    if res.returncode != 0:
        raise RuntimeError(f"fuzz build failed:\n{res.stdout}\n{res.stderr}")
    return {p: build_dir / f"fuzz_c_{p}" for p in ("f64", "f32")}


def seed_corpus(d: Path) -> Path:
    """Valid frames (target 0), COBS and decoder inputs, one seed per other target."""
    d.mkdir(parents=True, exist_ok=True)
    vec = json.loads((ROOT / "tests" / "protocol" / "vectors.json").read_text())
    for i, v in enumerate(vec["messages"]):
        frame = bytes.fromhex(v["frame_hex"])
        (d / f"frame{i}").write_bytes(b"\x00" + frame + frame)
        (d / f"dec{i}").write_bytes(b"\x02" + bytes([v["msg_id"]]) +
                                    bytes.fromhex(v["payload_hex"]))
    for t in range(1, N_TARGETS):
        (d / f"target{t}").write_bytes(bytes([t]) + bytes(range(1, 200)))
    return d


_DONE = re.compile(r"Done (\d+) runs")


def run_c(binary: Path, runs: int, work: Path) -> tuple[int, int, str]:
    """(inputs run, defects, tail of the log) for one libFuzzer binary."""
    corpus = seed_corpus(work / "seeds")
    art = work / f"artifacts_{binary.name}"
    art.mkdir(parents=True, exist_ok=True)
    res = subprocess.run([str(binary), f"-runs={runs}", "-max_len=512", "-print_final_stats=1",
                          f"-artifact_prefix={art}/", str(corpus)],
                         capture_output=True, text=True, timeout=max(600, runs // 1000))
    log = res.stdout + res.stderr
    m = _DONE.search(log)
    stat = re.search(r"stat::number_of_executed_units:\s*(\d+)", log)
    inputs = int(m.group(1)) if m else int(stat.group(1)) if stat else 0
    defects = len([p for p in art.iterdir() if p.name.startswith(("crash-", "leak-", "timeout-",
                                                                    "oom-"))])
    if res.returncode != 0 and defects == 0:
        defects = 1
    return inputs, defects, "\n".join(log.splitlines()[-25:])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=100_000, help="inputs per C build")
    ap.add_argument("--py-runs", type=int, default=100_000, help="Python inputs")
    ap.add_argument("--build", type=Path, default=None, help="build directory")
    ap.add_argument("--keep", action="store_true", help="keep the work directory")
    a = ap.parse_args()
    work = Path(tempfile.mkdtemp(prefix="pzfuzz-"))
    total_in = total_def = 0
    try:
        bins = build(a.build or work / "build")
    except FileNotFoundError as e:
        print(f"run_fuzz: {e}", file=sys.stderr)
        return 2
    for prec, b in bins.items():
        n, dfx, tail = run_c(b, a.runs, work)
        print(f"C fuzz ({prec}, ASan+UBSan): {n} inputs, {dfx} defects")
        if dfx:
            print(tail)
            print(f"  reproducers in {work}")
            a.keep = True
        total_in += n
        total_def += dfx
    sys.path.insert(0, str(HERE))
    import fuzz_py

    fz = fuzz_py.run(a.py_runs)
    print(f"Python fuzz: {fz.inputs} inputs, {len(fz.defects)} defects")
    for d in fz.defects[:5]:
        print(d)
    total_in += fz.inputs
    total_def += len(fz.defects)
    print(f"fuzz total: {total_in} inputs, {total_def} defects")
    if not a.keep:
        shutil.rmtree(work, ignore_errors=True)
    return 1 if total_def else 0


if __name__ == "__main__":
    sys.exit(main())
