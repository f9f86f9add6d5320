"""The check ``piezoctl design`` runs before it writes a controller: the sampled closed loop
at the stated rate, at the nominal plant and at every corner of the stated box.

Nothing here re-implements the analysis: the corners are :func:`piezoctl.analysis.robust.analyse`
(linearized discrete loop with the C controller's own Jacobian), and the nominal plant is
also run through it nonlinearly (the paper's 10 um step) so a design that rails at ±80 V
is caught too.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

from piezoctl.analysis.robust import PARAMETERS, Corner, RobustResult

#: The nonlinear run at the nominal plant: the robust command's 10 um step, no disturbance.
STEP_AMPLITUDE_M = 1e-5
STEP_DURATION_S = 2.0


@dataclass
class DesignCheck:
    """The verdict of a design at ``rate_hz`` over ``box``.

    Attributes
    ----------
    rate_hz : float
    box : float or dict
        One relative range for every parameter, or one per parameter.
    corners : RobustResult
        Linearized loop at every corner.
    nominal : RobustResult
        The nominal plant, linearized and with the nonlinear step run.
    eps : float
        Required margin: spectral radius <= 1 - eps at every corner.
    delay : int
        Whole periods of command delay in the checked loop (0: the command acts in its
        own period; 1: a host-in-the-loop real-time bench).
    """

    rate_hz: float
    box: float | dict[str, float]
    corners: RobustResult
    nominal: RobustResult
    eps: float = 0.0
    delay: int = 0

    @property
    def worst(self) -> Corner:
        """The corner with the largest spectral radius."""
        return max(self.corners.corners, key=lambda c: c.spectral_radius)

    def failing(self) -> list[Corner]:
        """Corners whose spectral radius exceeds ``1 - eps`` (or is >= 1)."""
        lim = 1.0 - self.eps
        return [c for c in self.corners.corners
                if not c.linear_stable or c.spectral_radius > lim]

    @property
    def nominal_verdict(self) -> str:
        """``ok``, ``unstable``, ``saturated`` or ``not settled`` at the nominal plant."""
        return self.nominal.verdict(self.nominal.corners[0]).kind

    @property
    def ok(self) -> bool:
        """Every corner within the margin and the nominal step run ok."""
        return not self.failing() and self.nominal_verdict == "ok"

    def verdict_line(self) -> str:
        """One line: ``check at 10000 Hz, ±10 % box: ok (256/256 corners, worst rho ...)``."""
        n = len(self.corners.corners)
        bad = len(self.failing())
        w = self.worst
        state = "ok" if self.ok else "FAILED"
        dly = f", {self.delay}-period command delay" if self.delay else ""
        at_r = f" (at r = {w.worst_level_m * 1e6:+g} um)" if w.worst_level_m else ""
        return (f"check at {self.rate_hz:g} Hz{dly}, {box_text(self.box)} box: {state} "
                f"({n - bad}/{n} corners with spectral radius <= {1 - self.eps:.6g}"
                f"{' and every mode stable' if self.corners.n_modes > 1 else ''}; worst "
                f"{w.spectral_radius:.6f} = slowest pole {w.slowest_pole_rad_s:.3g} rad/s at "
                f"{w.label()}{at_r}{self.modal_text()}; nominal 10 um step: "
                f"{self.nominal_verdict})")

    def modal_text(self) -> str:
        """``""`` on a single-mode plant; else ``; with the beam's 3 modes ...: worst
        spectral radius ... (pole at ... Hz) at ...`` (spillover: the higher modes in the
        loop, :func:`piezoctl.analysis.robust.modal_closed_loop_matrix`)."""
        w = self.corners.worst_modal()
        if w is None:
            return ""
        bad = sum(c.modal_spectral_radius >= 1.0 for c in self.corners.corners)
        state = f"UNSTABLE at {bad} corners" if bad else "stable"
        return (f"; {self.corners.modal_text()}: {state}, worst spectral radius "
                f"{w.modal_spectral_radius:.6f} (pole at {w.worst_pole_hz:.4g} Hz) at "
                f"{w.label()}")

    def advice(self) -> list[str]:
        """What to change when the check failed (one line each)."""
        tips: list[str] = []
        w = self.worst
        spill = [c for c in self.corners.corners if c.modal_spectral_radius >= 1.0]
        if spill:
            f = max(spill, key=lambda c: c.modal_spectral_radius).worst_pole_hz
            tips.append(f"a higher mode spills over (the loop with every mode of the plant is "
                        f"unstable, its pole at {f:.4g} Hz): slow the sliding poles, or put a "
                        f"notch on it (`piezoctl design --notch-from DIR/frf.csv`, or a "
                        f"[filter] table)")
        if self.failing() and not spill:
            if w.spectral_radius >= 1.0 and self.delay:
                tips.append(f"a corner is unstable with the {self.delay}-period command "
                            "delay: the delay's phase lag (w * delay * Ts at w rad/s) "
                            "limits the bandwidth; slow the sliding poles, raise lambda, "
                            "or raise the rate")
            elif w.spectral_radius >= 1.0:
                tips.append("a corner is unstable at this rate: slow the fast sliding poles "
                            "(they must stay well below the rate, |p| * Ts << 1), or raise "
                            "lambda (a thicker boundary layer lowers the switching gain)")
            else:
                tips.append("the worst corner is stable but its slowest pole is below the "
                            "margin: make the slowest sliding pole faster")
            tips.append("or let `piezoctl design --auto` choose the poles for this rate and box")
        nv = self.nominal_verdict
        if nv == "saturated":
            tips.append("the nominal 10 um step rides the voltage limit: slower poles or a "
                        "larger lambda lower the peak voltage")
        elif nv == "not settled":
            tips.append("the nominal 10 um step does not settle in 2 s: the slowest pole is "
                        "too slow")
        elif nv == "unstable":
            tips.append("the nominal closed loop diverges: see the corner advice above")
        return tips

    def record(self) -> dict[str, object]:
        """The ``[checked]`` table written into the controller."""
        out: dict[str, object] = {"rate_hz": float(self.rate_hz),
                                  "command_delay": int(self.delay)}
        if isinstance(self.box, Mapping):
            out["box"] = {p: float(v) for p, v in self.box.items()}
        else:
            out["box_rel"] = float(self.box)
        out["worst_spectral_radius"] = float(self.worst.spectral_radius)
        wm = self.corners.worst_modal()
        if wm is not None:
            out["modes"] = int(self.corners.n_modes)
            out["worst_modal_spectral_radius"] = float(wm.modal_spectral_radius)
        out["verdict"] = "ok" if self.ok else "failed (written with --force)"
        return out


def box_text(box: float | Mapping[str, float]) -> str:
    """``±10 %`` or ``m ±30 %, k ±30 %``."""
    if isinstance(box, Mapping):
        return ", ".join(f"{p} ±{v:.3g}" for p, v in box.items() if v) or "no"
    return f"±{box:.3g}"


def parse_box(text: str) -> float | dict[str, float]:
    """``0.1`` (every parameter ±10 %) or ``m=0.3,k=0.3,L=0.1`` (others nominal).

    Raises
    ------
    ValueError
        Not a number in [0, 1), or an unknown parameter.
    """
    def rel(v: str, what: str) -> float:
        try:
            x = float(v)
        except ValueError:
            raise ValueError(f"--box: {what} is not a number: {v!r}") from None
        if not (math.isfinite(x) and 0 <= x < 1):
            raise ValueError(f"--box: {what} must be in [0, 1), got {v!r}")
        return x

    if "=" not in text:
        return rel(text.strip(), "the relative range")
    out: dict[str, float] = {}
    for item in text.split(","):
        if not item.strip():
            continue
        name, _, v = item.partition("=")
        name = name.strip()
        if name not in PARAMETERS:
            raise ValueError(f"--box: unknown parameter {name!r} (allowed: "
                             f"{', '.join(PARAMETERS)})")
        out[name] = rel(v, name)
    return out


def check_controller_design(controller: str | Path, plant: str | Path, rate_hz: float,
                            box: float | Mapping[str, float] = 0.10, eps: float = 0.0,
                            nonlinear_nominal: bool = True, delay: int = 0) -> DesignCheck:
    """Check a controller file at ``rate_hz`` on ``plant`` over ``box``.

    Parameters
    ----------
    controller : str or Path
        The controller TOML (e.g. a design written to a temporary file).
    plant : str or Path
        Plant preset or file (the nominal of the box).
    rate_hz : float
        Control rate [Hz].
    box : float or mapping
        Relative range for all parameters, or per parameter.
    eps : float
        Margin: a corner passes when its spectral radius is <= 1 - eps.
    nonlinear_nominal : bool
        Also run the nominal plant's 10 um step (catches a loop riding the rails).
    delay : int
        Whole periods of command delay, in the linearized corners and the nominal step
        (:func:`piezoctl.analysis.robust.closed_loop_matrix`, ``Experiment.command_delay``); with a
        delay every corner is also linearized at the rest states of ± the 10 um step.

    Returns
    -------
    DesignCheck
    """
    from piezoctl_core.experiment import Experiment, Reference

    from piezoctl.analysis.robust import analyse

    # with a delay, also at the rest states of the +-10 um step, where the ICSMC's
    # state-dependent switching gain is higher (piezoctl.analysis.robust.operating_jacobians)
    levels = (STEP_AMPLITUDE_M, -STEP_AMPLITUDE_M) if delay else ()
    corners = analyse(controller, str(plant), rel=dict(box) if isinstance(box, Mapping) else box,
                      rate_hz=rate_hz, nonlinear=False, delay=delay, levels=levels)
    exp = None
    if nonlinear_nominal:
        exp = Experiment(name="design_check_step", plant=str(plant), controller=str(controller),
                         duration=STEP_DURATION_S, rate_hz=rate_hz,
                         reference=Reference("step", STEP_AMPLITUDE_M, 0.1),
                         disturbance={"kind": "none"})
    nominal = analyse(controller, str(plant), rel={}, rate_hz=rate_hz, experiment=exp,
                      nonlinear=exp is not None, delay=delay, levels=levels)
    nominal.duration_s = STEP_DURATION_S if exp is not None else None
    return DesignCheck(rate_hz, dict(box) if isinstance(box, Mapping) else float(box),
                       corners, nominal, eps, int(delay))
