"""The PI/PID baseline on the tip error (``controller_c/src/pz_pid.c``), a thin class over C.

The law (``pz/pz_pid.h``): ``e = r - phi_l x1``, ``z`` the integral of ``e``, ``d`` the
first-order filtered derivative of ``e`` (time constant ``tau_d``), ``u = kp e + ki z + d``
(+ ``fhat(x3)`` when the preset enables the hysteresis estimate), clipped to ``±u_limit``
(at most 80 V); anti-windup by clamping (conditional integration). No control math runs
here: the preset (``config/controllers/pid_*.toml``) is read, validated and packed into
``pz_pid_params_t``; every step is a C call.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

from piezoctl_core.config import Table
from piezoctl_core.plant import PlantParams

from piezoctl.laws.controller import CController
from piezoctl.laws.presets import LawParams

__all__ = ["Pid", "PidParams"]


@dataclass(frozen=True)
class PidParams(LawParams):
    """Parameters of the PI/PID law, SI units (mirror ``pz_pid_params_t``).

    Attributes
    ----------
    Ts : float
        Sample time [s].
    phi_l : float
        Tip mode-shape value of the nominal plant (``y = phi_l x1``).
    kp : float
        Proportional gain [V/m].
    ki : float
        Integral gain [V/(m s)].
    kd : float
        Derivative gain [V s/m] (0: a PI law).
    tau_d : float
        Time constant of the derivative's first-order filter [s], >= 0.
    antiwindup : bool
        Clamp the integral while it deepens the saturation.
    """

    Ts: float
    phi_l: float
    kp: float
    ki: float
    kd: float
    tau_d: float
    antiwindup: bool = True

    _kind = "pid"
    _c_type = "pz_pid_params_t"
    _tables: ClassVar[dict[str, Any]] = {"gains": dict.fromkeys(("kp", "ki", "kd", "tau_d"))}
    #: A commercial PID has no hysteresis model (``[hysteresis_estimate] enabled`` adds it).
    _fhat_default = False

    @classmethod
    def _law_fields(cls, root: Table, nominal: PlantParams) -> dict[str, Any]:
        g = root.sub("gains")
        return dict(phi_l=nominal.phi_l, kp=g.number("kp"), ki=g.number("ki"),
                    kd=g.number("kd", 0.0), tau_d=g.number("tau_d", 0.0, nonnegative=True))


class Pid(CController):
    """The C PI/PID controller. ``precision`` is ``"f64"`` or ``"f32"``."""

    _kind = "pid"
    _params_cls = PidParams
