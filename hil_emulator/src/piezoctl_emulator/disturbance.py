"""Generalized disturbance force F_m(t) generators, evaluated once per control step.

All generators share ``value(t) -> float`` (N, the generalized force of eq. 8a; the
paper's "100 uN" step is F_m = 1e-5, docs/paper-notes.md section 1) and ``reset()``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any, Protocol

import numpy as np

__all__ = [
    "KINDS",
    "Disturbance",
    "GaussianDisturbance",
    "NoDisturbance",
    "StepDisturbance",
    "make_disturbance",
]


class Disturbance(Protocol):
    """Interface of a disturbance generator."""

    def value(self, t: float) -> float:  # pragma: no cover - protocol
        """Generalized force at time ``t`` (s)."""
        ...

    def reset(self) -> None:  # pragma: no cover - protocol
        """Restart from the beginning (same sequence for the same seed)."""
        ...


def _finite(name: str, value: Any, *, nonneg: bool = False, positive: bool = False) -> float:
    ok = not isinstance(value, bool) and isinstance(value, (int, float, np.floating, np.integer))
    v = float(value) if ok else math.nan
    if not math.isfinite(v) or (nonneg and v < 0.0) or (positive and v <= 0.0):
        what = ("a positive finite number" if positive else
                "a finite number >= 0" if nonneg else "a finite number")
        raise ValueError(f"disturbance field {name!r}: must be {what}, got {value!r}")
    return v


class NoDisturbance:
    """F_m = 0 always."""

    def value(self, t: float) -> float:
        """Return 0.0."""
        return 0.0

    def reset(self) -> None:
        """Nothing to reset."""

    def __repr__(self) -> str:
        return "NoDisturbance()"


class StepDisturbance:
    """F_m = amplitude for t >= t0, else 0.

    Parameters
    ----------
    t0 : float
        Step time (s).
    amplitude : float
        Generalized force after the step (N).
    """

    def __init__(self, t0: float, amplitude: float) -> None:
        self.t0 = _finite("t0", t0)
        self.amplitude = _finite("amplitude", amplitude)

    def value(self, t: float) -> float:
        """Return ``amplitude`` if ``t >= t0`` else 0."""
        # tiny tolerance so that t = n*Ts landing a rounding error below t0 still steps
        return self.amplitude if t >= self.t0 - 1e-12 else 0.0

    def reset(self) -> None:
        """Stateless."""

    def __repr__(self) -> str:
        return f"StepDisturbance(t0={self.t0!r}, amplitude={self.amplitude!r})"


class GaussianDisturbance:
    """Zero-mean white Gaussian force, piecewise constant over intervals of ``hold``.

    Sample ``n`` (the n-th normal draw of ``numpy.random.Generator(PCG64(seed))``)
    is held on ``t0 + n*hold <= t < t0 + (n+1)*hold``; before ``t0`` the value is 0.
    The sequence is indexed by time, not by call count: asking twice for the same
    ``t`` gives the same value, and with ``hold = Ts`` and one call per control step
    (the intended use) each call gets the next fresh sample.  Deterministic for a
    given ``seed``.

    Parameters
    ----------
    std : float
        Standard deviation (N), >= 0.
    seed : int
        Seed of the PCG64 generator.
    t0 : float, optional
        Start time (s), default 0.
    hold : float
        Hold interval (s), normally the control period Ts.
    """

    _CHUNK = 4096  # draws generated at a time (vectorized, cached)

    def __init__(self, std: float, seed: int, t0: float = 0.0, *, hold: float) -> None:
        self.std = _finite("std", std, nonneg=True)
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise ValueError(f"disturbance field 'seed': must be an integer >= 0, got {seed!r}")
        self.seed = int(seed)
        self.t0 = _finite("t0", t0)
        self.hold = _finite("hold", hold, positive=True)
        self.reset()

    def reset(self) -> None:
        """Restart the sequence from sample 0."""
        self._rng = np.random.Generator(np.random.PCG64(self.seed))
        self._samples = np.empty(0)

    def value(self, t: float) -> float:
        """Return the sample held at time ``t`` (0 before ``t0``)."""
        if t < self.t0 - 1e-12:
            return 0.0
        # +1e-9 of a hold so t = t0 + n*hold computed with rounding maps to n
        n = math.floor((t - self.t0) / self.hold + 1e-9)
        n = max(n, 0)
        if n >= self._samples.size:
            need = n + 1 - self._samples.size
            # grow geometrically so a long run costs O(n) in total
            extra = self._rng.standard_normal(max(need, self._samples.size, self._CHUNK))
            self._samples = np.concatenate((self._samples, extra))
        return self.std * float(self._samples[n])

    def __repr__(self) -> str:
        return (f"GaussianDisturbance(std={self.std!r}, seed={self.seed!r}, "
                f"t0={self.t0!r}, hold={self.hold!r})")


#: Allowed ``kind`` values and the fields each accepts (required, optional).
KINDS: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    "none": ((), ()),
    "step": (("t0", "amplitude"), ()),
    "gaussian": (("std", "seed"), ("t0", "hold")),
}


def make_disturbance(spec: Mapping[str, Any] | None, Ts: float) -> Disturbance:
    """Build a disturbance from a dict such as ``{"kind": "step", "t0": 2.5, "amplitude": 1e-5}``.

    Parameters
    ----------
    spec : mapping or None
        ``{"kind": "none"}``, ``{"kind": "step", "t0", "amplitude"}`` or
        ``{"kind": "gaussian", "std", "seed"[, "t0"][, "hold"]}``.  None means none.
    Ts : float
        Control period; the default ``hold`` of a Gaussian disturbance.

    Raises
    ------
    ValueError
        Unknown kind, missing or unknown field, or an invalid value; the message
        names the field and the allowed values.
    """
    if spec is None:
        return NoDisturbance()
    if not isinstance(spec, Mapping):
        raise ValueError(f"disturbance spec must be a table/dict, got {spec!r}")  # noqa: TRY004 - config error
    kind = spec.get("kind")
    if kind not in KINDS:
        raise ValueError(f"disturbance field 'kind': must be one of "
                         f"{', '.join(repr(k) for k in KINDS)}, got {kind!r}")
    required, optional = KINDS[kind]
    allowed = {"kind", *required, *optional}
    unknown = sorted(set(spec) - allowed)
    if unknown:
        raise ValueError(f"disturbance kind {kind!r}: unknown field {unknown[0]!r}; "
                         f"allowed fields: {', '.join(sorted(allowed))}")
    for f in required:
        if f not in spec:
            raise ValueError(f"disturbance kind {kind!r}: missing field {f!r} "
                             f"(required: {', '.join(required)})")
    if kind == "none":
        return NoDisturbance()
    if kind == "step":
        return StepDisturbance(spec["t0"], spec["amplitude"])
    return GaussianDisturbance(spec["std"], spec["seed"], spec.get("t0", 0.0),
                               hold=spec.get("hold", Ts))
