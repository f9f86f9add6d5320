"""The ICSMC with reference feedforward (issue 15.3): kind ``icsmc_ff``.

The C law (``pz_icsmc_ff_*`` in ``controller_c/include/pz/pz_icsmc.h``) adds to the ICSMC
feedback the inverse of the nominal model (8) along the reference: the state ``x_d`` and
the voltage ``u_lin`` that make the nominal linear model follow ``r`` exactly, the MRC
estimate for the hysteresis part, and the ICSMC acting on ``x - x_d``. It needs the
reference's first four derivatives; the C does not differentiate. They come from the
reference's description (:func:`piezoctl.laws.ffref.feedforward_reference`: analytic
for a sine, jumps and the start of a sine smoothed over ``[feedforward] smooth_s``),
evaluated at ``k Ts`` for the k-th step since reset: the same numbers on the Python and
the C batch engine (``docs/design.md``).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np
from piezoctl_core.config import Table
from piezoctl_core.plant import PlantParams

from piezoctl.cstruct import pack
from piezoctl.laws.controller import CController, IcsmcParams, StepOutput
from piezoctl.laws.ffref import SMOOTH_S, feedforward_reference, feedforward_series

__all__ = ["IcsmcFf", "IcsmcFfParams"]

_ZERO = (0.0, 0.0, 0.0, 0.0)


@dataclass(frozen=True)
class IcsmcFfParams(IcsmcParams):
    """ICSMC parameters (:class:`piezoctl.laws.controller.IcsmcParams`), the nominal model of
    the feedforward (``pz_icsmc_ff_params_t``: ``model`` fills its ``pz_ff_model_t`` by
    field name, m..R) and the smoothing time of its reference.

    A preset of kind ``icsmc_ff`` has the tables of an ICSMC preset and ``[feedforward]``
    with ``model`` = the plant preset the inverse is taken of (default: the
    ``nominal_plant``; a plant with ``[modes]``: its design model,
    :func:`piezoctl_core.plant_model.residual_design_params`) and ``smooth_s`` [s] (default 0.02,
    :func:`piezoctl.laws.ffref.feedforward_reference`).
    """

    model: PlantParams = field(kw_only=True)
    smooth_s: float = field(default=SMOOTH_S, kw_only=True)

    _kind = "icsmc_ff"
    _c_type = "pz_icsmc_ff_params_t"
    _tables = {**IcsmcParams._tables, "feedforward": dict.fromkeys(("model", "smooth_s"))}

    @classmethod
    def _law_fields(cls, root: Table, nominal: PlantParams) -> dict[str, Any]:
        from piezoctl_core.plant_model import residual_design_params

        ff = root.sub("feedforward", required=False)
        model = (PlantParams.from_preset(ff.preset("model", "plants")) if ff.has("model")
                 else nominal)
        # a beam with higher modes: the one-mode inverse of its design model (mode 1 with
        # the residual modes' static compliance); a one-mode plant is its own
        model = residual_design_params(model)
        return dict(super()._law_fields(root, nominal), model=model,
                    smooth_s=ff.number("smooth_s", SMOOTH_S, nonnegative=True))

    def feedback(self) -> IcsmcParams:
        """The ICSMC parameters alone (the feedback law without the feedforward)."""
        kw = {f.name: getattr(self, f.name) for f in fields(IcsmcParams)}
        return IcsmcParams(**kw)

    def to_c(self, ffi: Any) -> Any:
        """The ``pz_icsmc_ff_params_t *`` for ``ffi`` (:func:`piezoctl.cstruct.pack`)."""
        return pack(ffi, self._c_type, self, icsmc=self.feedback())


class IcsmcFf(CController):
    """The C ICSMC with reference feedforward.

    :meth:`step` follows the feedforward reference of the reference given to
    :meth:`set_reference` at ``k Ts`` for the k-th step since :meth:`reset` (without one:
    ``r`` with derivatives 0, the static inverse); :meth:`step_ff` takes them explicitly.
    ``params`` is an :class:`IcsmcFfParams`; ``precision`` and the error on rejected
    parameters as :class:`piezoctl.laws.controller.CController`.

    Parameters
    ----------
    params : IcsmcFfParams
        The law's parameters (its preset).
    precision : {"f64", "f32"}, optional
        The C library build.
    """

    _kind = "icsmc_ff"
    _params_cls = IcsmcFfParams

    def __init__(self, params: IcsmcFfParams, precision: str = "f64") -> None:
        super().__init__(params, precision)
        self._ref: Any = None
        self._series: np.ndarray | None = None  # the last feedforward_series (read-only)
        self._k = 0
        self._step_fn: Callable[..., Any] = self.lib.pz_icsmc_ff_step

    def set_reference(self, ref: Any) -> None:
        """The reference :meth:`step` follows (None: the ``r`` it is given).

        Parameters
        ----------
        ref : Reference or None
            The experiment's reference; the step counter restarts at 0.
        """
        if ref is not self._ref:
            self._series = None
        self._ref, self._k = ref, 0

    def reset(self) -> None:
        """Integral and hysteresis memory back to the start, step counter to 0."""
        super().reset()
        self._k = 0

    def step(self, x: Sequence[float], r: float) -> StepOutput:
        """One control period for state ``x``. With a bound reference the controller
        follows its ``r_f`` and derivatives at ``k Ts`` (``r_f = r`` except just after a
        jump or the start of a sine); without, ``r`` and derivatives 0.

        Parameters
        ----------
        x : sequence of float
            State ``[q, dq/dt, Q, dQ/dt]`` [m, m/s, C, A].
        r : float
            Reference [m].
        """
        rd: Sequence[float] = _ZERO
        if self._ref is not None:
            rf = feedforward_reference(self._ref, self._k * self.params.Ts,
                                       self.params.smooth_s)
            r, rd = rf[0], rf[1:]
        self._k += 1
        return self.step_ff(x, r, rd)

    def feedforward_series(self, n: int) -> np.ndarray:
        """The feedforward reference (r_f and 4 derivatives) :meth:`step` uses for steps
        0..n-1, for the C batch engine; r_f = NaN rows mean none is bound.

        Parameters
        ----------
        n : int
            Steps.

        Returns
        -------
        ndarray, shape (n, 5) or None
            None when no reference is bound. Read-only: the same reference and ``n`` give
            the same array again (``piezoctl robust`` runs one reference in every corner).
        """
        if self._ref is None:
            return None  # type: ignore[return-value]
        if self._series is None or self._series.shape[0] != n:
            s = feedforward_series(self._ref, n, self.params.Ts, self.params.smooth_s)
            s.flags.writeable = False
            self._series = s
        return self._series

    def step_ff(self, x: Sequence[float], r: float, rd: Sequence[float]) -> StepOutput:
        """One control period with the reference's derivatives ``rd`` (1st to 4th) given.

        Parameters
        ----------
        x : sequence of 4 float
            State ``[q, dq/dt, Q, dQ/dt]``.
        r : float
            Reference [m].
        rd : sequence of 4 float
            Its first four derivatives [m/s^j].

        Returns
        -------
        StepOutput
        """
        i, o = self._in, self._out
        i.x[0], i.x[1], i.x[2], i.x[3] = x[0], x[1], x[2], x[3]
        i.r = r
        i.rd[0], i.rd[1], i.rd[2], i.rd[3] = rd[0], rd[1], rd[2], rd[3]
        self._step_fn(self._inst, i, o)
        return self._output(o)  # through the [filter] stage when the preset has one

    @property
    def feedforward_state(self) -> tuple[list[float], float]:
        """``(x_d, u_lin)`` of the last step (the model inverse's state and voltage)."""
        return [float(v) for v in self._inst.xd], float(self._inst.u_ff)

