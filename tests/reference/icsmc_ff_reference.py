"""An independent Python implementation of the ICSMC with reference feedforward, written
from eq. (8) of the paper and the law stated in controller_c/include/pz/pz_icsmc.h (not
from the C code): the oracle for tests/controller/test_icsmc_ff.py.

The inverse is computed the direct way: q_d and its derivatives from r / phi_l, Q_d and its
derivatives from (8a) with F_m = 0, the voltage from (8b) without f; then the ICSMC of
tests/reference/icsmc_reference.py evaluated on the error e = x - x_d, with u_lin in place
of the reference term -gbar c5 r of (23). Plain float64.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tests.reference.icsmc_reference import U_ABS_MAX, ReferenceICSMC


def model_inverse(model, phi_l: float, r: float, rd) -> tuple[np.ndarray, float]:
    """x_d = [q_d, q_d', Q_d, Q_d'] and u_lin of the nominal model along r, r', .., r''''."""
    q = [v / phi_l for v in (r, *rd)]                      # q_d .. q_d''''
    Q = [-(model.m * q[j + 2] + model.g * q[j + 1] + model.k * q[j]) / model.k1
         for j in range(3)]                                 # (8a): Q_d, Q_d', Q_d''
    u = model.L * Q[2] + model.R * Q[1] + model.k2 * Q[0] + model.k3 * q[0]  # (8b)
    return np.array([q[0], q[1], Q[0], Q[1]]), u


@dataclass
class ReferenceICSMCFF:
    fb: ReferenceICSMC
    model: object

    @classmethod
    def from_params(cls, p) -> ReferenceICSMCFF:
        """From a piezoctl.laws.icsmc_ff.IcsmcFfParams (only its numbers are used)."""
        return cls(ReferenceICSMC.from_params(p), p.model)

    def law(self, x, r, rd, z, fhat) -> tuple[float, float, float]:
        fb = self.fb
        xd, u_lin = model_inverse(self.model, fb.phi_l, r, rd)
        e = np.asarray(x, dtype=float) - xd
        u_fb, s = fb.law(e, r, z, fhat)
        # fb.law contains -gbar c5 r (the feedback-only reference term): replace it by u_lin
        return u_fb + fb.gamma_bar * fb.c5 * r + u_lin, s, u_lin

    def step(self, x, r: float, rd, fhat: float) -> dict[str, float]:
        fb = self.fb
        x = np.asarray(x, dtype=float)
        z_new = fb.z + fb.Ts * (r - fb.phi_l * x[0])                      # (11)
        u, s, u_lin = self.law(x, r, rd, z_new, fhat)
        lim = min(fb.u_limit, U_ABS_MAX)
        held = False
        if fb.antiwindup and abs(u) > lim:
            u_old, s_old, _ = self.law(x, r, rd, fb.z, fhat)
            if abs(u_old) <= abs(u):
                z_new, u, s, held = fb.z, u_old, s_old, True
        fb.z = z_new
        xd, _ = model_inverse(self.model, fb.phi_l, r, rd)
        return {"u_unsat": u, "u": max(-lim, min(lim, u)), "s": s, "z": z_new, "held": held,
                "u_lin": u_lin, "xd": xd,
                "scale": self.scale(x, xd, r, rd, z_new, s, fhat)}

    def scale(self, x, xd, r, rd, z, s, fhat) -> float:
        """The law evaluated on magnitudes: the sum of |terms| rounding errors are relative
        to (x_d and e both enter, so |x| + |x_d| stands for |e|)."""
        fb, m = self.fb, self.model
        ax = np.abs(x) + np.abs(xd)
        v = np.abs(np.array([r, *rd])) / abs(fb.phi_l)
        a = 1.0 / abs(m.k1)
        u_lin = ((m.L + m.R + m.k2) * a * (m.m * (v[2] + v[3] + v[4]) + m.g * (v[1] + v[2] + v[3])
                                           + m.k * (v[0] + v[1] + v[2])) + abs(m.k3) * v[0])
        g = abs(fb.CB_bar) / fb.lam
        kg = np.abs(fb.alpha_sup - fb.alpha_bar + fb.delta) * g
        w = (float(np.sum(kg * ax * ax)) + (abs(fb.beta_sup - fb.beta_bar) + fb.delta_d) * g
             + abs(fb.gamma_sup - fb.gamma_inf) * abs(fb.c5 * r) * g)
        s_mag = float(np.sum(np.abs(fb.C) * ax)) + abs(fb.c5 * z)
        return (u_lin + abs(fhat) + float(np.sum(np.abs(fb.alpha_bar) * ax)) + abs(fb.beta_bar)
                + w * s_mag + 1e-300)
