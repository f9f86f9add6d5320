"""Maxwell resistive capacitor (MRC) hysteresis, eq. (3) of the paper.

The MRC model is a parallel connection of elasto-slide elements (the electrical
analogy of springs in series with Coulomb sliders, Fig. 2).  Element ``i`` has a
stiffness ``beta[i]`` (V*m/C), a slip field ``e_rc[i]`` (V/m) and a slider position
``D_b[i]`` (C/m^2).  With ``d = D - D_b[i]`` its field is (eq. 3b)::

    E_i = beta_i * (1 + gamma*d) * d        while |E_i| < e_rc_i
    E_i = +/- e_rc_i                        otherwise; D_b[i] follows D

and the hysteretic voltage of the patch is ``f(Q) = h_p * sum_i E_i`` with the
electrical displacement ``D = Q / (w_p * l_p)`` (docs/paper-notes.md section 3: electrode
area, not eq. A.11's h_p*l_p).

Implementation note
-------------------
On the monotone branch of ``beta*(1+gamma*d)*d`` the condition ``|E_i| < e_rc_i`` is
equivalent to ``d_minus_i < d < d_plus_i`` where ``d_plus/minus`` are the slip
displacements (roots of ``beta*gamma*d**2 + beta*d - c = 0`` for ``c = +/-e_rc``,
taken with the numerically stable form ``d = 2c/(beta + sqrt(beta**2 + 4*beta*gamma*c))``).
Precomputing them once makes an evaluation a clip plus a polynomial, with no square
root per call, and also treats a step that jumps past the parabola's vertex as a slip
in the direction of motion (sgn(dD/dt) in eq. 3b) instead of a spurious elastic state.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

__all__ = ["MAX_ELEMENTS", "MRCModel"]

#: Upper bound on the number of elements (keeps a call cheap; Table 1 has 5).
MAX_ELEMENTS = 8


def _positive_finite(name: str, value: Any) -> float:
    """Return ``value`` as float or raise ValueError naming ``name``."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: must be a positive finite number, got {value!r}") from None
    if not (math.isfinite(v) and v > 0.0):
        raise ValueError(f"{name}: must be a positive finite number, got {value!r}")
    return v


class MRCModel:
    """Maxwell resistive capacitor hysteresis operator ``f(Q)`` in volts.

    Parameters
    ----------
    beta : sequence of float
        Element stiffnesses beta_33^T(i) in V*m/C, each > 0 and finite.
    e_rc : sequence of float
        Element slip fields in V/m, each > 0; ``math.inf`` makes a linear element.
    gamma : float
        Reversible-nonlinearity coefficient of eq. (3b) in m^2/C (0 allowed).  Every
        finite element must satisfy ``4*|gamma|*e_rc <= beta`` so that the slip
        field is reachable on the monotone branch of the element law.
    h_p : float
        Patch thickness in m (converts field to voltage).
    area : float
        Electrode area ``w_p * l_p`` in m^2 (converts charge to D).

    Raises
    ------
    ValueError
        On an invalid parameter; the message names the parameter and the value.

    Notes
    -----
    ``voltage`` is pure (RK4 stages call it with the slider memory frozen);
    ``update`` evaluates and commits the slider positions.
    """

    __slots__ = (
        "_area",
        "_beta",
        "_db",
        "_e_rc",
        "_elems",
        "_gamma",
        "_h_p",
        "_inv_area",
        "_n",
    )

    def __init__(self, beta: Sequence[float], e_rc: Sequence[float], gamma: float,
                 h_p: float, area: float) -> None:
        for pname, seq in (("beta", beta), ("e_rc", e_rc)):
            if isinstance(seq, (str, bytes)) or not hasattr(seq, "__len__"):
                raise ValueError(f"{pname}: must be a sequence of numbers, got {seq!r}")
        beta = list(beta)
        e_rc = list(e_rc)
        n = len(beta)
        if n == 0 or n > MAX_ELEMENTS:
            raise ValueError(f"beta: must have 1..{MAX_ELEMENTS} elements, got {n}")
        if len(e_rc) != n:
            raise ValueError(f"e_rc: must have as many elements as beta ({n}), got {len(e_rc)}")
        b = [_positive_finite(f"beta[{i}]", v) for i, v in enumerate(beta)]
        e: list[float] = []
        for i, v in enumerate(e_rc):
            try:
                fv = float(v)
            except (TypeError, ValueError):
                raise ValueError(f"e_rc[{i}]: must be > 0 or inf, got {v!r}") from None
            if not (fv > 0.0):  # also rejects NaN
                raise ValueError(f"e_rc[{i}]: must be > 0 or inf, got {v!r}")
            e.append(fv)
        try:
            g = float(gamma)
        except (TypeError, ValueError):
            raise ValueError(f"gamma: must be a finite number, got {gamma!r}") from None
        if not math.isfinite(g):
            raise ValueError(f"gamma: must be a finite number, got {gamma!r}")
        for i in range(n):
            if math.isfinite(e[i]) and 4.0 * abs(g) * e[i] > b[i]:
                raise ValueError(
                    f"gamma: too large for element {i}, got {gamma!r}: need 4*|gamma|*e_rc[{i}] "
                    f"<= beta[{i}] ({4.0 * abs(g) * e[i]:.6g} > {b[i]:.6g}), otherwise "
                    f"the slip field is never reached")
        self._h_p = _positive_finite("h_p", h_p)
        self._area = _positive_finite("area", area)
        self._inv_area = 1.0 / self._area
        self._beta = tuple(b)
        self._e_rc = tuple(e)
        self._gamma = g
        self._n = n
        elems = []
        for bi, ei in zip(b, e):
            if math.isinf(ei):
                dp, dn = math.inf, -math.inf
            else:
                # stable roots of beta*gamma*d^2 + beta*d - c = 0 for c = +e, -e
                dp = 2.0 * ei / (bi + math.sqrt(max(bi * bi + 4.0 * bi * g * ei, 0.0)))
                dn = -2.0 * ei / (bi + math.sqrt(max(bi * bi - 4.0 * bi * g * ei, 0.0)))
            # (beta, beta*gamma, d_plus, d_minus, E at d_plus, E at d_minus)
            elems.append((bi, bi * g, dp, dn, ei, -ei))
        self._elems = tuple(elems)
        self._db = [0.0] * n

    # ------------------------------------------------------------------ factory
    @classmethod
    def from_preset(cls, hysteresis: Mapping[str, Any],
                    patch: Mapping[str, Any]) -> MRCModel:
        """Build from a hysteresis table and a patch table (TOML-style dicts).

        Parameters
        ----------
        hysteresis : mapping
            Keys ``beta`` (list), ``e_rc`` (list; ``inf`` or the string ``"inf"``
            for a linear element) and optional ``gamma`` (default 0).
        patch : mapping
            Keys ``h_p``, ``w_p``, ``l_p`` (m); the electrode area is ``w_p*l_p``.

        Returns
        -------
        MRCModel
        """
        for key in ("beta", "e_rc"):
            if key not in hysteresis:
                raise ValueError(f"{key}: missing field in hysteresis table")
        for key in ("h_p", "w_p", "l_p"):
            if key not in patch:
                raise ValueError(f"{key}: missing field in patch table")
        w_p = _positive_finite("w_p", patch["w_p"])
        l_p = _positive_finite("l_p", patch["l_p"])
        return cls(beta=hysteresis["beta"], e_rc=hysteresis["e_rc"],
                   gamma=hysteresis.get("gamma", 0.0), h_p=patch["h_p"], area=w_p * l_p)

    # ------------------------------------------------------------------ evaluation
    def voltage(self, Q: float) -> float:
        """Hysteretic voltage f(Q) in V with the current slider memory (no state change).

        Parameters
        ----------
        Q : float
            Patch charge in C.

        Returns
        -------
        float
            ``h_p * sum_i E_i``.
        """
        D = Q * self._inv_area
        s = 0.0
        for (b, bg, dp, dn, ep, en), db in zip(self._elems, self._db):
            d = D - db
            if d >= dp:
                s += ep
            elif d <= dn:
                s += en
            else:
                s += d * (b + bg * d)
        return self._h_p * s

    def update(self, Q: float) -> float:
        """Evaluate f(Q) and commit the slider positions.

        Parameters
        ----------
        Q : float
            Patch charge in C.  A NaN leaves the memory untouched (and returns NaN).

        Returns
        -------
        float
            The voltage after the update, in V.
        """
        D = Q * self._inv_area
        s = 0.0
        db_list = self._db
        for i, (b, bg, dp, dn, ep, en) in enumerate(self._elems):
            d = D - db_list[i]
            if d >= dp:
                db_list[i] = D - dp  # slider dragged along: d stays at the slip value
                s += ep
            elif d <= dn:
                db_list[i] = D - dn
                s += en
            else:
                s += d * (b + bg * d)
        return self._h_p * s

    def reset(self) -> None:
        """Return to the virgin state (all slider positions 0)."""
        self._db = [0.0] * self._n

    def copy(self) -> MRCModel:
        """Independent copy including the current slider memory."""
        new = object.__new__(MRCModel)
        for name in self.__slots__:
            setattr(new, name, getattr(self, name))
        new._db = list(self._db)
        return new

    # ------------------------------------------------------------------ inspection
    @property
    def n_elements(self) -> int:
        """Number of elasto-slide elements."""
        return self._n

    @property
    def beta(self) -> tuple[float, ...]:
        """Element stiffnesses (V*m/C)."""
        return self._beta

    @property
    def e_rc(self) -> tuple[float, ...]:
        """Element slip fields (V/m); inf for linear elements."""
        return self._e_rc

    @property
    def gamma(self) -> float:
        """Reversible-nonlinearity coefficient (m^2/C)."""
        return self._gamma

    @property
    def h_p(self) -> float:
        """Patch thickness (m)."""
        return self._h_p

    @property
    def area(self) -> float:
        """Electrode area w_p*l_p (m^2)."""
        return self._area

    @property
    def slider_positions(self) -> tuple[float, ...]:
        """Current slider positions D_b[i] (C/m^2)."""
        return tuple(self._db)

    def slope_at_origin(self) -> float:
        """dF/dQ at Q = 0 in the virgin state, in V/C: ``h_p*sum(beta)/area``.

        This is the hysteresis' contribution to the effective inverse capacitance
        of the linearized plant (k2_eff = k2 + slope).
        """
        return self._h_p * sum(self._beta) * self._inv_area

    def saturation_voltage(self) -> float:
        """Sum of the slip voltages ``h_p*sum(e_rc)`` of the finite elements (V)."""
        return self._h_p * sum(e for e in self._e_rc if math.isfinite(e))

    def __repr__(self) -> str:
        return (f"MRCModel(beta={list(self._beta)!r}, e_rc={list(self._e_rc)!r}, "
                f"gamma={self._gamma!r}, h_p={self._h_p!r}, area={self._area!r})")
