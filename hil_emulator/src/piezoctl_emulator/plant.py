"""Beam + piezo patch + RL shunt plant, eq. (8a,b) of the paper.

::

    m*q'' + g*q' + k*q + k1*Q           = F_m     (8a)
    L*Q'' + R*Q' + k2*Q + k3*q + f(Q)   = V       (8b)

State ``x = [q, q', Q, Q']`` (eq. 10a), tip displacement ``y = phi_l * q``.  The plant
is advanced one control period ``Ts`` at a time with ``V`` and ``F_m`` held (zero-order
hold), by fixed-step classic RK4 with ``substeps`` sub-steps.  Inside a sub-step the
hysteresis ``f(Q)`` is evaluated with its slider memory frozen; the memory is committed
at the end of each sub-step.  The integrator works on plain Python floats because a
numpy array of length 4 costs more per operation than it saves.

A multi-mode beam (``params.modes``, e.g. ``euler_bernoulli_3modes``): each mode i has
its own (8a) ``m_i q_i'' + g_i q_i' + k_i q_i + k1_i Q = F_m phi_i/phi_1`` and (8b) has
``sum_i k3_i q_i``. The state :attr:`Plant.x` is then what the sensors see:
``[tip/phi_1, tip'/phi_1, Q, Q']`` with ``tip = sum_i phi_i q_i`` (so ``phi_l * x[0]`` is
the tip, as for one mode); :attr:`Plant.modal_state` has the modes. The single-mode plant
runs the code it always ran.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np
from piezoctl_core.plant import PlantParams, check_param

from .bouc_wen import BoucWenModel
from .hysteresis import MRCModel
from .prandtl_ishlinskii import PIModel

__all__ = ["Plant", "PlantSettings"]


class PlantSettings:
    """What every plant engine exposes of its construction: ``Ts``, ``substeps``,
    ``params`` (set as ``_Ts``, ``_substeps``, ``_params`` by the engine)."""

    _Ts: float
    _substeps: int
    _params: PlantParams

    @property
    def Ts(self) -> float:
        """Control period (s)."""
        return self._Ts

    @property
    def substeps(self) -> int:
        """RK4 sub-steps per control period."""
        return self._substeps

    @property
    def params(self) -> PlantParams:
        """Plant coefficients."""
        return self._params


class Plant(PlantSettings):
    """Discrete-time emulation of eq. (8) with zero-order-hold inputs.

    Parameters
    ----------
    params : PlantParams
        Plant coefficients.
    hysteresis : MRCModel or None
        The ``f(Q)`` operator; None for the linear plant.  The plant owns it (it is
        reset with the plant); pass ``model.copy()`` to keep the original untouched.
    Ts : float
        Control period in s (one ``step`` call).
    substeps : int, optional
        RK4 sub-steps per control period (default 4).

    Attributes
    ----------
    nonfinite_inputs : int
        Number of ``step`` calls whose ``V`` (or ``F_m``) was NaN/inf and was
        replaced by 0.  A broken controller output must never crash the emulator.
    """

    def __init__(self, params: PlantParams, hysteresis: MRCModel | None, Ts: float,
                 substeps: int = 4) -> None:
        if not isinstance(params, PlantParams):
            raise TypeError(f"params must be PlantParams, got {type(params).__name__}")
        if hysteresis is not None and not isinstance(hysteresis,
                                                        (MRCModel, BoucWenModel, PIModel)):
            raise TypeError(f"hysteresis must be MRCModel, BoucWenModel, PIModel or None, "
                            f"got {type(hysteresis).__name__}")
        self._Ts = check_param("Ts", Ts, "pos")
        if isinstance(substeps, bool) or not isinstance(substeps, (int, np.integer)) or substeps < 1:
            raise ValueError(f"substeps: must be an integer >= 1, got {substeps!r}")
        self._params = params
        self._hyst = hysteresis
        self._substeps = int(substeps)
        self._h = self._Ts / self._substeps
        p = params
        # Precomputed state-derivative coefficients (eq. 10b-d) for the float loop.
        self._im = 1.0 / p.m
        self._iL = 1.0 / p.L
        self._coef = (-p.k / p.m, -p.g / p.m, -p.k1 / p.m,
                      -p.k3 / p.L, -p.k2 / p.L, -p.R / p.L)
        self.nonfinite_inputs = 0
        # multi-mode beam: per mode (-k/m, -g/m, -k1/m), F_i/(F_m m_i), -k3/L, phi at the tip
        self._n_modes = params.n_modes
        if self._n_modes > 1:
            self._mcoef = [self._coef[:3]] + [(-md.k / md.m, -md.g / md.m, -md.k1 / md.m)
                                              for md in params.modes]
            self._mfd = [self._im] + [(md.phi_l / p.phi_l) * (1.0 / md.m) for md in params.modes]
            self._mcq = [self._coef[3]] + [-md.k3 / p.L for md in params.modes]
            self._mphi = [p.phi_l] + [md.phi_l for md in params.modes]
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self, x0: Iterable[float] | None = None) -> None:
        """Reset time, state, hysteresis memory and the nonfinite-input counter.

        Parameters
        ----------
        x0 : iterable of 4 floats, optional
            Initial ``[q, q', Q, Q']``; zeros by default.  The hysteresis is reset
            to its virgin state and then committed at ``x0[2]``, i.e. as if the
            charge had been ramped there monotonically from 0.
        """
        if x0 is None:
            q = v = Q = I = 0.0
        else:
            vals = [float(a) for a in x0]
            if len(vals) != 4 or not all(math.isfinite(a) for a in vals):
                raise ValueError(f"x0: must be 4 finite numbers [q, dq, Q, dQ], got {x0!r}")
            q, v, Q, I = vals
        self._q, self._v, self._Q, self._I = q, v, Q, I
        if self._n_modes > 1:  # x0 is mode 1's [q, q'] (the others at rest)
            self._mq = [q] + [0.0] * (self._n_modes - 1)
            self._mv = [v] + [0.0] * (self._n_modes - 1)
            self._modes_output()
        self._n = 0
        self.nonfinite_inputs = 0
        if self._hyst is not None:
            self._hyst.reset()
            self._hyst.update(Q)

    def step(self, V: float, F_m: float = 0.0) -> tuple[float, float, float, float]:
        """Advance exactly one control period with ``V`` and ``F_m`` held constant.

        Parameters
        ----------
        V : float
            Shunt input voltage V_i (V).  NaN/inf is treated as 0 V and counted.
        F_m : float, optional
            Generalized disturbance force (N).  NaN/inf is treated as 0 and counted.

        Returns
        -------
        tuple of float
            The new state ``(q, q', Q, Q')``.
        """
        V = float(V)
        F_m = float(F_m)
        if not math.isfinite(V):
            V = 0.0
            self.nonfinite_inputs += 1
        if not math.isfinite(F_m):
            F_m = 0.0
            self.nonfinite_inputs += 1
        if self._n_modes > 1:
            return self._step_modes(V, F_m)
        aq, av, aQ, cq, cQ, cI = self._coef
        fa = F_m * self._im  # constant forcing terms over the hold interval
        fb = V * self._iL
        iL = self._iL
        h = self._h
        hh = 0.5 * h
        h6 = h / 6.0
        hyst = self._hyst
        fv = hyst.voltage if hyst is not None else None
        q, v, Q, I = self._q, self._v, self._Q, self._I

        def deriv(q: float, v: float, Q: float, I: float) -> tuple[float, float]:
            # (q'', Q'') of eq. (8); q' is v and Q' is I: no separate dq/dQ stage values
            fq = fv(Q) if fv is not None else 0.0
            return aq * q + av * v + aQ * Q + fa, cq * q + cQ * Q + cI * I + fb - fq * iL

        for _ in range(self._substeps):
            a1, b1 = deriv(q, v, Q, I)
            v2 = v + hh * a1; I2 = I + hh * b1
            a2, b2 = deriv(q + hh * v, v2, Q + hh * I, I2)
            v3 = v + hh * a2; I3 = I + hh * b2
            a3, b3 = deriv(q + hh * v2, v3, Q + hh * I2, I3)
            v4 = v + h * a3; I4 = I + h * b3
            a4, b4 = deriv(q + h * v3, v4, Q + h * I3, I4)
            q += h6 * (v + 2.0 * (v2 + v3) + v4)
            v += h6 * (a1 + 2.0 * (a2 + a3) + a4)
            Q += h6 * (I + 2.0 * (I2 + I3) + I4)
            I += h6 * (b1 + 2.0 * (b2 + b3) + b4)
            if hyst is not None:
                hyst.update(Q)  # commit slider memory once per sub-step
        self._q, self._v, self._Q, self._I = q, v, Q, I
        self._n += 1
        return (q, v, Q, I)

    def _modes_output(self) -> None:
        """The sensors' view of the modes: ``q = tip/phi_1``, ``q' = tip'/phi_1``."""
        phi, mq, mv = self._mphi, self._mq, self._mv
        s = phi[0] * mq[0]
        sv = phi[0] * mv[0]
        for i in range(1, self._n_modes):
            s = s + phi[i] * mq[i]
            sv = sv + phi[i] * mv[i]
        self._q = s / phi[0]
        self._v = sv / phi[0]

    def _step_modes(self, V: float, F_m: float) -> tuple[float, float, float, float]:
        """One period of the multi-mode beam (the C plant's pz_emu_step_modes, the same
        order of operations)."""
        n = self._n_modes
        cQ, cI = self._coef[4], self._coef[5]
        mcoef, mcq = self._mcoef, self._mcq
        fa = [F_m * d for d in self._mfd]
        fb = V * self._iL
        iL = self._iL
        h = self._h
        hh = 0.5 * h
        h6 = h / 6.0
        hyst = self._hyst
        fv = hyst.voltage if hyst is not None else None
        q, v = self._mq, self._mv
        Q, I = self._Q, self._I
        rng = range(n)

        def deriv(q: list[float], v: list[float], Q: float, I: float
                  ) -> tuple[list[float], float]:
            fq = fv(Q) if fv is not None else 0.0
            a = [0.0] * n
            s = 0.0
            for i in rng:
                c = mcoef[i]
                a[i] = c[0] * q[i] + c[1] * v[i] + c[2] * Q + fa[i]
                s = s + mcq[i] * q[i]
            return a, s + cQ * Q + cI * I + fb - fq * iL

        for _ in range(self._substeps):
            a1, b1 = deriv(q, v, Q, I)
            q2 = [q[i] + hh * v[i] for i in rng]
            v2 = [v[i] + hh * a1[i] for i in rng]
            Q2 = Q + hh * I; I2 = I + hh * b1
            a2, b2 = deriv(q2, v2, Q2, I2)
            q3 = [q[i] + hh * v2[i] for i in rng]
            v3 = [v[i] + hh * a2[i] for i in rng]
            Q3 = Q + hh * I2; I3 = I + hh * b2
            a3, b3 = deriv(q3, v3, Q3, I3)
            q4 = [q[i] + h * v3[i] for i in rng]
            v4 = [v[i] + h * a3[i] for i in rng]
            Q4 = Q + h * I3; I4 = I + h * b3
            a4, b4 = deriv(q4, v4, Q4, I4)
            q = [q[i] + h6 * (v[i] + 2.0 * (v2[i] + v3[i]) + v4[i]) for i in rng]
            v = [v[i] + h6 * (a1[i] + 2.0 * (a2[i] + a3[i]) + a4[i]) for i in rng]
            Q += h6 * (I + 2.0 * (I2 + I3) + I4)
            I += h6 * (b1 + 2.0 * (b2 + b3) + b4)
            if hyst is not None:
                hyst.update(Q)  # commit slider memory once per sub-step
        self._mq, self._mv = q, v
        self._Q, self._I = Q, I
        self._modes_output()
        self._n += 1
        return (self._q, self._v, Q, I)

    @property
    def modal_state(self) -> np.ndarray:
        """The modes' ``[q_1, q_1', ..., q_N, q_N']`` (for one mode ``[q, q']``)."""
        if self._n_modes == 1:
            return np.array([self._q, self._v])
        return np.array([a for pair in zip(self._mq, self._mv, strict=True) for a in pair])

    # ------------------------------------------------------------------ outputs
    @property
    def x(self) -> np.ndarray:
        """Copy of the state ``[q, q', Q, Q']``."""
        return np.array([self._q, self._v, self._Q, self._I])

    @property
    def y(self) -> float:
        """Tip displacement ``phi_l * q`` (m)."""
        return self._params.phi_l * self._q

    @property
    def t(self) -> float:
        """Simulated time (s): steps taken times Ts (no accumulated rounding)."""
        return self._n * self._Ts

    @property
    def steps(self) -> int:
        """Number of ``step`` calls since the last reset."""
        return self._n

    @property
    def hysteresis(self) -> MRCModel | None:
        """The hysteresis operator (live object, not a copy)."""
        return self._hyst

    def hysteresis_voltage(self) -> float:
        """Current ``f(Q)`` in V (0 for the linear plant)."""
        return self._hyst.voltage(self._Q) if self._hyst is not None else 0.0

    # ------------------------------------------------------------------ analysis
    def linearized(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """State-space matrices of eq. (10b-d) about the origin
        (:func:`piezoctl_core.plant_model.linear_model`).

        The hysteresis slope at Q = 0 in the virgin state (all elements elastic,
        ``h_p*sum(beta)/area``) is folded into the Q column: ``k2_eff = k2 + dF/dQ``.

        Returns
        -------
        A : ndarray, shape (4, 4)
        B : ndarray, shape (4, 1)
            Input matrix of V (``[0, 0, 0, 1/L]^T``).
        D : ndarray, shape (4, 1)
            Input matrix of F_m (``[0, 1/m, 0, 0]^T``).
        """
        slope = self._hyst.slope_at_origin() if self._hyst is not None else 0.0
        return self._params.linear_model(k2_extra=slope)

    def __repr__(self) -> str:
        return (f"Plant(Ts={self._Ts!r}, substeps={self._substeps}, t={self.t!r}, "
                f"hysteresis={'MRC' if self._hyst is not None else None})")
