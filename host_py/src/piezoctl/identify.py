"""Identification of eq. (8) from recorded runs (``piezoctl identify``).

Measured per control period: V (the log's ``u``), the tip y, the charge Q and the current
dQ/dt.  With F_m = 0 and y = phi(l) q (docs/identification.md):

* mechanical (8a) divided by m and written in y:
  ``y'' + (g/m) y' + (k/m) y + (phi k1/m) Q = 0``: identifiable are ``g/m``, ``k/m`` and
  ``phi k1/m`` (no input of known scale enters it, so m and phi are not);
* electrical (8b) in y: ``L Q'' + R Q' + k2 Q + (k3/phi) y + f(Q) = V``: identifiable are
  ``L``, ``R``, ``k3/phi`` and ``k2`` plus the linear part of f (the hysteresis's small
  signal slope trades with k2 unless the excitation makes the elements slip).

The time-domain regressions use central differences of zero-phase low-pass filtered
signals (the same filter on every column, so the linear equations still hold exactly) and
``V`` at a sample as the mean of the zero-order-held commands either side.  Least squares
by :func:`scipy.optimize.lsq_linear` (bounded: MRC stiffnesses >= 0), standard errors from
the residual variance and the (unconstrained) normal matrix.

The hysteresis is a sum of elasto-slide (stop) operators on a fixed, ordered grid of slip
widths r_j = e_rc,j / beta_j in D = Q / (w_p l_p): ``f = h_p sum_j beta_j s_{r_j}(D)``,
linear in beta >= 0; the elements with beta_j > 0 are the MRC elements (ordered
thresholds by construction).  A Prandtl-Ishlinskii model (play operators, weights >= 0,
NNLS) is fitted on the same data for comparison.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy import optimize, signal

__all__ = ["IdentResult", "fit_runs", "fit_percent", "load_run", "play", "stop"]

#: Slip widths of the MRC grid as fractions of the largest |D| recorded.
GRID_FRACTIONS = np.geomspace(0.002, 0.5, 24)
#: Largest number of MRC elements written (piezoctl_emulator.hysteresis.MAX_ELEMENTS).
MAX_ELEMENTS = 8


def load_run(run_dir: str | Path) -> dict[str, np.ndarray]:
    """The columns ``t, u, y, Q, Qdot`` of ``RUN_DIR/log.csv`` (or a log.csv path).

    Raises
    ------
    FileNotFoundError
        No log.csv.
    ValueError
        A needed column is missing, or fewer than 100 rows, or non-finite values.
    """
    p = Path(run_dir)
    if p.is_dir():
        p = p / "log.csv"
    if not p.is_file():
        raise FileNotFoundError(f"{p}: no such log (expected RUN_DIR/log.csv)")
    import csv

    with open(p, newline="") as fh:
        header = next(csv.reader(fh))
    need = ["t", "u", "y", "Q", "Qdot"]
    missing = [c for c in need if c not in header]
    if missing:
        raise ValueError(f"{p}: column(s) {', '.join(missing)} missing")
    idx = [header.index(c) for c in need]
    data = np.loadtxt(p, delimiter=",", skiprows=1, usecols=idx, ndmin=2)
    if data.shape[0] < 100:
        raise ValueError(f"{p}: {data.shape[0]} rows, need at least 100")
    if not np.all(np.isfinite(data)):
        raise ValueError(f"{p}: non-finite values in {', '.join(need)}")
    return {c: data[:, i] for i, c in enumerate(need)} | {"source": np.array(str(p))}


def stop(D: np.ndarray, r: float) -> np.ndarray:
    """Stop (elasto-slide) operator of width r on the sequence D, from the virgin state."""
    out = np.empty_like(D)
    s, prev = 0.0, 0.0
    for i, d in enumerate(D):
        s = min(max(s + d - prev, -r), r)
        prev = d
        out[i] = s
    return out


def play(D: np.ndarray, r: float) -> np.ndarray:
    """Play (backlash) operator of width r: D minus the stop operator."""
    return D - stop(D, r)


def fit_percent(y: np.ndarray, yhat: np.ndarray) -> float:
    """``100 (1 - ||y - yhat|| / ||y - mean(y)||)``."""
    return float(100.0 * (1.0 - np.linalg.norm(y - yhat) / np.linalg.norm(y - np.mean(y))))


@dataclass
class IdentResult:
    """Fitted combinations (value, standard error), the stated inputs, the hysteresis."""

    combos: dict[str, tuple[float, float]]
    m: float
    phi_l: float
    h_p: float
    area: float
    beta: list[float] = field(default_factory=list)
    e_rc: list[float] = field(default_factory=list)
    pi_weights: list[float] = field(default_factory=list)
    pi_widths: list[float] = field(default_factory=list)
    pi_k2: float = 0.0
    rms: dict[str, float] = field(default_factory=dict)

    def plant_values(self) -> dict[str, float]:
        """m, g, k, k1, k2, k3, L, R from the combinations and the stated m and phi(l)."""
        c = {k: v for k, (v, _) in self.combos.items()}
        return {"m": self.m, "g": c["g/m"] * self.m, "k": c["k/m"] * self.m,
                "k1": c["phi*k1/m"] * self.m / self.phi_l, "k2": c["k2"],
                "k3": c["k3/phi"] * self.phi_l, "L": c["L"], "R": c["R"]}


def _filtered(x: np.ndarray, Ts: float, cutoff: float | None) -> np.ndarray:
    if cutoff is None:
        return x
    sos = signal.butter(4, cutoff * 2 * Ts, output="sos")
    return signal.sosfiltfilt(sos, x)


def _ls(X: np.ndarray, b: np.ndarray, lb: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Bounded least squares on column-scaled X; value, standard error, residual RMS."""
    scale = np.linalg.norm(X, axis=0)
    scale[scale == 0] = 1.0
    Xs = X / scale
    res = optimize.lsq_linear(Xs, b, bounds=(lb * scale, np.full(X.shape[1], np.inf)),
                              method="bvls", lsmr_tol="auto")
    theta = res.x / scale
    r = b - X @ theta
    dof = max(1, X.shape[0] - X.shape[1])
    s2 = float(r @ r) / dof
    cov = s2 * np.linalg.pinv(Xs.T @ Xs)
    se = np.sqrt(np.clip(np.diag(cov), 0, None)) / scale
    return theta, se, math.sqrt(s2)


def fit_runs(runs: Sequence[dict[str, np.ndarray]], *, m: float, phi_l: float, h_p: float,
             area: float, cutoff: float | None = 1000.0, hysteresis: bool = True) -> IdentResult:
    """Fit eq. (8)'s identifiable combinations (and the MRC / PI hysteresis) to runs.

    Parameters
    ----------
    runs : sequence of dict
        From :func:`load_run`; all at the same rate.
    m, phi_l : float
        Stated modal mass [kg] and tip mode-shape value (not identifiable).
    h_p, area : float
        Patch thickness [m] and electrode area w_p l_p [m^2] (D = Q / area).
    cutoff : float or None, optional
        Zero-phase Butterworth low-pass [Hz] applied to every signal (None: none).
    hysteresis : bool, optional
        Fit MRC elements (else only the linear electrical equation).

    Returns
    -------
    IdentResult
    """
    Ts = float(runs[0]["t"][1] - runs[0]["t"][0])
    Dmax = max(float(np.max(np.abs(r["Q"]))) for r in runs) / area
    widths = GRID_FRACTIONS * Dmax
    mech_X, mech_b, el_X, el_b, pi_X = [], [], [], [], []
    for run in runs:
        u = run["u"]
        v = np.empty_like(u)
        v[1:] = 0.5 * (u[1:] + u[:-1])
        v[0] = u[0]
        y, Q, Qd = (_filtered(run[c], Ts, cutoff) for c in ("y", "Q", "Qdot"))
        v = _filtered(v, Ts, cutoff)
        sl = slice(1, -1)
        ydd = (y[2:] - 2 * y[1:-1] + y[:-2]) / Ts**2
        yd = (y[2:] - y[:-2]) / (2 * Ts)
        mech_X.append(np.column_stack([yd, y[sl], Q[sl]]))
        mech_b.append(-ydd)
        Qdd = (Qd[2:] - Qd[:-2]) / (2 * Ts)
        cols = [Qdd, Qd[sl], Q[sl], y[sl]]
        D = run["Q"] / area
        if hysteresis:
            stops = [h_p * stop(D, w) for w in widths]
            cols += [_filtered(s, Ts, cutoff)[sl] for s in stops]
            pi_X.append(np.column_stack([_filtered(h_p * D - s, Ts, cutoff)[sl]
                                         for s in stops]))
        el_X.append(np.column_stack(cols))
        el_b.append(v[sl])
    Xm, bm = np.vstack(mech_X), np.concatenate(mech_b)
    th_m, se_m, rms_m = _ls(Xm, bm, np.full(3, -np.inf))
    Xe, be = np.vstack(el_X), np.concatenate(el_b)
    nh = Xe.shape[1] - 4
    lb = np.concatenate([np.full(4, -np.inf), np.zeros(nh)])
    th_e, se_e, rms_e = _ls(Xe, be, lb)
    combos = {"g/m": (th_m[0], se_m[0]), "k/m": (th_m[1], se_m[1]),
              "phi*k1/m": (th_m[2], se_m[2]), "L": (th_e[0], se_e[0]),
              "R": (th_e[1], se_e[1]), "k2": (th_e[2], se_e[2]),
              "k3/phi": (th_e[3], se_e[3])}
    res = IdentResult(combos, m, phi_l, h_p, area, rms={"mech": rms_m, "elec": rms_e})
    if hysteresis:
        beta = th_e[4:]
        # an element whose slip voltage h_p e_rc is below 0.1 % of the peak command is noise
        vpeak = max(float(np.max(np.abs(r["u"]))) for r in runs)
        keep = h_p * beta * widths > 1e-3 * vpeak
        if np.count_nonzero(keep) > MAX_ELEMENTS:  # refit on the 8 strongest widths
            idx = np.sort(np.argsort(h_p * beta * widths * keep)[-MAX_ELEMENTS:])
            th_e, se_e, rms_e = _ls(Xe[:, np.r_[0:4, 4 + idx]], be, lb[:4 + MAX_ELEMENTS])
            beta, widths = np.zeros_like(beta), widths.copy()
            beta[idx] = th_e[4:]
            keep = np.zeros_like(keep)
            keep[idx] = beta[idx] > 0
            res.combos.update({"L": (th_e[0], se_e[0]), "R": (th_e[1], se_e[1]),
                               "k2": (th_e[2], se_e[2]), "k3/phi": (th_e[3], se_e[3])})
            res.rms["elec"] = rms_e
        res.beta = [float(b) for b in beta[keep]]
        res.e_rc = [float(b * w) for b, w in zip(beta[keep], widths[keep])]
        # PI comparison: f = k2' Q + h_p sum w_j play_j(D), w_j >= 0 (same linear part)
        Xp = np.column_stack([Xe[:, :4], np.vstack(pi_X)])
        th_p, _, rms_p = _ls(Xp, be, lb)
        res.pi_weights = [float(w) for w in th_p[4:]]
        res.pi_widths = [float(w) for w in widths]
        res.pi_k2 = float(th_p[2])
        res.rms["elec_pi"] = rms_p
    return res
