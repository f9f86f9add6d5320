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

The hysteresis is a sum of elasto-slide (stop) operators of slip widths
r_j = e_rc,j / beta_j in D = Q / (w_p l_p): ``f = h_p sum_j beta_j s_{r_j}(D)``.  First on a
fixed, ordered grid of widths (linear in beta >= 0); the strongest (at most 8) are then
refined, widths and beta jointly, by bounded nonlinear least squares (ordered widths,
beta >= 0; :func:`piezoctl.analysis.identify_hysteresis.refine_mrc`).  A Prandtl-Ishlinskii model
(play operators on a denser grid, signed weights with every partial sum >= 0, bounded
least squares in the partial sums) is fitted on the same data for comparison.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy import optimize, signal

from piezoctl.analysis.identify_hysteresis import pi_columns, pi_weights, refine_mrc, stops

__all__ = ["IdentResult", "fit_percent", "fit_runs", "load_run", "measured_loop", "play",
           "stop"]

#: Play widths of the Prandtl-Ishlinskii comparison fit as fractions of the largest |D|
#: recorded (47: every other one is the MRC grid; the denser grid halves the PI model's
#: discretisation error on paper_pi, docs/identification.md).
PI_GRID_FRACTIONS = np.geomspace(0.002, 0.5, 47)
#: Slip widths of the MRC grid as fractions of the largest |D| recorded.
GRID_FRACTIONS = PI_GRID_FRACTIONS[::2]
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
    """Stop (elasto-slide) operator of width r on the sequence D, from the virgin state.

    Parameters
    ----------
    D : ndarray
        Input sequence (e.g. charge [C]).
    r : float
        Operator width, in the unit of ``D``.
    """
    out = np.empty_like(D)
    s, prev = 0.0, 0.0
    for i, d in enumerate(D):
        s = min(max(s + d - prev, -r), r)
        prev = d
        out[i] = s
    return out


def play(D: np.ndarray, r: float) -> np.ndarray:
    """Play (backlash) operator of width r: D minus the stop operator.

    Parameters
    ----------
    D : ndarray
        Input sequence (e.g. charge [C]).
    r : float
        Operator width, in the unit of ``D``.
    """
    return D - stop(D, r)


def measured_loop(res: IdentResult, run: dict[str, np.ndarray]
                  ) -> tuple[np.ndarray, np.ndarray]:
    """The hysteresis element's voltage as the data give it: ``k2 Q + f(Q) = V - L Q'' -
    R Q' - (k3/phi) y`` with the fitted L, R, k3/phi, every signal processed as the fit
    processes it (amplifier lag, low-pass, central differences).

    Parameters
    ----------
    res : IdentResult
        The fit (:func:`fit_runs`).
    run : dict of str to ndarray
        A run's columns (:func:`load_run`).

    Returns
    -------
    Q, v : ndarray
        Charge [C] and that voltage [V] at the samples 1..n-2 of the run.
    """
    Ts = float(run["t"][1] - run["t"][0])
    amp_a = (math.exp(-2 * math.pi * res.amp_bandwidth * Ts)
             if math.isfinite(res.amp_bandwidth) else 0.0)
    _, _, X, b, _ = _columns(run, Ts, res.cutoff, np.empty(0), res.h_p, res.area, False,
                             amp_a)
    c = {k: v for k, (v, _) in res.combos.items()}
    return X[:, 2], b - X[:, 0] * c["L"] - X[:, 1] * c["R"] - X[:, 3] * c["k3/phi"]


def fit_percent(y: np.ndarray, yhat: np.ndarray) -> float:
    """``100 (1 - ||y - yhat|| / ||y - mean(y)||)``.

    Parameters
    ----------
    y : ndarray
        Measured signal.
    yhat : ndarray
        Model output, same shape.
    """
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
    amp_bandwidth: float = math.inf
    refine_nfev: int = 0
    cutoff: float | None = None

    def plant_values(self) -> dict[str, float]:
        """m, g, k, k1, k2, k3, L, R from the combinations and the stated m and phi(l)."""
        c = {k: v for k, (v, _) in self.combos.items()}
        return {"m": self.m, "g": c["g/m"] * self.m, "k": c["k/m"] * self.m,
                "k1": c["phi*k1/m"] * self.m / self.phi_l, "k2": c["k2"],
                "k3": c["k3/phi"] * self.phi_l, "L": c["L"], "R": c["R"]}


@functools.lru_cache(maxsize=8)
def _butter(wn: float) -> np.ndarray:
    return signal.butter(4, wn, output="sos")


def _filtered(x: np.ndarray, Ts: float, cutoff: float | None) -> np.ndarray:
    """Zero-phase 4th-order Butterworth low-pass of x along its first axis."""
    if cutoff is None:
        return x
    return signal.sosfiltfilt(_butter(cutoff * 2 * Ts), x, axis=0)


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


def _voltage(u: np.ndarray, Ts: float, cutoff: float | None, amp_a: float) -> np.ndarray:
    """V at the samples: the amplifier lag (pole amp_a, 0: none) on the commands, then the
    mean of the held values either side (what a central difference integrates over),
    low-passed like every other column."""
    if amp_a > 0.0:  # first-order lag per period, as the bench applies it
        u = signal.lfilter([1.0 - amp_a], [1.0, -amp_a], u)
    v = np.empty_like(u)
    v[1:] = 0.5 * (u[1:] + u[:-1])
    v[0] = u[0]
    return _filtered(v, Ts, cutoff)


def _columns(sig: dict[str, np.ndarray], Ts: float, cutoff: float | None,
             widths: np.ndarray, h_p: float, area: float, hysteresis: bool,
             amp_a: float = 0.0, pi_widths: np.ndarray | None = None
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]:
    """Regression columns of one run (signals u, y, Q, Qdot): mechanical X, b; electrical
    X (L, R, k2, k3/phi, then one stop column per width), b; the PI columns of the partial
    sums c_0..c_n (:func:`piezoctl.analysis.identify_hysteresis.pi_columns`; c_0 replaces k2).
    ``amp_a``: pole of the amplifier lag V_k = a V_k-1 + (1 - a) u_k (0: V = u).
    ``pi_widths``: the PI grid (``widths`` is then every other one of them); None: no PI
    columns."""
    v = _voltage(sig["u"], Ts, cutoff, amp_a)
    y, Q, Qd = (_filtered(sig[c], Ts, cutoff) for c in ("y", "Q", "Qdot"))
    sl = slice(1, -1)
    ydd = (y[2:] - 2 * y[1:-1] + y[:-2]) / Ts**2
    yd = (y[2:] - y[:-2]) / (2 * Ts)
    Qdd = (Qd[2:] - Qd[:-2]) / (2 * Ts)
    cols = [Qdd, Qd[sl], Q[sl], y[sl]]
    pi = None
    if hysteresis:
        D = sig["Q"] / area
        if pi_widths is None:
            S, _ = stops(D, widths)
        else:  # the MRC widths are every other PI width (GRID_FRACTIONS)
            S_pi, _ = stops(D, pi_widths)
            S = S_pi[:, ::2]
            pi = _filtered(pi_columns(D, S_pi, h_p), Ts, cutoff)[sl]
        cols += list(_filtered(h_p * S, Ts, cutoff)[sl].T)
    return (np.column_stack([yd, y[sl], Q[sl]]), -ydd[:], np.column_stack(cols), v[sl], pi)


def _fit_amplifier(runs: Sequence[dict[str, np.ndarray]], Ts: float, cutoff: float | None,
                   widths: np.ndarray, h_p: float, area: float, hysteresis: bool) -> float:
    """Amplifier bandwidth [Hz] minimising the electrical least-squares residual (1-D,
    bounded, in log f over 100 Hz ... 1 MHz); inf when the upper bound wins (V = u)."""
    cols = [_columns(run, Ts, cutoff, widths, h_p, area, hysteresis) for run in runs]
    X = np.vstack([c[2] for c in cols])
    scale = np.linalg.norm(X, axis=0)
    scale[scale == 0] = 1.0
    q, _ = np.linalg.qr(X / scale)

    def resid(logf: float) -> float:
        a = math.exp(-2 * math.pi * math.exp(logf) * Ts)
        b = np.concatenate([_voltage(run["u"], Ts, cutoff, a)[1:-1] for run in runs])
        r = b - q @ (q.T @ b)
        return float(r @ r)

    lo, hi = math.log(100.0), math.log(1e6)
    opt = optimize.minimize_scalar(resid, bounds=(lo, hi), method="bounded",
                                   options={"xatol": 1e-3})
    return math.inf if opt.x > hi - 0.05 else float(math.exp(opt.x))


def _iv(X: np.ndarray, b: np.ndarray, Z: np.ndarray, lb: np.ndarray
        ) -> tuple[np.ndarray, np.ndarray, float]:
    """Instrumental-variable estimate: bounded least squares on ``Z^T X theta = Z^T b``;
    value, standard error (``s^2 (Z^T X)^-1 Z^T Z (X^T Z)^-1``), residual RMS."""
    scale = np.linalg.norm(X, axis=0)
    scale[scale == 0] = 1.0
    Xs = X / scale
    zs = np.linalg.norm(Z, axis=0)
    zs[zs == 0] = 1.0
    Zs = Z / zs
    A, c = Zs.T @ Xs, Zs.T @ b
    res = optimize.lsq_linear(A, c, bounds=(lb * scale, np.full(X.shape[1], np.inf)),
                              method="bvls")
    theta = res.x / scale
    r = b - X @ theta
    s2 = float(r @ r) / max(1, X.shape[0] - X.shape[1])
    Ai = np.linalg.pinv(A)
    cov = s2 * Ai @ (Zs.T @ Zs) @ Ai.T
    return theta, np.sqrt(np.clip(np.diag(cov), 0, None)) / scale, math.sqrt(s2)


def _simulate(res: IdentResult, u: np.ndarray, Ts: float, amp_a: float = 0.0
              ) -> dict[str, np.ndarray] | None:
    """The fitted model (linear part + MRC elements) driven by u on the emulator's C
    plant: y, Q, Qdot before each command, as logged; None if it diverges."""
    from piezoctl_core.plant import PlantParams
    from piezoctl_emulator.cplant import CPlant
    from piezoctl_emulator.hysteresis import MRCModel

    vals = res.plant_values()
    try:
        params = PlantParams(**vals, phi_l=res.phi_l, h_p=res.h_p, w_p=res.area, l_p=1.0)
        hyst = (MRCModel(res.beta, res.e_rc, 0.0, res.h_p, res.area) if res.beta
                else None)
    except ValueError:
        return None
    plant = CPlant(params, hyst, Ts)
    plant.reset()
    x = plant.run(signal.lfilter([1.0 - amp_a], [1.0, -amp_a], u) if amp_a > 0 else u)
    x = np.vstack([np.zeros((1, 4)), x[:-1]])
    if not np.all(np.isfinite(x)) or np.max(np.abs(x[:, 2])) > 1e3 * max(
            np.max(np.abs(u)), 1.0):
        return None
    return {"u": u, "y": res.phi_l * x[:, 0], "Q": x[:, 2], "Qdot": x[:, 3]}


def fit_runs(runs: Sequence[dict[str, np.ndarray]], *, m: float, phi_l: float, h_p: float,
             area: float, cutoff: float | None = 1000.0, hysteresis: bool = True,
             iv: int = 2, amp_bandwidth: float | None = None,
             refine: bool = True) -> IdentResult:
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
    iv : int, optional
        Instrumental-variable iterations after the least squares (0: plain LS).  Each
        simulates the current estimate on the recorded commands (noise-free signals) and
        uses its columns, processed exactly as the measured ones, as instruments: the
        sensor noise in the regressors no longer biases the estimate.
    amp_bandwidth : float or None, optional
        First-order bandwidth [Hz] of the voltage amplifier between the logged command u
        and the patch (``inf``: none).  None (default): fitted, the bandwidth in
        100 Hz ... 1 MHz whose V minimises the electrical equation's residual (the other
        columns do not depend on it); the value is in ``IdentResult.amp_bandwidth``.
    refine : bool, optional
        Refine the MRC slip widths and beta of the grid fit by bounded nonlinear least
        squares (:func:`piezoctl.analysis.identify_hysteresis.refine_mrc`; default).  False: the
        elements stay on the grid.

    Returns
    -------
    IdentResult
    """
    Ts = float(runs[0]["t"][1] - runs[0]["t"][0])
    Dmax = max(float(np.max(np.abs(r["Q"]))) for r in runs) / area
    widths = GRID_FRACTIONS * Dmax
    pi_widths = PI_GRID_FRACTIONS * Dmax
    if amp_bandwidth is None:
        amp_bandwidth = _fit_amplifier(runs, Ts, cutoff, widths, h_p, area, hysteresis)
    amp_a = math.exp(-2 * math.pi * amp_bandwidth * Ts) if math.isfinite(amp_bandwidth) \
        else 0.0
    cols = [_columns(run, Ts, cutoff, widths, h_p, area, hysteresis, amp_a, pi_widths)
            for run in runs]
    mech_X, mech_b, el_X, el_b, pi_X = (list(c) for c in zip(*cols))
    Xm, bm = np.vstack(mech_X), np.concatenate(mech_b)
    th_m, se_m, rms_m = _ls(Xm, bm, np.full(3, -np.inf))
    Xe, be = np.vstack(el_X), np.concatenate(el_b)
    nh = Xe.shape[1] - 4
    sel = np.arange(Xe.shape[1])
    lb = np.concatenate([np.full(4, -np.inf), np.zeros(nh)])
    th_e, se_e, rms_e = _ls(Xe, be, lb)
    combos = {"g/m": (th_m[0], se_m[0]), "k/m": (th_m[1], se_m[1]),
              "phi*k1/m": (th_m[2], se_m[2]), "L": (th_e[0], se_e[0]),
              "R": (th_e[1], se_e[1]), "k2": (th_e[2], se_e[2]),
              "k3/phi": (th_e[3], se_e[3])}
    res = IdentResult(combos, m, phi_l, h_p, area, rms={"mech": rms_m, "elec": rms_e},
                      amp_bandwidth=float(amp_bandwidth), cutoff=cutoff)
    if hysteresis:
        _fit_pi(res, Xe, be, pi_X, pi_widths)
        beta = th_e[4:]
        # an element whose slip voltage h_p e_rc is below 0.1 % of the peak command is noise
        vpeak = max(float(np.max(np.abs(r["u"]))) for r in runs)
        keep = h_p * beta * widths > 1e-3 * vpeak
        if np.count_nonzero(keep) > MAX_ELEMENTS:  # the 8 strongest widths
            keep[np.argsort(h_p * beta * widths * keep)[:-MAX_ELEMENTS]] = False
        widths, Xe = _refine_elements(res, runs, Ts, cutoff, Xe[:, :4], be, widths[keep],
                                      refine, vpeak)
        sel = np.arange(Xe.shape[1])
        lb = np.concatenate([np.full(4, -np.inf), np.zeros(widths.size)])
    for _ in range(iv):
        if not _iv_step(res, runs, Ts, cutoff, widths, hysteresis, (Xm, bm), (Xe, be),
                        sel, lb, amp_a):
            break
    return res


def _fit_pi(res: IdentResult, Xe: np.ndarray, be: np.ndarray, pi_X: list[np.ndarray],
            widths: np.ndarray) -> None:
    """The Prandtl-Ishlinskii comparison fit (same L, R, k3/phi columns; the partial sums
    c_k >= 0 replace k2 and the stop columns): weights, widths, small-signal slope, RMS."""
    Xp = np.column_stack([Xe[:, [0, 1, 3]], np.vstack(pi_X)])
    lb = np.concatenate([np.full(3, -np.inf), np.zeros(Xp.shape[1] - 3)])
    th, _, rms = _ls(Xp, be, lb)
    w0, w = pi_weights(th[3:])
    res.pi_k2 = res.h_p * w0 / res.area  # k2 plus the PI's own small-signal slope [V/C]
    res.pi_weights = [float(x) for x in w]
    res.pi_widths = [float(x) for x in widths]
    res.rms["elec_pi"] = rms


def _refine_elements(res: IdentResult, runs: Sequence[dict[str, np.ndarray]], Ts: float,
                     cutoff: float | None, X_lin: np.ndarray, be: np.ndarray,
                     widths: np.ndarray, refine: bool, vpeak: float
                     ) -> tuple[np.ndarray, np.ndarray]:
    """The MRC elements on the kept grid widths: linear refit, then (``refine``) the
    nonlinear refinement of widths and beta; updates ``res`` (beta, e_rc, L, R, k2, k3/phi
    with standard errors at the final widths, rms) and returns the widths and the
    electrical regression matrix at them."""
    sl = slice(1, -1)
    D_runs = [run["Q"] / res.area for run in runs]

    def process(cols: np.ndarray) -> np.ndarray:
        return _filtered(cols, Ts, cutoff)[sl]

    def matrix(w: np.ndarray) -> np.ndarray:
        parts = [process(res.h_p * stops(D, w)[0]) for D in D_runs]
        return np.column_stack([X_lin, np.vstack(parts)])

    def solve(w: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        X = matrix(w)
        th, se, rms = _ls(X, be, np.concatenate([np.full(4, -np.inf), np.zeros(w.size)]))
        return X, th, se, rms

    X, th, se, rms = solve(widths)
    if refine and widths.size:
        ref = refine_mrc(X_lin, be, D_runs, process, res.h_p, th[:4], th[4:], widths)
        res.rms["elec_grid"] = rms
        res.refine_nfev = ref.nfev
        keep = res.h_p * ref.beta * ref.widths > 1e-3 * vpeak
        widths = ref.widths[keep]
        X, th, se, rms = solve(widths)
    res.combos.update({"L": (th[0], se[0]), "R": (th[1], se[1]), "k2": (th[2], se[2]),
                       "k3/phi": (th[3], se[3])})
    res.rms["elec"] = rms
    beta = th[4:]
    keep = res.h_p * beta * widths > 1e-3 * vpeak
    res.beta = [float(b) for b in beta[keep]]
    res.e_rc = [float(b * w) for b, w in zip(beta[keep], widths[keep])]
    return widths, X


def _iv_step(res: IdentResult, runs: Sequence[dict[str, np.ndarray]], Ts: float,
             cutoff: float | None, widths: np.ndarray, hysteresis: bool,
             mech: tuple[np.ndarray, np.ndarray], elec: tuple[np.ndarray, np.ndarray],
             sel: np.ndarray, lb: np.ndarray, amp_a: float) -> bool:
    """One instrumental-variable update of ``res`` in place; False if the current
    estimate cannot be simulated (then ``res`` keeps the previous values)."""
    sims = [_simulate(res, run["u"], Ts, amp_a) for run in runs]
    if any(sm is None for sm in sims):
        return False
    zc = [_columns(sm, Ts, cutoff, widths, res.h_p, res.area, hysteresis, amp_a)
          for sm in sims]
    Zm = np.vstack([c[0] for c in zc])
    Ze = np.vstack([c[2] for c in zc])[:, sel]
    th_m, se_m, rms_m = _iv(*mech, Zm, np.full(3, -np.inf))
    th_e, se_e, rms_e = _iv(elec[0][:, sel], elec[1], Ze, lb[:sel.size])
    res.combos.update({"g/m": (th_m[0], se_m[0]), "k/m": (th_m[1], se_m[1]),
                       "phi*k1/m": (th_m[2], se_m[2]), "L": (th_e[0], se_e[0]),
                       "R": (th_e[1], se_e[1]), "k2": (th_e[2], se_e[2]),
                       "k3/phi": (th_e[3], se_e[3])})
    res.rms.update({"mech": rms_m, "elec": rms_e})
    if hysteresis:
        beta = np.zeros(widths.size)
        beta[sel[4:] - 4] = th_e[4:]
        vpeak = max(float(np.max(np.abs(r["u"]))) for r in runs)
        keep = res.h_p * beta * widths > 1e-3 * vpeak
        res.beta = [float(b) for b in beta[keep]]
        res.e_rc = [float(b * w) for b, w in zip(beta[keep], widths[keep])]
    return True
