"""``frf.csv``, the file ``piezoctl frf`` writes: its columns, its writer and its reader
(the measured frequency response a filter design reads back, :mod:`piezoctl.laws.filters`)."""

from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["CSV_COLUMNS", "read_frf_csv", "write_frf_csv"]

#: The columns of ``frf.csv``, in order.
CSV_COLUMNS = ("f_hz", "mag_m_per_v", "phase_deg", "coherence", "q_mag_c_per_v",
               "q_phase_deg", "q_coherence")


def write_frf_csv(path: Path, res: Any) -> None:
    """``frf.csv``: one row per excited line, the columns of :data:`CSV_COLUMNS` (phase in
    degrees, wrapped to (-180, 180]).

    Parameters
    ----------
    path : Path
        The file.
    res : piezoctl.analysis.frf.FrfResult
        The measurement.
    """
    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(CSV_COLUMNS)
        for i in range(res.f_hz.size):
            w.writerow([f"{res.f_hz[i]:.6g}", f"{abs(res.tip[i]):.9e}",
                        f"{math.degrees(np.angle(res.tip[i])):.6f}",
                        f"{res.tip_coherence[i]:.6f}", f"{abs(res.charge[i]):.9e}",
                        f"{math.degrees(np.angle(res.charge[i])):.6f}",
                        f"{res.charge_coherence[i]:.6f}"])


def read_frf_csv(path: str | Path) -> dict[str, np.ndarray]:
    """Read an ``frf.csv`` back: column name -> array (the tip and charge responses also
    as complex ``tip`` and ``charge``).

    Parameters
    ----------
    path : str or Path
        The file.

    Raises
    ------
    ValueError
        Its header is not :data:`CSV_COLUMNS`.
    """
    with open(path, newline="", encoding="utf-8") as fh:
        rows = list(csv.reader(fh))
    if not rows or tuple(rows[0]) != CSV_COLUMNS:
        raise ValueError(f"{path}: not an frf.csv (header must be {','.join(CSV_COLUMNS)})")
    data = np.array(rows[1:], dtype=float).reshape(-1, len(CSV_COLUMNS))
    out = {c: data[:, i] for i, c in enumerate(CSV_COLUMNS)}
    out["tip"] = out["mag_m_per_v"] * np.exp(1j * np.radians(out["phase_deg"]))
    out["charge"] = out["q_mag_c_per_v"] * np.exp(1j * np.radians(out["q_phase_deg"]))
    return out
