"""An independent Python implementation of the ICSMC law, eqs. (11)-(13), (22)-(24),
written from the paper (with the decisions in docs/decisions/) and not from the C code.
It is the oracle for tests/controller/test_icsmc_vs_reference.py.

Plain float64 arithmetic with numpy vectors; fhat is supplied by the caller (the tests
use the emulator's own MRC model, itself independent of the C estimator).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

U_ABS_MAX = 80.0


@dataclass
class ReferenceICSMC:
    Ts: float
    phi_l: float
    C: np.ndarray          # c1..c4
    c5: float
    CB_bar: float          # C^T Bbar
    alpha_bar: np.ndarray
    alpha_sup: np.ndarray
    delta: np.ndarray
    beta_bar: float
    beta_sup: float
    gamma_bar: float
    gamma_sup: float
    gamma_inf: float
    delta_d: float
    lam: float
    u_limit: float = 80.0
    antiwindup: bool = True
    z: float = 0.0

    @classmethod
    def from_params(cls, p) -> ReferenceICSMC:
        """From a piezoctl.laws.controller.IcsmcParams (only its numbers are used)."""
        return cls(
            Ts=p.Ts, phi_l=p.phi_l, C=np.array(p.c[:4]), c5=p.c[4], CB_bar=p.cb_bar,
            alpha_bar=np.array(p.alpha_bar), alpha_sup=np.array(p.alpha_sup),
            delta=np.array(p.delta), beta_bar=p.beta_bar, beta_sup=p.beta_sup,
            gamma_bar=p.gamma_bar, gamma_sup=p.gamma_sup, gamma_inf=p.gamma_inf,
            delta_d=p.delta_d, lam=p.lam, u_limit=p.u_limit, antiwindup=p.antiwindup,
        )

    def law(self, x: np.ndarray, r: float, z: float, fhat: float) -> tuple[float, float]:
        s = float(self.C @ x) + self.c5 * z                                   # (12)
        scb = s * self.CB_bar
        K = self.alpha_bar + (self.alpha_sup - self.alpha_bar + self.delta) * scb * x / self.lam  # (22)
        c5r = self.c5 * r
        if c5r > 0:                                                           # (24)
            g_tilde = self.gamma_sup
        elif c5r < 0:
            g_tilde = self.gamma_inf
        else:
            g_tilde = self.gamma_bar
        u_d = (self.beta_bar + self.gamma_bar * c5r
               + ((self.beta_sup - self.beta_bar) + (g_tilde - self.gamma_bar) * c5r
                  + self.delta_d) * scb / self.lam)                           # (23)
        u = -float(K @ x) + fhat - u_d                                        # (13)
        return u, s

    def step(self, x, r: float, fhat: float) -> dict[str, float]:
        x = np.asarray(x, dtype=float)
        z_new = self.z + self.Ts * (r - self.phi_l * x[0])                    # (11)
        u, s = self.law(x, r, z_new, fhat)
        lim = min(self.u_limit, U_ABS_MAX)
        held = False
        if self.antiwindup and abs(u) > lim:
            u_old, s_old = self.law(x, r, self.z, fhat)
            if abs(u_old) <= abs(u):
                z_new, u, s, held = self.z, u_old, s_old, True
        self.z = z_new
        return {"u_unsat": u, "u": max(-lim, min(lim, u)), "s": s, "z": z_new, "held": held,
                "scale": self.scale(x, r, s)}

    def scale(self, x: np.ndarray, r: float, s: float) -> float:
        """Sum of |terms| of u: the magnitude rounding errors are relative to."""
        scb = abs(s * self.CB_bar) / self.lam
        k = np.abs(self.alpha_sup - self.alpha_bar + self.delta)
        return float(np.sum(np.abs(self.alpha_bar * x)) + np.sum(k * scb * x * x)
                     + abs(self.beta_bar) + abs(self.gamma_bar * self.c5 * r)
                     + (abs(self.beta_sup - self.beta_bar) + self.delta_d
                        + abs(self.gamma_sup - self.gamma_inf) * abs(self.c5 * r)) * scb) + 1e-300


def isfinite_all(*v: float) -> bool:
    return all(math.isfinite(a) for a in v)
