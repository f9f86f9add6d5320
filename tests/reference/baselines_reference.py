"""Independent Python implementations of the baseline laws, written from the paper
(Appendices B and C, Section 4.1) and docs/decisions/005-baselines.md, not from the C code.
They are the oracles for tests/controller/test_baselines.py.

* CSMC, eqs. (B.1)-(B.19) with (B.17) corrected (gbar r_d, + tbar rdot_d) and the
  rate-limited reference of decision 005.
* IVSC, eqs. (12), (C.1)-(C.5): the equivalent control is formed here from the nominal
  plant matrices A, B of eq. (10) (not from the host's precomputed alpha_eq).
* LQR with integral action, u = -K [x; z].
Plain float64 numpy; fhat is supplied by the caller.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

U_ABS_MAX = 80.0


def _clip(u: float, lim: float) -> float:
    return max(-lim, min(lim, u))


# ------------------------------------------------------------------------- CSMC


@dataclass
class ReferenceCSMC:
    Ts: float
    phi_l: float
    C: np.ndarray          # c1..c4
    CB_bar: float
    alpha_bar: np.ndarray
    alpha_sup: np.ndarray
    delta: np.ndarray
    beta_bar: float
    beta_sup: float
    gamma_bar: float
    gamma_sup: float
    gamma_inf: float
    tau_bar: float
    tau_sup: float
    tau_inf: float
    delta_d: float
    lam: float
    rate_max: float
    u_limit: float = 80.0
    r_d: float | None = None   # None: not started (taken from the tip on the next step)

    @classmethod
    def from_params(cls, p) -> ReferenceCSMC:
        return cls(
            Ts=p.Ts, phi_l=p.phi_l, C=np.array(p.c), CB_bar=p.cb_bar,
            alpha_bar=np.array(p.alpha_bar), alpha_sup=np.array(p.alpha_sup),
            delta=np.array(p.delta), beta_bar=p.beta_bar, beta_sup=p.beta_sup,
            gamma_bar=p.gamma_bar, gamma_sup=p.gamma_sup, gamma_inf=p.gamma_inf,
            tau_bar=p.tau_bar, tau_sup=p.tau_sup, tau_inf=p.tau_inf, delta_d=p.delta_d,
            lam=p.lam, rate_max=p.r_rate_max, u_limit=p.u_limit,
        )

    def reference(self, x1: float, r: float) -> tuple[float, float]:
        """The rate-limited r_d and its rate rdot_d (decision 005)."""
        if self.rate_max == 0:
            return r, 0.0
        prev = self.phi_l * x1 if self.r_d is None else self.r_d
        step = self.rate_max * self.Ts
        r_d = prev + max(-step, min(step, r - prev))
        return r_d, (r_d - prev) / self.Ts

    def step(self, x, r: float, fhat: float) -> dict[str, float]:
        x = np.asarray(x, dtype=float)
        r_d, rdot = self.reference(x[0], r)
        zbar = np.array([self.phi_l * x[0], x[1], x[2], x[3]])            # (B.1)
        s = float(self.C @ zbar) - self.C[0] * r_d                         # (B.4)
        zt = zbar - np.array([r_d, 0.0, 0.0, 0.0])                         # (B.6)
        scb = s * self.CB_bar
        K = self.alpha_bar + (self.alpha_sup - self.alpha_bar + self.delta) * scb * zt / self.lam  # (B.16)
        g_t = self.gamma_sup if r_d > 0 else (self.gamma_inf if r_d < 0 else self.gamma_bar)  # (B.18)
        t_t = self.tau_sup if rdot > 0 else (self.tau_inf if rdot < 0 else self.tau_bar)      # (B.19)
        u_d = (self.beta_bar + self.gamma_bar * r_d + self.tau_bar * rdot
               + ((self.beta_sup - self.beta_bar) + (g_t - self.gamma_bar) * r_d
                  + (t_t - self.tau_bar) * rdot + self.delta_d) * scb / self.lam)  # (B.17) corr.
        u = -float(K @ zt) + fhat - u_d                                    # (B.5)
        self.r_d = r_d
        lim = min(self.u_limit, U_ABS_MAX)
        k = np.abs(self.alpha_sup - self.alpha_bar + self.delta)
        sg = abs(scb) / self.lam
        scale = (float(np.sum(np.abs(self.alpha_bar * zt)) + np.sum(k * sg * zt * zt))
                 + abs(fhat) + abs(self.beta_bar) + abs(self.gamma_bar * r_d)
                 + abs(self.tau_bar * rdot)
                 + (abs(self.beta_sup - self.beta_bar) + self.delta_d
                    + abs(g_t - self.gamma_bar) * abs(r_d) + abs(t_t - self.tau_bar) * abs(rdot)) * sg
                 # rounding of r_d itself (~eps (|phi x1| + |r|)) enters u through the
                 # largest gains alpha_1, gamma and tau / Ts: 1e-7 * 1e-9 (the test's
                 # relative tolerance) = 1e-16 ~ eps
                 + (abs(self.alpha_bar[0]) + abs(self.gamma_bar) + abs(self.tau_bar) / self.Ts)
                 * (abs(self.phi_l * x[0]) + abs(r)) * 1e-7 + 1e-300)
        return {"u_unsat": u, "u": _clip(u, lim), "s": s, "r_d": r_d, "rdot_d": rdot,
                "scale": scale}


# ------------------------------------------------------------------------- IVSC


def plant_matrices(plant) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A, B, D of eq. (10) for a piezoctl_core.plant.PlantParams."""
    p = plant
    A = np.array([
        [0.0, 1.0, 0.0, 0.0],
        [-p.k / p.m, -p.g / p.m, -p.k1 / p.m, 0.0],
        [0.0, 0.0, 0.0, 1.0],
        [-p.k3 / p.L, 0.0, -p.k2 / p.L, -p.R / p.L],
    ])
    B = np.array([0.0, 0.0, 0.0, 1.0 / p.L])
    D = np.array([0.0, 1.0 / p.m, 0.0, 0.0])
    return A, B, D


@dataclass
class ReferenceIVSC:
    Ts: float
    phi_l: float
    C: np.ndarray           # c1..c4
    c5: float
    A_bar: np.ndarray       # nominal A of eq. (10b)
    B_bar: np.ndarray       # nominal B of eq. (10c)
    eta: float
    xi0: float
    xi1: float
    u_limit: float = 80.0
    antiwindup: bool = True
    z: float = 0.0

    @classmethod
    def from_params(cls, p, plant) -> ReferenceIVSC:
        A, B, _ = plant_matrices(plant)
        return cls(Ts=p.Ts, phi_l=p.phi_l, C=np.array(p.c[:4]), c5=p.c[4], A_bar=A, B_bar=B,
                   eta=p.eta, xi0=p.xi0, xi1=p.xi1, u_limit=p.u_limit,
                   antiwindup=p.antiwindup)

    def law(self, x: np.ndarray, r: float, z: float, fhat: float) -> tuple[float, float, float]:
        s = float(self.C @ x) + self.c5 * z                                    # (12)
        A_phi = np.array([self.c5 * self.phi_l, 0.0, 0.0, 0.0])                # (16d)
        cb = float(self.C @ self.B_bar)
        row = self.C @ self.A_bar - A_phi
        u_eq = -(float(row @ x) + self.c5 * r) / cb + fhat                     # (C.3), C.1 corr.
        M = s / (abs(s) + self.xi0 + self.xi1 * abs(self.phi_l * x[0] - r))    # (C.5)
        u_s = -self.eta * M                                                    # (C.4)
        scale = (float(np.sum(np.abs(row * x))) / abs(cb) + abs(self.c5 * r / cb) + abs(fhat)
                 + self.eta * (float(np.sum(np.abs(self.C * x))) + abs(self.c5 * z))
                 / self.xi0 + 1e-300)
        return u_eq + u_s, s, scale                                            # (C.2)

    def step(self, x, r: float, fhat: float) -> dict[str, float]:
        x = np.asarray(x, dtype=float)
        z_new = self.z + self.Ts * (r - self.phi_l * x[0])                      # (11)
        u, s, scale = self.law(x, r, z_new, fhat)
        lim = min(self.u_limit, U_ABS_MAX)
        held = False
        if self.antiwindup and abs(u) > lim:
            u_old, s_old, _ = self.law(x, r, self.z, fhat)
            if abs(u_old) <= abs(u):
                z_new, u, s, held = self.z, u_old, s_old, True
        self.z = z_new
        return {"u_unsat": u, "u": _clip(u, lim), "s": s, "z": z_new, "held": held,
                "scale": scale}


def ivsc_switching_gain_bound(plant, c, rel: float, x, r: float, F_m: float,
                              delta_f_max: float = 0.0) -> float:
    """Eq. (C.6): eta >= sum sup|a_i| |x_i| + sup|Delta f| + sup|Delta D| |F_m|
    + sup|Delta B| |r|, with a, Delta B, Delta D of (C.7)-(C.9), evaluated by brute force
    over the 2^8 corners of the +-rel box (plant parameters m, g, k, k1, k2, k3, L, R)."""
    import itertools

    C = np.asarray(c[:4], dtype=float)
    c5 = float(c[4])
    A0, B0, _ = plant_matrices(plant)
    A_phi = np.array([c5 * plant.phi_l, 0, 0, 0])
    nominal = (C @ A0 - A_phi) / float(C @ B0)
    names = ("m", "g", "k", "k1", "k2", "k3", "L", "R")
    a_sup = np.zeros(4)
    dB = dD = 0.0
    for signs in itertools.product((-1.0, 1.0), repeat=8):
        vals = {n: getattr(plant, n) * (1 + s_ * rel) for n, s_ in zip(names, signs)}
        pert = type("P", (), {**vals, "phi_l": plant.phi_l})
        A, B, D = plant_matrices(pert)
        cb = float(C @ B)
        a = nominal - (C @ A - A_phi) / cb                                      # (C.7)
        a_sup = np.maximum(a_sup, np.abs(a))
        dB = max(dB, abs((1 / float(C @ B0) - 1 / cb) * c5))                    # (C.8)
        dD = max(dD, abs(float(C @ D) / cb))                                    # (C.9)
    x = np.abs(np.asarray(x, dtype=float))
    return float(a_sup @ x + delta_f_max + dD * abs(F_m) + dB * abs(r))


# -------------------------------------------------------------------------- LQR


@dataclass
class ReferenceLQR:
    Ts: float
    phi_l: float
    K: np.ndarray
    u_limit: float = 80.0
    antiwindup: bool = True
    z: float = 0.0

    @classmethod
    def from_params(cls, p) -> ReferenceLQR:
        return cls(Ts=p.Ts, phi_l=p.phi_l, K=np.array(p.k), u_limit=p.u_limit,
                   antiwindup=p.antiwindup)

    def law(self, x: np.ndarray, z: float, fhat: float) -> float:
        return -float(self.K @ np.append(x, z)) + fhat

    def step(self, x, r: float, fhat: float) -> dict[str, float]:
        x = np.asarray(x, dtype=float)
        z_new = self.z + self.Ts * (r - self.phi_l * x[0])
        u = self.law(x, z_new, fhat)
        lim = min(self.u_limit, U_ABS_MAX)
        held = False
        if self.antiwindup and abs(u) > lim:
            u_old = self.law(x, self.z, fhat)
            if abs(u_old) <= abs(u):
                z_new, u, held = self.z, u_old, True
        self.z = z_new
        scale = float(np.sum(np.abs(self.K * np.append(x, z_new)))) + abs(fhat) + 1e-300
        return {"u_unsat": u, "u": _clip(u, lim), "z": z_new, "held": held, "scale": scale}
