"""The emulator's plant in C (``hil_emulator/csrc/pz_emu_plant.c``) behind the interface
of :class:`piezoctl_emulator.plant.Plant`.

Same maths (RK4 + zero-order hold, MRC hysteresis with its memory committed once per
sub-step), same order of operations; :class:`~piezoctl_emulator.plant.Plant` stays the
reference the C plant is tested against. One ``step`` costs a cffi call (≈ 1 µs) instead
of ≈ 20–30 µs of Python.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import Any

import numpy as np
from piezoctl_core.plant import PlantParams, check_param

from ._pz_plant import ffi, lib
from .hysteresis import MRCModel
from .plant import Plant, PlantSettings

__all__ = ["PLANT_ENGINES", "CPlant", "c_params", "make_plant"]

#: ``engine`` values of :func:`make_plant`.
PLANT_ENGINES = ("c", "python")


def c_params(params: PlantParams, hysteresis: MRCModel | None, Ts: float,
             substeps: int = 4, cffi_ffi: Any = None) -> Any:
    """A filled ``pz_emu_plant_params_t *`` (cffi) for these coefficients.

    Parameters
    ----------
    params : PlantParams
        Plant coefficients.
    hysteresis : MRCModel or None
        The ``f(Q)`` operator (its parameters are copied, not its memory); None: linear.
    Ts : float
        Control period (s).
    substeps : int
        RK4 sub-steps per period.
    cffi_ffi : cffi.FFI, optional
        The ffi of another extension that compiles ``pz_emu_plant.c`` in (the host's
        batch loop); default this package's.

    Returns
    -------
    cdata
        ``pz_emu_plant_params_t *``, owned by the returned object.
    """
    p = (cffi_ffi or ffi).new("pz_emu_plant_params_t *")
    for name in ("m", "g", "k", "k1", "k2", "k3", "L", "R", "phi_l"):
        setattr(p, name, getattr(params, name))
    p.Ts = Ts
    p.substeps = substeps
    if hysteresis is not None:
        p.n_elements = hysteresis.n_elements
        for i, (b, e) in enumerate(zip(hysteresis.beta, hysteresis.e_rc, strict=True)):
            p.beta[i] = b
            p.e_rc[i] = e
        p.gamma, p.h_p, p.area = hysteresis.gamma, hysteresis.h_p, hysteresis.area
    modes = getattr(params, "modes", ())
    p.n_higher = len(modes)
    for i, md in enumerate(modes):  # the higher bending modes of a multi-mode beam
        p.mode_m[i], p.mode_g[i], p.mode_k[i] = md.m, md.g, md.k
        p.mode_k1[i], p.mode_k3[i], p.mode_phi_l[i] = md.k1, md.k3, md.phi_l
    return p


class CPlant(PlantSettings):
    """Discrete-time emulation of eq. (8) in C; the interface of
    :class:`~piezoctl_emulator.plant.Plant`.

    Parameters
    ----------
    params : PlantParams
        Plant coefficients.
    hysteresis : MRCModel or None
        The ``f(Q)`` operator; its parameters are copied into C (the object itself is
        not advanced: read the slider memory with :attr:`slider_positions`).
    Ts : float
        Control period in s.
    substeps : int, optional
        RK4 sub-steps per control period (default 4).

    Raises
    ------
    TypeError, ValueError
        As :class:`~piezoctl_emulator.plant.Plant` for invalid arguments.
    """

    def __init__(self, params: PlantParams, hysteresis: MRCModel | None, Ts: float,
                 substeps: int = 4) -> None:
        if not isinstance(params, PlantParams):
            raise TypeError(f"params must be PlantParams, got {type(params).__name__}")
        if hysteresis is not None and not isinstance(hysteresis, MRCModel):
            raise TypeError(f"hysteresis must be MRCModel or None, got {type(hysteresis).__name__}")
        self._Ts = check_param("Ts", Ts, "pos")
        if isinstance(substeps, bool) or not isinstance(substeps, (int, np.integer)) or \
                not 1 <= substeps <= lib.PZ_EMU_SUBSTEPS_MAX:
            raise ValueError(f"substeps: must be an integer in 1..{lib.PZ_EMU_SUBSTEPS_MAX}, "
                             f"got {substeps!r}")
        self._params = params
        self._hyst = hysteresis
        self._substeps = int(substeps)
        self._c_params = c_params(params, hysteresis, self._Ts, self._substeps)
        self._inst = ffi.new("pz_emu_plant_t *")
        if lib.pz_emu_plant_init(self._inst, self._c_params) != lib.PZ_EMU_OK:
            raise ValueError("pz_emu_plant_init rejected the plant parameters")
        self._x0 = ffi.new("double[4]")
        self._step = lib.pz_emu_plant_step
        self._xs = self._inst.x
        self.reset()

    @property
    def cdata(self) -> Any:
        """The ``pz_emu_plant_t *`` (for a C loop that steps this plant)."""
        return self._inst

    def reset(self, x0: Iterable[float] | None = None) -> None:
        """Reset time, state, hysteresis memory and the nonfinite-input counter.

        Parameters
        ----------
        x0 : iterable of 4 floats, optional
            Initial ``[q, q', Q, Q']``; zeros by default (hysteresis committed at x0[2]).
        """
        if x0 is None:
            lib.pz_emu_plant_reset(self._inst, ffi.NULL)
            return
        vals = [float(a) for a in x0]
        if len(vals) != 4 or not all(math.isfinite(a) for a in vals):
            raise ValueError(f"x0: must be 4 finite numbers [q, dq, Q, dQ], got {x0!r}")
        for i, a in enumerate(vals):
            self._x0[i] = a
        lib.pz_emu_plant_reset(self._inst, self._x0)

    def step(self, V: float, F_m: float = 0.0) -> tuple[float, float, float, float]:
        """Advance one control period with ``V`` and ``F_m`` held (NaN/inf -> 0, counted).

        Parameters
        ----------
        V : float
            Amplifier output [V], held over the period.
        F_m : float, optional
            Disturbance force [N], held over the period.

        Returns
        -------
        tuple of float
            The new state ``(q, q', Q, Q')``.
        """
        self._step(self._inst, V, F_m)
        x = self._xs
        return (x[0], x[1], x[2], x[3])

    def run(self, V: np.ndarray, F_m: np.ndarray | None = None) -> np.ndarray:
        """``len(V)`` periods in one C call; the states after each, shape (n, 4).

        Parameters
        ----------
        V : ndarray
            Amplifier output [V] of each period.
        F_m : ndarray, optional
            Disturbance force [N] of each period (default 0).
        """
        V = np.ascontiguousarray(V, dtype=np.float64)
        n = V.size
        out = np.empty((n, 4))
        if F_m is not None:
            F_m = np.ascontiguousarray(F_m, dtype=np.float64)
            if F_m.size != n:
                raise ValueError(f"F_m: must have {n} values like V, got {F_m.size}")
        lib.pz_emu_plant_run(self._inst, ffi.from_buffer("double[]", V),
                             ffi.from_buffer("double[]", F_m) if F_m is not None else ffi.NULL,
                             n, ffi.from_buffer("double[]", out))
        return out

    @property
    def modal_state(self) -> np.ndarray:
        """The modes' ``[q_1, q_1', ..., q_N, q_N']``, as :attr:`Plant.modal_state`."""
        n = int(self._inst.n_modes)
        if n == 1:
            return np.array([self._xs[0], self._xs[1]])
        return np.array([a for i in range(n) for a in (self._inst.mq[i], self._inst.mv[i])])

    @property
    def nonfinite_inputs(self) -> int:
        """``step`` inputs that were NaN/inf and were replaced by 0."""
        return int(self._inst.nonfinite_inputs)

    @property
    def x(self) -> np.ndarray:
        """Copy of the state ``[q, q', Q, Q']``."""
        x = self._xs
        return np.array([x[0], x[1], x[2], x[3]])

    @property
    def y(self) -> float:
        """Tip displacement ``phi_l * q`` (m)."""
        return self._params.phi_l * self._xs[0]

    @property
    def t(self) -> float:
        """Simulated time (s): steps taken times Ts."""
        return int(self._inst.steps) * self._Ts

    @property
    def steps(self) -> int:
        """Number of ``step`` calls since the last reset."""
        return int(self._inst.steps)

    @property
    def hysteresis(self) -> MRCModel | None:
        """The hysteresis model the parameters came from (its memory is not advanced)."""
        return self._hyst

    @property
    def slider_positions(self) -> tuple[float, ...]:
        """Current slider positions D_b[i] of the C hysteresis (C/m^2)."""
        n = self._hyst.n_elements if self._hyst is not None else 0
        return tuple(self._inst.d_b[i] for i in range(n))

    def hysteresis_voltage(self) -> float:
        """Current ``f(Q)`` in V (0 for the linear plant)."""
        return float(lib.pz_emu_mrc_voltage(self._inst, self._xs[2]))

    def linearized(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """State-space matrices about the origin, as :meth:`Plant.linearized`."""
        return Plant(self._params, self._hyst.copy() if self._hyst else None,
                     self._Ts, self._substeps).linearized()

    def __repr__(self) -> str:
        return (f"CPlant(Ts={self._Ts!r}, substeps={self._substeps}, t={self.t!r}, "
                f"hysteresis={'MRC' if self._hyst is not None else None})")


def make_plant(params: PlantParams, hysteresis: MRCModel | None, Ts: float,
               substeps: int = 4, engine: str = "c") -> Plant | CPlant:
    """The plant in C (default) or the Python reference.

    Parameters
    ----------
    params, hysteresis, Ts, substeps
        As :class:`~piezoctl_emulator.plant.Plant`.
    engine : {"c", "python"}
        Which implementation.  The C kernel has only the MRC hysteresis: with another
        kind (Bouc-Wen, Prandtl-Ishlinskii) ``"c"`` gives the Python plant.

    Returns
    -------
    CPlant or Plant
    """
    if engine == "c":
        if hysteresis is not None and not isinstance(hysteresis, MRCModel):
            return Plant(params, hysteresis, Ts, substeps)
        return CPlant(params, hysteresis, Ts, substeps)
    if engine == "python":
        return Plant(params, hysteresis, Ts, substeps)
    raise ValueError(f"engine: must be one of {', '.join(PLANT_ENGINES)}, got {engine!r}")
