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

__all__ = ["TABLE_FILE", "Ilc", "IlcParams", "LearningError", "convergence", "harmonics_for",
           "learning_filter", "load_table", "robust_filter", "save_table"]

#: The learned table's file name in a run folder.
TABLE_FILE = "learning_table.csv"
#: Freeze reasons (the C's PZ_ILC_FROZEN_* bits) by name.
FROZEN_REASONS = {1: "done", 2: "error grew", 4: "frozen by the loop"}


class LearningError(PiezoctlError, ValueError):
    """A learning table file or parameter that cannot be used (one line, naming it)."""


def harmonics_for(filter_hz: float, period_s: float, n: int, harm_max: int = 64) -> int:
    """The harmonics H the learning keeps for a Q-filter bandwidth: those at or below
    ``filter_hz`` (Q_h = 1 for h <= H, 0 above: a zero-phase filter over the period).

    Parameters
    ----------
    filter_hz : float
        The Q-filter bandwidth [Hz].
    period_s : float
        The reference's period [s].
    n : int
        Samples per period (H <= (n - 2) / 2).
    harm_max : int, optional
        The C's PZ_ILC_HARM_MAX.
    """
    return int(max(0, min(harm_max, (n - 2) // 2, math.floor(filter_hz * period_s + 1e-9))))


def learning_filter(P_model: np.ndarray | None, gain: float, lead: int, n: int,
                    harmonics: int) -> np.ndarray:
    """L_h = gain e^{j w_h lead} / P^(w_h), h = 0..H (without a model: gain e^{j w_h lead}).

    Parameters
    ----------
    P_model : ndarray, complex, or None
        The model's loop (correction -> tip) at the harmonics 0..H (:func:`loop_response`).
    gain : float
        The learning gain.
    lead : int
        The phase lead [samples].
    n : int
        Samples per period.
    harmonics : int
        H.
    """
    h = np.arange(harmonics + 1)
    L = gain * np.exp(1j * 2 * np.pi * h * lead / n)
    if P_model is not None:
        L = L / np.asarray(P_model[:harmonics + 1])
    L[0] = L[0].real
    return L


def robust_filter(P_model: np.ndarray, P_corners: list[np.ndarray], gain: float,
                  margin: float = 0.9) -> tuple[np.ndarray, np.ndarray]:
    """A learning filter that converges on the model and on every corner plant.

    Per harmonic h, L_h = g e^{j phi} / P^_h with g in (0, gain] and phi in [-80, 80] deg
    chosen to minimise the worst |1 - L_h P_h| over the model and the corners; a harmonic
    where that worst value is not below ``margin`` is not learned (Q_h = 0).

    Parameters
    ----------
    P_model : ndarray, complex
        The design model's loop at the harmonics 0..H.
    P_corners : list of ndarray
        The loops of the plants the learning must also converge on (e.g. +-10 %).
    gain : float
        The largest learning gain.
    margin : float, optional
        The worst contraction accepted per period.

    Returns
    -------
    (L, Q)
        complex L_h, real Q_h (1 or 0).
    """
    P0 = np.asarray(P_model, dtype=complex)
    allP = np.array([P0, *[np.asarray(c, dtype=complex)[:len(P0)] for c in P_corners]])
    g = np.linspace(gain / 20, gain, 20)[:, None]
    phi = np.radians(np.linspace(-80, 80, 33))[None, :]
    cand = (g * np.exp(1j * phi)).ravel()  # L_h P^_h
    L = np.zeros(len(P0), dtype=complex)
    Q = np.zeros(len(P0))
    for h in range(len(P0)):
        ratio = allP[:, h] / P0[h]  # P_c / P^
        worst = np.max(np.abs(1 - cand[:, None] * ratio[None, :]), axis=1)
        if h == 0:  # DC: real L only
            worst = np.where(np.abs(cand.imag) > 1e-12, np.inf, worst)
        i = int(np.argmin(worst))
        if worst[i] < margin:
            L[h], Q[h] = cand[i] / P0[h], 1.0
    L[0] = L[0].real
    return L, Q


def convergence(P: np.ndarray, L: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """|Q_h (1 - L_h P_h)| per harmonic: the monotone-convergence condition of the learning
    (in the 2-norm over a period, for a linear loop) is every value < 1.

    Parameters
    ----------
    P : ndarray, complex
        The loop the learning acts on (correction -> tip) at the harmonics 0..H: the design
        model's, or a mismatched plant's to check robustness.
    L : ndarray, complex
        The learning filter (:func:`learning_filter`).
    Q : ndarray
        The Q-filter, real in [0, 1].
    """
    H = len(L)
    return np.abs(np.asarray(Q[:H]) * (1 - np.asarray(L) * np.asarray(P[:H])))


@dataclass(frozen=True)
class IlcParams:
    """The C's ``pz_ilc_params_t`` and the numbers it was made from.

    Attributes
    ----------
    n : int
        Samples per period.
    L : tuple of complex
        The learning filter L_h, h = 0..H (:func:`learning_filter`).
    Q : tuple of float
        The Q-filter Q_h in [0, 1].
    limit : float
        |c(k)| limit [m].
    grow : float
        Freeze when a period's peak |e| exceeds ``grow`` x the best period (0: never).
    periods : int
        Learning updates before the table freezes (0: forever).
    table : str or None
        A saved table to start from.
    """

    n: int
    L: tuple[complex, ...] = (0.5,)
    Q: tuple[float, ...] = (1.0,)
    limit: float = 1e-5
    grow: float = 2.0
    periods: int = 20
    table: str | None = None

    @property
    def harmonics(self) -> int:
        """H, the highest learned harmonic."""
        return len(self.L) - 1

    @classmethod
    def from_experiment(cls, exp: Any, P_model: np.ndarray | None = None) -> IlcParams | None:
        """The learning of ``exp`` (``exp.learning``, validated by the loader), or None.

        Parameters
        ----------
        exp : Experiment
            The experiment.
        P_model : ndarray, complex, optional
            The model's loop at the harmonics (:func:`loop_response`), needed when
            ``[learning] inverse = true``; None: L = gain e^{j w lead}.
        """
        lr = getattr(exp, "learning", None)
        if not lr:
            return None
        n = lr["n"]
        H = harmonics_for(lr["filter"], n / exp.rate_hz, n)
        L = learning_filter(P_model if lr.get("inverse", True) else None, lr["gain"],
                            lr["lead"], n, H)
        return cls(n=n, L=tuple(complex(v) for v in L), Q=(1.0,) * (H + 1),
                   limit=lr["limit"], grow=lr["freeze"], periods=lr["periods"],
                   table=lr["table"])


class Ilc:
    """The C learning (``pz_ilc_*``), its cos / sin table in a cffi-owned buffer.

    Parameters
    ----------
    params : IlcParams
        The parameters; ``params.table`` (a file) is loaded as the starting table.
    precision : {"f32", "f64"}, optional
        The C build (f32: what the target runs).

    Raises
    ------
    LearningError
        Parameters the C refuses, or a table file that does not fit.
    """

    def __init__(self, params: IlcParams, precision: str = "f32") -> None:
        from piezoctl.laws.controller import backend

        self.params = params
        mod = backend(precision)
        self.ffi, self.lib = mod.ffi, mod.lib
        H, n = params.harmonics, params.n
        self._p = self.ffi.new("pz_ilc_params_t *")
        if H > int(self.lib.PZ_ILC_HARM_MAX):
            raise LearningError(f"learning: {H} harmonics, at most {int(self.lib.PZ_ILC_HARM_MAX)}")
        for h in range(H + 1):
            self._p.l_re[h] = params.L[h].real
            self._p.l_im[h] = params.L[h].imag
            self._p.q[h] = params.Q[h]
        self._p.limit, self._p.grow, self._p.n = params.limit, params.grow, n
        self._p.harmonics, self._p.periods = H, params.periods
        w = 2 * np.pi * np.arange(n) / n
        self._cs = self.ffi.new("pz_real[]", [*np.cos(w).tolist(), *np.sin(w).tolist()])
        self._inst = self.ffi.new("pz_ilc_t *")
        self._c = self.ffi.new("pz_real *")
        st = self.lib.pz_ilc_init(self._inst, self._p, self._cs)
        if st:
            raise LearningError(f"learning parameters refused by the C (status {st:#x}): "
                                f"n {n}, {H} harmonics, limit {params.limit:g} m, "
                                f"grow {params.grow:g}")
        if params.table:
            self.load(load_table(params.table, n, params.limit))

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
        """The learned table c(k), k = 0..n-1 (``pz_ilc_table``) [m]."""
        n = self.params.n
        out = self.ffi.new("pz_real[]", n)
        self.lib.pz_ilc_table(self._inst, out, n)
        return np.array(list(out), dtype=float)

    def coefficients(self) -> tuple[np.ndarray, np.ndarray]:
        """The table's harmonics a_0..a_H, b_0..b_H [m] (what ``pz_ilc_load`` computed
        from a loaded table; the target is given these, WAVE_TABLE_SEL 2)."""
        H = self.params.harmonics
        return (np.array([float(self._inst.a[h]) for h in range(H + 1)]),
                np.array([float(self._inst.b[h]) for h in range(H + 1)]))

    def load(self, table: np.ndarray) -> None:
        """Start from ``table``: its harmonics 0..H become the correction, sample 0.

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
        """Re-phase to sample 0 keeping the table, dropping this partial period's error."""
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
