"""The parameter box of Section 4.2 (:class:`Uncertainty`) and the interval arithmetic
that bounds over it (:class:`Interval`).
"""

from __future__ import annotations

from dataclasses import dataclass, fields

from piezoctl_core.plant import PlantParams

_UNCERTAIN = ("m", "g", "k", "k1", "k2", "k3", "L", "R")


@dataclass(frozen=True)
class Uncertainty:
    """Relative bounds of the parameter box (Section 4.2: +-10 %, hysteresis +-20 %).

    Each plant parameter ``p`` ranges over ``[p (1 - r), p (1 + r)]`` (for the negative
    k1, k3 the magnitude varies, the sign is kept). ``hysteresis`` is the relative
    bound on the Table 1 MRC parameters; it does not enter the tables' bounds (sup beta
    follows from the disturbance alone), but it is carried for a ``delta_f_max``
    estimate by the caller.
    """

    m: float = 0.10
    g: float = 0.10
    k: float = 0.10
    k1: float = 0.10
    k2: float = 0.10
    k3: float = 0.10
    L: float = 0.10
    R: float = 0.10
    hysteresis: float = 0.20

    def __post_init__(self) -> None:
        for f in fields(self):
            r = getattr(self, f.name)
            if not (0.0 <= r < 1.0):
                raise ValueError(f"Uncertainty.{f.name} must be in [0, 1), got {r!r}")

    @classmethod
    def uniform(cls, rel: float, hysteresis: float = 0.20) -> Uncertainty:
        """The same relative bound on all eight plant parameters.

        Parameters
        ----------
        rel : float
            Relative bound of the eight plant coefficients (0.1: +-10 %).
        hysteresis : float, optional
            Relative bound of the hysteresis parameters.
        """
        return cls(**{name: rel for name in _UNCERTAIN}, hysteresis=hysteresis)


@dataclass(frozen=True)
class Interval:
    """A closed real interval ``[lo, hi]`` with the arithmetic of interval analysis."""

    lo: float
    hi: float

    def __post_init__(self) -> None:
        if not self.lo <= self.hi:
            raise ValueError(f"empty interval [{self.lo}, {self.hi}]")

    @staticmethod
    def around(nominal: float, rel: float) -> Interval:
        """``nominal * (1 -+ rel)`` as an interval (ordered for negative values).

        Parameters
        ----------
        nominal : float
            The nominal value.
        rel : float
            Relative half-width (0.1: +-10 %).
        """
        a, b = nominal * (1.0 - rel), nominal * (1.0 + rel)
        return Interval(min(a, b), max(a, b))

    @property
    def mid(self) -> float:
        """The midpoint."""
        return 0.5 * (self.lo + self.hi)

    @staticmethod
    def _of(x: Interval | float) -> Interval:
        return x if isinstance(x, Interval) else Interval(float(x), float(x))

    def __add__(self, o: Interval | float) -> Interval:
        o = self._of(o)
        return Interval(self.lo + o.lo, self.hi + o.hi)

    __radd__ = __add__

    def __neg__(self) -> Interval:
        return Interval(-self.hi, -self.lo)

    def __sub__(self, o: Interval | float) -> Interval:
        return self + (-self._of(o))

    def __rsub__(self, o: Interval | float) -> Interval:
        return self._of(o) - self

    def __mul__(self, o: Interval | float) -> Interval:
        o = self._of(o)
        p = (self.lo * o.lo, self.lo * o.hi, self.hi * o.lo, self.hi * o.hi)
        return Interval(min(p), max(p))

    __rmul__ = __mul__

    def __truediv__(self, o: Interval | float) -> Interval:
        o = self._of(o)
        if o.lo <= 0.0 <= o.hi:
            raise ZeroDivisionError(f"interval division by {o} containing 0")
        return self * Interval(1.0 / o.hi, 1.0 / o.lo)

    def __rtruediv__(self, o: Interval | float) -> Interval:
        return self._of(o) / self


class _Box:
    """Plant parameters as Intervals (attribute access like :class:`PlantParams`)."""

    def __init__(self, plant: PlantParams, unc: Uncertainty) -> None:
        for name in _UNCERTAIN:
            setattr(self, name, Interval.around(getattr(plant, name), getattr(unc, name)))
        self.phi_l = plant.phi_l  # geometry: not uncertain in Section 4.2
