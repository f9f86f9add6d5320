"""Sine tracking of a feedforward ICSMC (``icsmc_ff``) at the corners of the box, linearized.

``python -m piezoctl.analysis.design.ff_corners CONTROLLER --plant P --observer O``: for
every corner of ``piezoctl robust``'s ±REL box (mode 1's m, g, k, k1, L, R, k2, k3; the
higher modes of a beam as the plant's, as ``benchmarks/tracking_corners.py`` runs them) the
steady-state peak tracking error of a sine at each ``--frequency``, from the linearized
closed loop through the bench's amplifier, the charge gain error and the C observer
(:func:`piezoctl.analysis.chain_linear.chain_matrix`, the chain check's loop) with the
reference entering as the C law takes it: ``u_ff`` and ``x_d`` of the nominal inverse
(:func:`reference_row`, the law's own derivative by central differences) and ``r`` in the
integral. Seconds for 256 corners instead of the ~10 minutes of the nonlinear runs; the
two agree within a few % of the error (docs/design.md, "Why the corners miss").

At the worst corner it splits the error (:func:`split`):

* the input sensitivity ``|Sv|`` = |tip / d| closed / open loop for a voltage ``d`` at the
  plant's input, and the open-loop error of the nominal feedforward voltage on the corner
  plant: their product is what a loop that sees the feedforward's error as a voltage
  leaves;
* the error with ``x_d`` of the corner's own model (``u_lin`` nominal), with ``u_lin`` of
  the corner's (``x_d`` nominal), and with both (the exact inverse): the ICSMC acts on
  ``x - x_d``, so a ``x_d`` whose charge ``Q_d`` is not what the plant needs for the tip is
  a state error its equivalent control turns into volts.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

__all__ = ["CornerTracking", "FfLoop", "reference_row", "split"]


def reference_row(law: Any) -> np.ndarray:
    """d u / d [r, r', r'', r''', r''''] of the feedforward law's first step at the origin
    (the integral at 0), by central differences: the reference's path into ``u``.

    Parameters
    ----------
    law : IcsmcFf
        A fresh C law (no filter stage); it is reset between evaluations.
    """
    h = (1e-9, 1e-7, 1e-5, 1e-3, 1e-1)
    row = np.zeros(5)
    for i, hi in enumerate(h):
        u = []
        for sgn in (1.0, -1.0):
            law.reset()
            v = [0.0] * 5
            v[i] = sgn * hi
            u.append(float(law.step_ff([0.0] * 4, v[0], v[1:]).u_unsat))
        row[i] = (u[0] - u[1]) / (2 * hi)
    law.reset()
    return row


def inverse_rows(model: Any) -> tuple[np.ndarray, np.ndarray]:
    """``x_d`` (4 x 5) and ``u_lin`` (5) per ``[r, r', r'', r''', r'''']`` of the nominal
    inverse (8) of ``model``, as ``pz_icsmc_ff`` computes them (``controller_c/include/pz/
    pz_icsmc.h``).

    Parameters
    ----------
    model : PlantParams
        The one-mode model of the inverse.
    """
    m, g, k, k1, phi = model.m, model.g, model.k, model.k1, model.phi_l
    fx = np.zeros((4, 5))
    fx[0, 0] = fx[1, 1] = 1.0 / phi
    fx[2] = -np.array([k, g, m, 0.0, 0.0]) / (k1 * phi)
    fx[3] = np.roll(fx[2], 1)
    fu = model.L * np.roll(fx[2], 2) + model.R * fx[3] + model.k2 * fx[2] + model.k3 * fx[0]
    return fx, fu


@dataclass(frozen=True)
class CornerTracking:
    """One corner at one frequency: the peak error (fraction of the amplitude), the loop's
    input sensitivity ``|Sv|``, the open-loop tip per volt, the chain's spectral radius and
    the tip per reference (complex: the loop from the law's reference to the true tip)."""

    factors: Mapping[str, float]
    f_hz: float
    error: float
    sv: float
    plant_m_per_v: float
    rho: float
    tip: complex = 0j

    @property
    def label(self) -> str:
        """``m+ k- ...`` (nominal for no factor off 1)."""
        s = " ".join(f"{k}{'+' if v > 1 else '-'}" for k, v in self.factors.items() if v != 1)
        return s or "nominal"


class FfLoop:
    """The linearized loop of a feedforward law on a plant, bench and observer.

    Parameters
    ----------
    controller : str
        An ``icsmc_ff`` preset or file.
    plant : str
        The plant preset or file (the nominal of the box).
    observer : str
        The observer preset or file.
    bench : str, optional
        ``--bench``.
    rate_hz : float, optional
        The control rate.
    """

    def __init__(self, controller: str, plant: str, observer: str, bench: str = "realistic",
                 rate_hz: float = 1e4) -> None:
        from piezoctl_emulator.options import device_config
        from piezoctl_emulator.presets import load_plant

        from piezoctl.analysis.chain_linear import observer_jacobian
        from piezoctl.analysis.robust import controller_jacobian
        from piezoctl.laws.controller import load_controller
        from piezoctl.observer import load_observer

        self.Ts = Ts = 1.0 / rate_hz
        self.nominal, hyst = load_plant(plant)
        self.slope = hyst.slope_at_origin() if hyst is not None else 0.0
        self.dev = device_config(bench, None)

        def law() -> Any:
            c = load_controller(controller, Ts)
            c.set_u_filter(None)
            return c

        first = law()
        if not hasattr(first, "step_ff"):
            raise ValueError(f"{controller}: not a feedforward law (kind icsmc_ff)")
        self.model = first.params.model
        self.Jx, self.Jz = controller_jacobian(law)
        self.Jr = reference_row(first)

        def obs() -> Any:
            o = load_observer(observer, Ts)
            o.reset()
            return o

        self.obs_jac = observer_jacobian(obs, [0.0] * 4, [0.0] * 3, 0.0)
        bw = float(self.dev.amp_bandwidth_hz)
        self.amp_a = 0.0 if math.isinf(bw) else math.exp(-2.0 * math.pi * bw * Ts)

    def corner_params(self, factors: Mapping[str, float]) -> Any:
        """The plant at a corner: mode 1's parameters scaled (the higher modes as the
        plant's, as ``benchmarks/tracking_corners.py``).

        Parameters
        ----------
        factors : mapping of str to float
            The corner: factor per parameter.
        """
        return replace(self.nominal, **{p: getattr(self.nominal, p) * f
                                        for p, f in factors.items()})

    def row_for(self, x_model: Any, u_model: Any) -> np.ndarray:
        """The reference row of the law with ``x_d`` of ``x_model`` and ``u_lin`` of
        ``u_model`` (both the law's own model: :attr:`Jr` up to the MRC's small-signal
        slope, which :func:`reference_row` has and this takes at the plant's slope).

        Parameters
        ----------
        x_model, u_model : PlantParams
            The one-mode models of ``x_d`` and of ``u_lin``.
        """
        fx, _ = inverse_rows(x_model)
        _, fu = inverse_rows(u_model)
        return fu + self.slope * fx[2] - self.Jx @ fx + np.r_[self.Jz * self.Ts, 0, 0, 0, 0]

    def _loop(self, factors: Mapping[str, float]) -> tuple[Any, ...]:
        """``(F, Bd, Ad, tip row, n)`` of the chain at a corner."""
        from piezoctl_core.plant_model import modal_linear_model
        from scipy.linalg import expm

        from piezoctl.analysis.chain_linear import chain_matrix

        p = self.corner_params(factors)
        A, B, _, Cb = modal_linear_model(p, self.slope)
        n = A.shape[0]
        cge = float(self.dev.charge_gain_error)
        Cm = np.vstack([Cb[0], Cb[1] * (1.0 + cge), np.eye(n)[-1]])
        F = chain_matrix(A, B, self.Ts, p.phi_l, Cm, self.Jx, self.Jz, self.obs_jac,
                         self.amp_a, float(self.dev.amp_gain), 0, None)
        M = np.zeros((n + 1, n + 1))
        M[:n, :n], M[:n, n:] = A, B
        E = expm(M * self.Ts)
        return F, E[:n, n], E[:n, :n], Cb[0], n

    def tips(self, factors: Mapping[str, float], freqs: Sequence[float],
             row: np.ndarray | None = None) -> np.ndarray:
        """The tip per reference (complex) at each frequency, one corner's loop.

        Parameters
        ----------
        factors : mapping of str to float
            The corner (``{}``: nominal).
        freqs : sequence of float
            Frequencies [Hz] (0: DC).
        row : ndarray, optional
            The reference row (default the law's, :attr:`Jr`).
        """
        F, Bd, _, ctip, n = self._loop(factors)
        return np.array([self._tip(F, Bd, ctip, n, f, row) for f in freqs])

    def _tip(self, F: np.ndarray, Bd: np.ndarray, ctip: np.ndarray, n: int, f_hz: float,
             row: np.ndarray | None) -> complex:
        a, g = self.amp_a, float(self.dev.amp_gain)
        w = 2.0 * math.pi * f_hz
        ur = (self.Jr if row is None else row) @ np.array([(1j * w) ** i for i in range(5)])
        N = F.shape[0]
        # chain_matrix's state [x, z, xm (4), v]: u_k = ... + ur, z_k = ... + Ts r_k
        gcol = np.zeros(N, complex)
        gcol[:n] = Bd * (1 - a) * g * ur
        gcol[n] = self.Ts
        gcol[n + 1:n + 5] = self.obs_jac[4] * ur
        gcol[n + 5] = (1 - a) * g * ur
        zI = np.exp(1j * w * self.Ts) * np.eye(N)
        return complex(ctip @ np.linalg.solve(zI - F, gcol)[:n])

    def track(self, factors: Mapping[str, float], f_hz: float,
              row: np.ndarray | None = None) -> CornerTracking:
        """The steady-state sine response at a corner.

        Parameters
        ----------
        factors : mapping
            The corner (``{}``: nominal).
        f_hz : float
            The sine's frequency.
        row : ndarray, optional
            The reference row (default the law's, :attr:`Jr`).
        """
        F, Bd, Ad, ctip, n = self._loop(factors)
        rho = float(np.max(np.abs(np.linalg.eigvals(F))))
        tip = self._tip(F, Bd, ctip, n, f_hz, row)
        N = F.shape[0]
        zI = np.exp(2j * math.pi * f_hz * self.Ts) * np.eye(N)
        gd = np.zeros(N, complex)
        gd[:n] = Bd
        closed = ctip @ np.linalg.solve(zI - F, gd)[:n]
        open_ = ctip @ np.linalg.solve(zI[:n, :n] - Ad, Bd)
        return CornerTracking(dict(factors), f_hz, float(abs(1.0 - tip)),
                              float(abs(closed / open_)), float(abs(open_)), rho, complex(tip))

    def corners(self, rel: float, f_hz: float) -> list[CornerTracking]:
        """:meth:`track` at every corner of ``piezoctl robust``'s box.

        Parameters
        ----------
        rel : float
            Half-width of the box.
        f_hz : float
            The sine's frequency.
        """
        from piezoctl.analysis.robust import box_corners

        return [self.track(c, f_hz) for c in box_corners(rel)]


def split(loop: FfLoop, factors: Mapping[str, float], f_hz: float) -> dict[str, float]:
    """The error at a corner with the feedforward's parts from the nominal or the corner's
    own model (its design model on a beam with higher modes), and the feedforward's own
    open-loop error.

    Parameters
    ----------
    loop : FfLoop
        The law's loop.
    factors : mapping of str to float
        The corner.
    f_hz : float
        The sine's frequency.

    Returns
    -------
    dict
        ``law`` (as the law runs), ``law_rows`` (the same from :func:`inverse_rows`),
        ``exact`` (x_d and u_lin of the corner's model), ``xd_corner`` (x_d of the
        corner's, u_lin nominal), ``ulin_corner`` (u_lin of the corner's, x_d nominal),
        ``ff_open_loop`` (|r - P u_ff| / |r| of the nominal ``u_ff = u_lin + fhat(Q_d)``
        on the corner plant), ``sv`` and their product ``voltage_path``.
    """
    from piezoctl_core.plant_model import residual_design_params

    nom = loop.model
    own = residual_design_params(loop.corner_params(factors))
    law = loop.track(factors, f_hz)
    fx, fu = inverse_rows(nom)
    w = 2.0 * math.pi * f_hz
    v = np.array([(1j * w) ** i for i in range(5)])
    ff_ol = float(abs(1.0 - _open_tip(loop, factors, f_hz) * ((fu + loop.slope * fx[2]) @ v)))
    out = {
        "law": law.error,
        "law_rows": loop.track(factors, f_hz, loop.row_for(nom, nom)).error,
        "exact": loop.track(factors, f_hz, loop.row_for(own, own)).error,
        "xd_corner": loop.track(factors, f_hz, loop.row_for(own, nom)).error,
        "ulin_corner": loop.track(factors, f_hz, loop.row_for(nom, own)).error,
        "ff_open_loop": ff_ol, "sv": law.sv,
    }
    out["voltage_path"] = out["ff_open_loop"] * out["sv"]
    return out


def _open_tip(loop: FfLoop, factors: Mapping[str, float], f_hz: float) -> complex:
    """The corner plant's tip per volt (complex) at ``f_hz``, sampled with a ZOH and the
    bench's amplifier."""
    from piezoctl_core.plant_model import modal_linear_model
    from scipy.linalg import expm

    p = loop.corner_params(factors)
    A, B, _, Cb = modal_linear_model(p, loop.slope)
    n = A.shape[0]
    M = np.zeros((n + 1, n + 1))
    M[:n, :n], M[:n, n:] = A, B
    E = expm(M * loop.Ts)
    z = np.exp(2j * math.pi * f_hz * loop.Ts)
    a, g = loop.amp_a, float(loop.dev.amp_gain)
    amp = (1 - a) * g / (1 - a / z)
    return complex(Cb[0] @ np.linalg.solve(z * np.eye(n) - E[:n, :n], E[:n, n])) * amp


def main(argv: Sequence[str] | None = None) -> int:
    """Print the nominal, worst and median corner and the worst corner's split."""
    ap = argparse.ArgumentParser(prog="python -m piezoctl.analysis.design.ff_corners",
                                 description=__doc__.splitlines()[0])
    ap.add_argument("controller")
    ap.add_argument("--plant", required=True)
    ap.add_argument("--observer", required=True)
    ap.add_argument("--bench", default="realistic")
    ap.add_argument("--rel", type=float, default=0.1)
    ap.add_argument("--frequency", type=float, action="append", default=None,
                    help="Hz (repeatable; default 1 and 10)")
    a = ap.parse_args(argv)
    try:
        loop = FfLoop(a.controller, a.plant, a.observer, a.bench)
    except (ValueError, OSError) as e:
        print(f"ff_corners: {' '.join(str(e).split())}", file=sys.stderr)
        return 2
    for f in a.frequency or [1.0, 10.0]:
        nom = loop.track({}, f)
        rows = loop.corners(a.rel, f)
        errs = np.array([r.error for r in rows])
        w = rows[int(np.argmax(errs))]
        s = split(loop, w.factors, f)
        print(f"{f:g} Hz: nominal {100 * nom.error:.3f} % (|Sv| {nom.sv:.3f}), {len(rows)} "
              f"corners: worst {100 * w.error:.2f} % ({w.label}, |Sv| {w.sv:.3f}), median "
              f"{100 * float(np.median(errs)):.2f} %, max spectral radius "
              f"{max(r.rho for r in rows):.6f}")
        print(f"  worst corner: feedforward open loop {100 * s['ff_open_loop']:.1f} % x |Sv| = "
              f"{100 * s['voltage_path']:.2f} %; x_d of the corner's model "
              f"{100 * s['xd_corner']:.2f} %, u_lin of the corner's {100 * s['ulin_corner']:.2f}"
              f" %, both (the exact inverse) {100 * s['exact']:.3f} %")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
