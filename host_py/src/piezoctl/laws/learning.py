"""The learning feedforward (issue 21): iterative learning control over one period of a
periodic reference, ``[learning] kind = "ilc"`` (docs/learning.md).

No learning math lives here: :class:`Ilc` is a thin class over the C of
``controller_c/include/pz/pz_ilc.h`` (the code the target runs), in the float or double
build. This module adds what the host needs around it: the parameters from an experiment's
``[learning]`` table, the Q-filter half-width for a bandwidth, the model's
monotone-convergence check, and the table files (saved into a run folder, loaded to start a
later run already learned).
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from piezoctl.errors import PiezoctlError

__all__ = ["TABLE_FILE", "Ilc", "IlcParams", "LearningError", "convergence",
           "filter_half_width", "load_table", "q_response", "save_table"]

#: The learned table's file name in a run folder.
TABLE_FILE = "learning_table.csv"
#: Freeze reasons (the C's PZ_ILC_FROZEN_* bits) by name.
FROZEN_REASONS = {1: "done", 2: "error grew", 4: "frozen by the loop"}


class LearningError(PiezoctlError, ValueError):
    """A learning table file or parameter that cannot be used (one line, naming it)."""


def filter_half_width(filter_hz: float, rate_hz: float, half_max: int = 32) -> int:
    """The Q-filter half-width m whose -3 dB bandwidth is closest to ``filter_hz``.

    The Q-filter is the triangle of half-width m (two moving averages of m + 1 samples),
    :func:`q_response`; m = 0 is no filter (Q = 1).

    Parameters
    ----------
    filter_hz : float
        The wanted -3 dB bandwidth [Hz].
    rate_hz : float
        The sample rate [Hz].
    half_max : int, optional
        The C's PZ_ILC_HALF_MAX.

    Returns
    -------
    int
        m in 0..half_max.
    """
    if filter_hz >= rate_hz / 2:
        return 0
    best, best_err = 0, math.inf
    f = np.linspace(0.0, rate_hz / 2, 20001)
    for m in range(half_max + 1):
        mag = np.abs(q_response(m, 2 * np.pi * f / rate_hz))
        below = f[mag < 1 / math.sqrt(2)]
        bw = below[0] if below.size else rate_hz / 2
        err = abs(math.log(bw / filter_hz))
        if err < best_err:
            best, best_err = m, err
    return best


def q_response(m: int, w: np.ndarray) -> np.ndarray:
    """Q(e^{jw}) of the triangle of half-width m (real, zero phase, Q(1) = 1).

    Parameters
    ----------
    m : int
        Half-width.
    w : ndarray
        Normalised angular frequency [rad/sample].
    """
    w = np.asarray(w, dtype=float)
    q = np.array([(m + 1 - i) / float((m + 1) ** 2) for i in range(m + 1)])
    out = np.full(w.shape, q[0])
    for i in range(1, m + 1):
        out = out + 2 * q[i] * np.cos(i * w)
    return out


def convergence(P: np.ndarray, gain: float, lead: int, half: int, n: int) -> np.ndarray:
    """|Q(e^{jw})(1 - gain e^{jw lead} P(e^{jw}))| at the harmonics w_h = 2 pi h / n.

    The monotone-convergence condition of the learning (in the 2-norm over a period, for a
    linear loop): every value < 1 over the band.

    Parameters
    ----------
    P : ndarray, complex
        The loop the learning sees, from the correction added to the reference to the tip,
        at harmonics h = 0 .. len(P) - 1 of the period.
    gain : float
        The learning gain.
    lead : int
        The phase lead [samples].
    half : int
        The Q-filter half-width.
    n : int
        Samples per period.

    Returns
    -------
    ndarray
        One value per harmonic.
    """
    h = np.arange(len(P))
    w = 2 * np.pi * h / n
    return np.abs(q_response(half, w) * (1 - gain * np.exp(1j * w * lead) * P))


@dataclass(frozen=True)
class IlcParams:
    """The C's ``pz_ilc_params_t``, from an experiment's ``[learning]`` table.

    Attributes
    ----------
    n : int
        Samples per period.
    gain : float
        Learning gain, (0, 2].
    lead : int
        Phase lead [samples].
    half : int
        Q-filter half-width (:func:`filter_half_width` of ``[learning] filter``).
    limit : float
        |table| limit [m].
    grow : float
        Freeze when a period's peak |e| exceeds ``grow`` x the best period (0: never).
    periods : int
        Learning updates before the table freezes (0: forever).
    table : str or None
        A saved table to start from.
    """

    n: int
    gain: float = 0.5
    lead: int = 0
    half: int = 0
    limit: float = 1e-5
    grow: float = 2.0
    periods: int = 20
    table: str | None = None

    @classmethod
    def from_experiment(cls, exp: Any) -> IlcParams | None:
        """The learning of ``exp`` (``exp.learning``, validated by the loader), or None.

        Parameters
        ----------
        exp : Experiment
            The experiment.
        """
        lr = getattr(exp, "learning", None)
        if not lr:
            return None
        return cls(n=lr["n"], gain=lr["gain"], lead=lr["lead"],
                   half=filter_half_width(lr["filter"], exp.rate_hz), limit=lr["limit"],
                   grow=lr["freeze"], periods=lr["periods"], table=lr["table"])


class Ilc:
    """The C learning (``pz_ilc_*``) with its tables in a numpy-owned buffer.

    Parameters
    ----------
    params : IlcParams
        The parameters; ``params.table`` (a file) is loaded as the first period's table.
    precision : {"f32", "f64"}, optional
        The C build (f32: what the target runs).

    Raises
    ------
    LearningError
        Parameters the C refuses, or a table file that does not fit.
    """

    def __init__(self, params: IlcParams, precision: str = "f32") -> None:
        from piezoctl.controller import backend

        self.params = params
        mod = backend(precision)
        self.ffi, self.lib = mod.ffi, mod.lib
        self._p = self.ffi.new("pz_ilc_params_t *", {
            "gain": params.gain, "limit": params.limit, "grow": params.grow, "n": params.n,
            "lead": params.lead, "half": params.half, "periods": params.periods})
        self._inst = self.ffi.new("pz_ilc_t *")
        self._store = self.ffi.new("pz_real[]", 4 * params.n)
        self._c = self.ffi.new("pz_real *")
        st = self.lib.pz_ilc_init(self._inst, self._p, self._store, params.n)
        if st:
            raise LearningError(f"learning parameters refused by the C (status {st:#x}): "
                                f"gain {params.gain:g}, lead {params.lead}, half-width "
                                f"{params.half}, n {params.n}, limit {params.limit:g} m")
        if params.table:
            self.load(load_table(params.table, params.n, params.limit))

    def step(self, e: float, hold: bool = False) -> float:
        """One sample: the correction [m] to add to this sample's reference.

        Parameters
        ----------
        e : float
            The tip error r - y measured in this sample [m].
        hold : bool, optional
            Learn nothing from this sample (the output saturated).
        """
        self.lib.pz_ilc_step(self._inst, e, 1 if hold else 0, self._c)
        return float(self._c[0])

    def table(self) -> np.ndarray:
        """The learned table (``pz_ilc_table``: what the next period applies) [m]."""
        n = self.params.n
        out = self.ffi.new("pz_real[]", n)
        self.lib.pz_ilc_table(self._inst, out, n)
        return np.array(list(out), dtype=float)

    def load(self, table: np.ndarray) -> None:
        """Start from ``table`` (period 0 replays it).

        Parameters
        ----------
        table : ndarray
            One value per sample of the period [m].
        """
        buf = self.ffi.new("pz_real[]", [float(v) for v in table])
        if self.lib.pz_ilc_load(self._inst, buf, len(table)):
            raise LearningError(f"learning table refused: {len(table)} values for a period of "
                                f"{self.params.n} samples, |c| <= {self.params.limit:g} m")

    def freeze(self, reasons: int = 4) -> None:
        """Freeze the learning (a fault, a wave change); 0 unfreezes.

        Parameters
        ----------
        reasons : int, optional
            PZ_ILC_FROZEN_* bits (default: by the loop).
        """
        self.lib.pz_ilc_freeze(self._inst, reasons)

    def restart(self) -> None:
        """Re-phase to sample 0 keeping the last whole period's table (a reference jump)."""
        self.lib.pz_ilc_restart(self._inst)

    def reset(self) -> None:
        """Table to zero, learning armed again."""
        self.lib.pz_ilc_reset(self._inst)

    @property
    def frozen(self) -> int:
        """PZ_ILC_FROZEN_* bits (0 while learning)."""
        return int(self._inst.frozen)

    @property
    def updates(self) -> int:
        """Periods whose table was learned."""
        return int(self._inst.updates)

    @property
    def last_peak(self) -> float:
        """Peak |e| of the last whole period [m]."""
        return float(self._inst.last_peak)

    def frozen_why(self) -> str:
        """The freeze reasons in words ("" while learning)."""
        return ", ".join(w for b, w in FROZEN_REASONS.items() if self.frozen & b)


def save_table(path: str | Path, table: np.ndarray, rate_hz: float) -> Path:
    """Write a learned table as CSV (``sample, correction_m``), one row per sample.

    Parameters
    ----------
    path : str or Path
        A run folder (the file is :data:`TABLE_FILE` in it) or a file.
    table : ndarray
        The table [m].
    rate_hz : float
        The sample rate it was learned at (a comment line).

    Returns
    -------
    Path
        The file written.
    """
    p = Path(path)
    if p.is_dir():
        p = p / TABLE_FILE
    with p.open("w", newline="") as f:
        f.write(f"# piezoctl learning table: {len(table)} samples per period at {rate_hz:g} Hz\n")
        w = csv.writer(f)
        w.writerow(["sample", "correction_m"])
        for i, v in enumerate(table):
            w.writerow([i, repr(float(v))])
    return p


def load_table(path: str | Path, n: int, limit: float) -> np.ndarray:
    """Read a table written by :func:`save_table` (a run folder or the file).

    Parameters
    ----------
    path : str or Path
        The file, or a run folder holding :data:`TABLE_FILE`.
    n : int
        The period's samples it must have.
    limit : float
        The |value| limit [m] of the learning it starts.

    Raises
    ------
    LearningError
        A missing file, a row that is not a number, a wrong length or a value beyond the
        limit (one line naming the file).
    """
    p = Path(path)
    if p.is_dir():
        p = p / TABLE_FILE
    try:
        rows = [r for r in csv.reader(p.read_text().splitlines()) if r and not r[0].startswith("#")]
    except OSError as exc:
        raise LearningError(f"{p}: learning table: cannot read ({exc.strerror})") from None
    try:
        vals = np.array([float(r[1]) for r in rows[1:]])
    except (ValueError, IndexError):
        raise LearningError(f"{p}: learning table: rows must be 'sample, correction_m' "
                            "numbers") from None
    if vals.size != n:
        raise LearningError(f"{p}: learning table has {vals.size} samples, the period has {n}")
    if not np.all(np.isfinite(vals)) or np.max(np.abs(vals)) > limit:
        raise LearningError(f"{p}: learning table: a value is beyond learning.limit "
                            f"{limit:g} m or not finite")
    return vals
