"""Independent Python implementation of the PI/PID baseline, written from the law as
pz/pz_pid.h and config/controllers/pid_paper.toml state it (not from pz_pid.c): the oracle
of tests/controller/test_pid.py.

    e_k = r_k - phi_l x1_k
    z_k = z_k-1 + Ts e_k          (Neumaier-compensated sum: z = z_hi + z_lo)
    d_k = a d_k-1 + b (e_k - e_k-1),  a = tau_d / (tau_d + Ts),  b = kd / (tau_d + Ts),
          e_-1 = e_0
    u_k = (kp e_k + d_k) + ki z_k + fhat,  clipped to +-min(u_limit, 80)
    anti-windup (clamping): z_k is not taken when |u_k| > u_max and the u of the old
    integral is no larger.

``real`` is the arithmetic: ``float`` (IEEE double, the f64 build) or ``numpy.float32``
(the f32 build: every operation rounded to single, as the MCU's FPU does). fhat is given by
the caller.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

U_ABS_MAX = 80.0


def _neumaier(hi: Any, lo: Any, v: Any) -> tuple[Any, Any]:
    t = hi + v
    if abs(hi) >= abs(v):
        lo = lo + ((hi - t) + v)
    else:
        lo = lo + ((v - t) + hi)
    return t, lo


@dataclass
class ReferencePID:
    """One PID instance; :meth:`step` returns the period's output fields."""

    Ts: float
    phi_l: float
    kp: float
    ki: float
    kd: float
    tau_d: float
    u_limit: float = U_ABS_MAX
    antiwindup: bool = True
    real: Any = float
    state: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def from_params(cls, p: Any, real: Any = float) -> ReferencePID:
        return cls(Ts=p.Ts, phi_l=p.phi_l, kp=p.kp, ki=p.ki, kd=p.kd, tau_d=p.tau_d,
                   u_limit=p.u_limit, antiwindup=p.antiwindup, real=real)

    def __post_init__(self) -> None:
        R = self.real
        self.c = {k: R(getattr(self, k)) for k in ("Ts", "phi_l", "kp", "ki", "kd", "tau_d")}
        self.u_max = min(R(self.u_limit), R(U_ABS_MAX))
        self.a = self.c["tau_d"] / (self.c["tau_d"] + self.c["Ts"])
        self.b = self.c["kd"] / (self.c["tau_d"] + self.c["Ts"])
        self.reset()

    def reset(self) -> None:
        R = self.real
        self.z_hi, self.z_lo, self.d, self.e_prev, self.started = R(0), R(0), R(0), R(0), False

    def step(self, x: Any, r: float, fhat: float = 0.0) -> dict[str, Any]:
        R, c = self.real, self.c
        x0, r, fhat = R(x[0]), R(r), R(fhat)
        e = r - c["phi_l"] * x0
        z_old = self.z_hi + self.z_lo
        hi, lo = _neumaier(self.z_hi, self.z_lo, c["Ts"] * e)
        z = hi + lo
        d = self.a * self.d + self.b * (e - (self.e_prev if self.started else e))
        pd = c["kp"] * e + d
        u = pd + c["ki"] * z + fhat
        held = False
        if self.antiwindup and abs(u) > self.u_max:
            u_old = pd + c["ki"] * z_old + fhat
            if abs(u_old) <= abs(u):
                hi, lo, z, u, held = self.z_hi, self.z_lo, z_old, u_old, True
        self.z_hi, self.z_lo, self.d, self.e_prev, self.started = hi, lo, d, e, True
        u_sat = max(-self.u_max, min(self.u_max, u))
        return {"u": u_sat, "u_unsat": u, "s": d, "z": z, "held": held,
                "saturated": u_sat != u}
