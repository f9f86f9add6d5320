"""piezoctl sweep: points, results on Dask (local cluster, external scheduler, a killed
worker), resuming, and the Monte Carlo against the corner analysis."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from piezoctl.analysis.sweep import load_sweep, points, run_sweep, wilson_interval
from piezoctl.cli import main

REPO = Path(__file__).resolve().parents[2]
PARAMS = ("m", "g", "k", "k1", "L", "R", "k2", "k3")


def _sweep_file(tmp_path: Path, controller: str = "icsmc_paper", n: int = 12,
                duration: float = 0.3, extra: str = "") -> Path:
    lines = ["[sweep]", 'name = "t"', 'experiment = "paper_step_disturbance"',
             f'controller = "{controller}"', 'plant = "paper"', f"n = {n}", "seed = 7",
             f"duration = {duration}", extra, "[random]"]
    lines += [f'{p} = {{ dist = "uniform", rel = 0.10 }}' for p in PARAMS]
    path = tmp_path / f"sweep_{controller}_{n}.toml"
    path.write_text("\n".join(lines) + "\n")
    return path


def _rows(res) -> list[dict]:
    return sorted(res.rows, key=lambda r: r["index"])


def _same_rows(a: list[dict], b: list[dict]) -> None:
    assert [r["point_id"] for r in a] == [r["point_id"] for r in b]
    for ra, rb in zip(a, b, strict=True):
        for k, v in ra.items():
            w = rb[k]
            assert (v == w) or (isinstance(v, float) and np.isnan(v) and np.isnan(w)), (k, v, w)


def test_points_are_seeded_prefixes_and_hashed(tmp_path):
    spec = load_sweep(_sweep_file(tmp_path))
    p10, p20 = points(spec.with_n(10)), points(spec.with_n(20))
    assert p20[:10] == p10
    assert len({p["point_id"] for p in p20}) == 20
    f = np.array([[p["factors"][k] for k in PARAMS] for p in points(spec.with_n(400))])
    assert f.min() >= 0.9 and f.max() <= 1.1 and abs(f.mean() - 1.0) < 0.01
    # a changed experiment is another point
    other = load_sweep(_sweep_file(tmp_path, duration=0.4))
    assert points(other)[0]["point_id"] != points(spec)[0]["point_id"]


def test_local_cluster_external_scheduler_and_in_process_agree(tmp_path):
    spec = load_sweep(_sweep_file(tmp_path, n=10))
    ref = run_sweep(spec, tmp_path / "ref", workers=0, progress=False, log=lambda m: None)
    local = run_sweep(spec, tmp_path / "local", workers=2, progress=False, chunk_size=2,
                      log=lambda m: None)
    assert local.dashboard  # the address was printed (log) and returned
    _same_rows(_rows(ref), _rows(local))

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    addr = f"tcp://127.0.0.1:{port}"
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    procs = [subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_scheduler",
                               "--host", "127.0.0.1", "--port", str(port),
                               "--no-dashboard"], env=env, stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL)]
    try:
        for _ in range(2):
            procs.append(subprocess.Popen(
                [sys.executable, "-m", "distributed.cli.dask_worker", addr, "--nworkers", "1",
                 "--nthreads", "1", "--no-dashboard"], env=env, stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL))
        from distributed import Client

        with Client(addr, timeout="60s") as client:
            client.wait_for_workers(2, timeout=60)
        said: list[str] = []  # the path of --scheduler ADDRESS: run_sweep connects itself
        ext = run_sweep(spec, tmp_path / "ext", scheduler=addr, progress=False, chunk_size=2,
                        log=said.append)
        assert addr in said[0] and "2 Dask worker(s)" in said[0]
        _same_rows(_rows(ref), _rows(ext))
    finally:
        for p in reversed(procs):
            p.send_signal(signal.SIGINT)
        for p in reversed(procs):
            try:
                p.wait(timeout=15)
            except subprocess.TimeoutExpired:
                p.kill()
    # the files: one row per point, units in the schema
    table = pq.read_table(tmp_path / "ext" / "results.parquet")
    assert table.num_rows == 10
    assert table.schema.field("peak_abs_u_V").metadata[b"unit"] == b"V"
    assert json.loads(table.schema.metadata[b"units"])["rms_error_m"] == "m"
    summary = json.loads((tmp_path / "ext" / "summary.json").read_text())
    assert summary["n"] == 10 and 0.0 <= summary["fraction_unstable"] <= 1.0
    assert (tmp_path / "ext" / "histograms.png").stat().st_size > 0
    assert (tmp_path / "ext" / "unstable.png").stat().st_size > 0


def test_killed_worker_loses_no_points(tmp_path):
    from distributed import Client, LocalCluster

    spec = load_sweep(_sweep_file(tmp_path, n=16, duration=0.5))
    ref = run_sweep(spec, tmp_path / "ref", workers=0, progress=False, log=lambda m: None)
    killed: list[int] = []
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                      dashboard_address=None) as cluster, Client(cluster) as client:
        pids = client.run(os.getpid)

        def kill_one(done: int, total: int) -> None:
            if not killed:  # after the first finished chunk, SIGKILL a busy worker
                pid = next(iter(pids.values()))
                os.kill(pid, signal.SIGKILL)
                killed.append(pid)

        res = run_sweep(spec, tmp_path / "kill", client=client, progress=False, chunk_size=1,
                        on_chunk=kill_one, log=lambda m: None)
    assert killed
    assert res.summary["n"] == 16
    _same_rows(_rows(ref), _rows(res))


def test_resumed_and_interrupted_sweep(tmp_path):
    path = _sweep_file(tmp_path, n=8)
    spec = load_sweep(path)
    out = tmp_path / "out"
    first = run_sweep(spec.with_n(5), out, workers=0, progress=False, chunk_size=2,
                      log=lambda m: None)
    assert (first.computed, first.skipped) == (5, 0)
    again = run_sweep(spec, out, workers=0, progress=False, chunk_size=2, log=lambda m: None)
    assert (again.computed, again.skipped) == (3, 5)
    fresh = run_sweep(spec, tmp_path / "fresh", workers=0, progress=False, log=lambda m: None)
    _same_rows(_rows(again), _rows(fresh))

    # interrupted after the first chunk: what finished is kept, the rerun does the rest
    def stop(done: int, total: int) -> None:
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_sweep(spec, tmp_path / "int", workers=0, progress=False, chunk_size=3, on_chunk=stop,
                  log=lambda m: None)
    assert pq.read_table(tmp_path / "int" / "results.parquet").num_rows == 3
    rest = run_sweep(spec, tmp_path / "int", workers=0, progress=False, log=lambda m: None)
    assert (rest.computed, rest.skipped) == (5, 3)
    _same_rows(_rows(rest), _rows(fresh))


@pytest.mark.parametrize("preset", ["paper_box_montecarlo", "paper_box_montecarlo_robust"])
def test_monte_carlo_consistent_with_corner_analysis(preset):
    """The corner analysis (tests/host/test_robust.py, README): 64 of 256 corners of the
    Table 5 design are unstable, none of icsmc_robust. Inside the box, a Monte Carlo of
    the preset (full 5 s experiment, nonlinear + linearised) must then find unstable
    plants for the first and none for the second."""
    spec = load_sweep(preset).with_n(48)
    res = run_sweep(spec, Path(os.environ.get("TMPDIR", "/tmp")) / f"pz_mc_{os.getpid()}_{preset}",
                    workers=0, progress=False, log=lambda m: None)
    counts = res.summary["counts"]
    if spec.experiment.controller == "icsmc_paper":
        assert counts["unstable"] > 0
    else:
        assert counts["unstable"] == 0 and counts["not_settled"] == 0
        assert max(r["spectral_radius"] for r in res.rows) < 1.0
    assert counts["invalid"] == 0


def test_grid_points_change_what_they_name(tmp_path):
    path = tmp_path / "grid.toml"
    path.write_text('[sweep]\nexperiment = "paper_step_disturbance"\nduration = 0.4\n'
                    '[grid]\n"controller.u_limit" = [2.0, 80.0]\n'
                    '"reference.amplitude" = [5e-6, 1e-5]\n"plant.k2" = [1.0]\n')
    spec = load_sweep(path)
    res = run_sweep(spec, tmp_path / "o", workers=0, progress=False, log=lambda m: None)
    rows = {(r["controller.u_limit"], r["reference.amplitude"]): r for r in res.rows}
    assert len(rows) == 4
    for amp in (5e-6, 1e-5):  # the 2 V limit is hit, 80 V is not
        assert rows[(2.0, amp)]["peak_abs_u_V"] == pytest.approx(2.0)
        assert rows[(80.0, amp)]["peak_abs_u_V"] > 2.0
    # twice the step, about twice the voltage (2.06x measured: not exactly linear)
    ratio = rows[(80.0, 1e-5)]["peak_abs_u_V"] / rows[(80.0, 5e-6)]["peak_abs_u_V"]
    assert 1.8 < ratio < 2.3
    with pytest.raises(ValueError, match="grid"):
        bad = tmp_path / "bad_grid.toml"
        bad.write_text('[sweep]\nexperiment = "paper_step_disturbance"\n'
                       '[grid]\n"plant.phi" = [1.0]\n')
        load_sweep(bad)


def test_wilson_interval():
    # z = 1.96: 0 of 100 -> [0, z^2/(n + z^2)]; 50 of 100 -> 0.5 +- z*0.5/sqrt(n + z^2)
    z = 1.959963984540054
    lo, hi = wilson_interval(0, 100)
    assert lo == pytest.approx(0.0, abs=1e-12) and hi == pytest.approx(z * z / (100 + z * z))
    lo, hi = wilson_interval(50, 100)
    assert hi - 0.5 == pytest.approx(0.5 - lo)
    assert hi - lo == pytest.approx(2 * z * 0.5 / np.sqrt(100 + z * z))


def test_cli_sweep_bad_file_is_one_line(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text('[sweep]\nexperiment = "paper_step_disturbance"\n[random]\n'
                   'q = { dist = "uniform", rel = 0.1 }\n')
    assert main(["sweep", str(bad), "--out", str(tmp_path / "o"), "--workers", "0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "bad.toml" in err[0] and "random.q" in err[0]
    assert not (tmp_path / "o").exists()


def test_cli_sweep_in_process(tmp_path, capsys):
    path = _sweep_file(tmp_path, n=3)
    assert main(["sweep", str(path), "--out", str(tmp_path / "o"), "--workers", "0",
                 "--quiet"]) == 0
    out = capsys.readouterr().out
    assert "3 points" in out and "unstable" in out
    assert pq.read_table(tmp_path / "o" / "results.parquet").num_rows == 3
