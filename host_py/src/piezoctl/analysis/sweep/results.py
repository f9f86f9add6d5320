"""The rows of a sweep: parquet files (units in the schema metadata), the summary with
Wilson intervals, the parameter pair that best separates unstable points."""

from __future__ import annotations

import itertools
import json
import math
import os
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from piezoctl.analysis.sweep.spec import STATUSES, UNITS, SweepSpec


def _schema(rows: Sequence[Mapping[str, Any]], spec: SweepSpec) -> Any:
    import pyarrow as pa

    table = pa.Table.from_pylist(list(rows))
    fields_ = [f.with_metadata({"unit": UNITS[f.name]}) if f.name in UNITS else f
               for f in table.schema]
    meta = {"units": json.dumps({f.name: UNITS[f.name] for f in table.schema
                                 if f.name in UNITS}),
            "sweep": json.dumps({"name": spec.name, "source": spec.source,
                                 **spec.fingerprint()})}
    return table.cast(pa.schema(fields_, metadata=meta))


def _write_parquet(rows: Sequence[Mapping[str, Any]], spec: SweepSpec, path: Path) -> None:
    import pyarrow.parquet as pq

    tmp = path.with_name(path.name + ".tmp")
    pq.write_table(_schema(rows, spec), tmp)
    os.replace(tmp, path)  # atomic: a part is either whole or absent


def _read_rows(paths: Iterable[Path]) -> list[dict[str, Any]]:
    import pyarrow.parquet as pq

    rows: list[dict[str, Any]] = []
    for p in paths:
        try:
            rows.extend(pq.read_table(p).to_pylist())
        except Exception:  # noqa: BLE001 - a torn file from a crash: its points rerun
            continue
    return rows


def wilson_interval(k: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion ``k/n`` (scipy's ``binomtest``).

    Parameters
    ----------
    k : int
        Successes.
    n : int
        Trials.
    confidence : float, optional
        Confidence level of the interval.
    """
    if n == 0:
        return (0.0, 1.0)
    from scipy.stats import binomtest

    ci = binomtest(k, n).proportion_ci(confidence_level=confidence, method="wilson")
    return (float(ci.low), float(ci.high))


def summarize(rows: Sequence[Mapping[str, Any]], spec: SweepSpec, wall_s: float | None
              ) -> dict[str, Any]:
    """``summary.json``: counts, fractions with 95 % Wilson intervals, the worst points.

    Parameters
    ----------
    rows : sequence of mapping
        The sweep's rows (one per point).
    spec : SweepSpec
        The sweep.
    wall_s : float or None
        Wall time of the sweep [s], recorded when given.
    """
    n = len(rows)
    count = {s: sum(r["status"] == s for r in rows) for s in STATUSES}
    varied = [f"factor_{r.name}" for r in spec.random] + [k for k, _ in spec.grid]

    def brief(r: Mapping[str, Any]) -> dict[str, Any]:
        keep = ["index", "point_id", "status", "spectral_radius", "tail_max_error_m",
                "peak_abs_u_V", *varied]
        return {k: r[k] for k in keep if k in r}

    finite_rho = [r for r in rows if math.isfinite(r["spectral_radius"])]
    by_rho = sorted(finite_rho, key=lambda r: -r["spectral_radius"])[:10]
    by_err = sorted((r for r in rows if math.isfinite(r["tail_max_error_m"])),
                    key=lambda r: -r["tail_max_error_m"])[:10]
    out = {
        "sweep": spec.name, "source": spec.source, "experiment": spec.experiment.name,
        "controller": spec.experiment.controller, "plant": spec.experiment.plant,
        "n": n, "counts": count,
        "fraction_unstable": count["unstable"] / n if n else math.nan,
        "fraction_unstable_ci95": wilson_interval(count["unstable"], n),
        "fraction_not_settled": count["not_settled"] / n if n else math.nan,
        "fraction_not_settled_ci95": wilson_interval(count["not_settled"], n),
        "fraction_invalid": count["invalid"] / n if n else math.nan,
        "worst_spectral_radius": [brief(r) for r in by_rho],
        "worst_tail_error": [brief(r) for r in by_err],
        "varied": varied,
    }
    if wall_s is not None:
        out["wall_time_s"] = wall_s
    return out


def separating_pair(rows: Sequence[Mapping[str, Any]], columns: Sequence[str]
                    ) -> tuple[str, str] | None:
    """The two columns whose linear discriminant (least squares on ±1 labels, standardised
    features) best separates unstable from the other points; None with < 2 columns.

    Parameters
    ----------
    rows : sequence of mapping
        The sweep's rows (``status`` and the columns).
    columns : sequence of str
        Candidate columns (the varied factors).
    """
    if len(columns) < 2:
        return None
    y = np.array([1.0 if r["status"] == "unstable" else -1.0 for r in rows])
    X = {c: np.array([float(r[c]) for r in rows]) for c in columns}
    best, best_acc = None, -1.0
    for a, b in itertools.combinations(columns, 2):
        cols = []
        for c in (a, b):
            v = X[c]
            sd = float(np.std(v))
            cols.append((v - np.mean(v)) / sd if sd > 0 else v * 0.0)
        M = np.column_stack([np.ones_like(y), *cols])
        w, *_ = np.linalg.lstsq(M, y, rcond=None)
        acc = float(np.mean(np.sign(M @ w) == y))
        if acc > best_acc:
            best, best_acc = (a, b), acc
    return best
