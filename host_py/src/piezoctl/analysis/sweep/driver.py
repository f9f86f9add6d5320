"""Run a sweep: skip the points already done, evaluate the rest in process or on Dask,
save each chunk as it arrives, then write ``results.parquet``, the summary and plots."""

from __future__ import annotations

import hashlib
import json
import logging
import math
import os
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from piezoctl.analysis.sweep.plot import plot_sweep
from piezoctl.analysis.sweep.point import evaluate_points
from piezoctl.analysis.sweep.results import _read_rows, _write_parquet, summarize
from piezoctl.analysis.sweep.spec import SweepSpec, points


@dataclass
class SweepResult:
    """What a sweep produced."""

    rows: list[dict[str, Any]]
    summary: dict[str, Any]
    out_dir: Path
    computed: int
    skipped: int
    dashboard: str | None


def _chunks(seq: Sequence[Any], size: int) -> list[Sequence[Any]]:
    return [seq[i:i + size] for i in range(0, len(seq), size)]


def run_sweep(spec: SweepSpec, out_dir: str | Path, *, scheduler: str | None = None,
              workers: int | None = None, progress: bool = True, chunk_size: int | None = None,
              client: Any = None, on_chunk: Callable[[int, int], None] | None = None,
              log: Callable[[str], None] | None = None) -> SweepResult:
    """Run (or resume) a sweep into ``out_dir``.

    Parameters
    ----------
    spec : SweepSpec
        The sweep (:func:`load_sweep`, then ``with_n``).
    out_dir : path
        ``results.parquet``, ``summary.json``, plots; ``parts/`` while it runs.
    scheduler : str, optional
        ``tcp://HOST:PORT`` of an existing Dask scheduler; default a LocalCluster.
    workers : int, optional
        LocalCluster worker processes (default: one per core); 0 runs in this process
        without Dask (debugging, reference results).
    progress : bool
        A tqdm bar on stderr.
    chunk_size : int, optional
        Points per Dask task (default: about 8 tasks per worker, at most 64 points).
    client : distributed.Client, optional
        Use this client (tests); ``scheduler`` and ``workers`` are then ignored.
    on_chunk : callable, optional
        ``on_chunk(done, total)`` after each finished chunk.
    log : callable, optional
        Where to print the dashboard address and such (default ``print``).

    Returns
    -------
    SweepResult
    """
    say = log or print
    out = Path(out_dir)
    parts = out / "parts"
    parts.mkdir(parents=True, exist_ok=True)
    t0 = time.monotonic()
    pts = points(spec)
    wanted = {p["point_id"] for p in pts}
    existing = _read_rows([out / "results.parquet", *sorted(parts.glob("*.parquet"))]) \
        if (out / "results.parquet").exists() or any(parts.glob("*.parquet")) else []
    done = {r["point_id"]: r for r in existing}
    todo = [p for p in pts if p["point_id"] not in done]
    skipped = len(pts) - len(todo)
    if skipped:
        say(f"sweep {spec.name}: {skipped} of {len(pts)} points already done in {out}")
    dashboard = None
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(pts), initial=skipped, desc=f"sweep {spec.name}", unit="pt",
                   smoothing=0.05)
    try:
        if todo and workers == 0 and client is None and scheduler is None:
            for chunk in _chunks(todo, chunk_size or 16):
                _chunk_done(evaluate_points(spec, chunk), spec, parts, done, bar, on_chunk,
                            len(pts))
        elif todo:
            dashboard = _run_dask(spec, todo, parts, done, bar, scheduler, workers, chunk_size,
                                  client, on_chunk, len(pts), say)
    finally:
        if bar:
            bar.close()
        rows = sorted((r for pid, r in done.items() if pid in wanted), key=lambda r: r["index"])
        if rows:
            _write_parquet(rows, spec, out / "results.parquet")
            for p in parts.glob("*.parquet"):
                p.unlink()
    wall = time.monotonic() - t0
    summary = summarize(rows, spec, wall)
    summary["computed"] = len(todo)
    summary["skipped"] = skipped
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    plot_sweep(rows, spec, out)
    return SweepResult(rows, summary, out, len(todo), skipped, dashboard)


def _save_part(rows: Sequence[Mapping[str, Any]], spec: SweepSpec, parts: Path) -> None:
    key = hashlib.sha256("".join(r["point_id"] for r in rows).encode()).hexdigest()[:20]
    _write_parquet(rows, spec, parts / f"part-{key}.parquet")


def _chunk_done(rows: Sequence[Mapping[str, Any]], spec: SweepSpec, parts: Path,
                done: dict[str, Any], bar: Any, on_chunk: Any, total: int) -> None:
    """Save a computed chunk as a part file, count it done, show the progress."""
    _save_part(rows, spec, parts)
    for r in rows:
        done[r["point_id"]] = r
    if bar:
        bar.update(len(rows))
    if on_chunk:
        on_chunk(len(done), total)


def _run_dask(spec: SweepSpec, todo: Sequence[Mapping[str, Any]], parts: Path,
              done: dict[str, Any], bar: Any, scheduler: str | None, workers: int | None,
              chunk_size: int | None, client: Any, on_chunk: Any, total: int,
              say: Callable[[str], None]) -> str | None:
    from distributed import Client, LocalCluster, as_completed

    from piezoctl import signals

    cluster = None
    own = client is None
    try:
        if client is None:
            if scheduler is not None:
                client = Client(scheduler, timeout="20s")
            else:
                n_workers = workers or os.cpu_count() or 1
                # a stop while the workers start is raised once they can be shut down (cut
                # half-way, the cluster is left to Dask's exit hook, which fails on it)
                with signals.deferred():
                    cluster = LocalCluster(n_workers=n_workers, threads_per_worker=1,
                                           processes=True, dashboard_address=":0",
                                           silence_logs=logging.CRITICAL)
                    client = Client(cluster)
        dashboard = client.dashboard_link
        n_workers = max(1, len(client.scheduler_info().get("workers", {})))
        say(f"sweep {spec.name}: {len(todo)} points on {n_workers} Dask worker(s) at "
            f"{client.scheduler.address}; dashboard {dashboard}")
        size = chunk_size or max(1, min(64, math.ceil(len(todo) / (8 * n_workers))))
        spec_f = client.scatter(spec, broadcast=True)
        futures = [client.submit(evaluate_points, spec_f, chunk, pure=False, retries=3)
                   for chunk in _chunks(list(todo), size)]
        for fut in as_completed(futures):
            _chunk_done(fut.result(), spec, parts, done, bar, on_chunk, total)
        return dashboard
    finally:
        if own:  # Ctrl-C, SIGTERM, SIGHUP too: the workers are shut down, none is left
            if client is not None:
                client.close()
            if cluster is not None:
                cluster.close()
