"""``[controller] kind = "open_loop"``: a zero-output controller (u = 0 V, status 0) for the
uncontrolled cases (Fig. 5, Fig. 15), or, with a ``[controller.drive]`` table, an open-loop
voltage drive u(k Ts) = w(k Ts) (an excitation :class:`piezoctl_core.waveform.Waveform`:
chirp, multisine, prbs, triangle, csv; its peak must fit the ±80 V limit) for
identification.  Both engines run it: the C batch loop takes the waveform precomputed
(:func:`piezoctl.engines.batch.drive_series`) and clips it as :meth:`OpenLoop.step` does."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from piezoctl_core.config import Table, load_toml
from piezoctl_core.waveform import Waveform

from piezoctl.laws.controller import U_ABS_MAX, StepOutput


@dataclass(frozen=True)
class OpenLoopParams:
    """Parameters of the zero-output controller: its period and the voltage limit."""

    Ts: float
    u_limit: float = U_ABS_MAX
    name: str = "open_loop"
    source: str = ""
    drive: Waveform | None = None


class OpenLoop:
    """u = 0 V at every step (the uncontrolled beam; the RL shunt stays closed), or the
    drive waveform at the step's time k Ts, clipped to ±u_limit."""

    def __init__(self, params: OpenLoopParams) -> None:
        self.params = params
        self._k = 0

    @property
    def driven(self) -> bool:
        """True when the controller outputs a drive waveform (not u = 0)."""
        return self.params.drive is not None

    def reset(self) -> None:
        """Back to step 0 of the drive waveform."""
        self._k = 0

    def step(self, x: Sequence[float], r: float) -> StepOutput:
        """The drive at k Ts (0 V without one), status 0, whatever the state and reference.

        Parameters
        ----------
        x : sequence of float
            State ``[q, dq/dt, Q, dQ/dt]`` [m, m/s, C, A].
        r : float
            Reference [m].
        """
        out = self.at(self._k)
        self._k += 1
        return out

    def at(self, k: int) -> StepOutput:
        """The output for sample ``k`` (the drive at k Ts, clipped; 0 V without a drive).

        The host loop plays sample k with it, also the newest sample after a real-time
        gap (the drive keeps its time base; :meth:`step` counts calls)."""
        w = self.params.drive
        if w is None:
            return StepOutput(0.0, 0.0, 0.0, 0.0, 0.0, 0)
        u_unsat = w(k * self.params.Ts)
        lim = self.params.u_limit
        return StepOutput(min(max(u_unsat, -lim), lim), u_unsat, 0.0, 0.0, 0.0, 0)


def factory(path: Path, Ts: float, precision: str, ov: Mapping[str, Any]) -> OpenLoop:
    """The ``open_loop`` kind of :data:`piezoctl.laws.controller.CONTROLLER_KINDS`.

    Parameters
    ----------
    path : Path
        The controller TOML file.
    Ts : float
        Control period [s].
    precision : {"f64", "f32"}
        The C library build.
    ov : mapping
        The experiment's ``controller_overrides`` (``controller.drive.*``, ``u_limit``).
    """
    root = Table(load_toml(path), path)
    root.reject_unknown(["controller"])
    head = root.sub("controller")
    head.reject_unknown(["kind", "name", "description", "drive"])
    drive_ov = ov.get("drive")  # experiment.controller_overrides.drive / --set controller.drive.*
    if drive_ov is not None and not head.has("drive"):
        raise head.error("drive", "--set controller.drive.* (experiment.controller_overrides"
                                  ".drive) changes the drive, but this controller has no "
                                  "[controller.drive] table")
    drive = None
    if head.has("drive"):
        table = head.sub("drive")
        if drive_ov:  # the overridden fields are validated as the file's own
            table = Table({**table.data, **drive_ov}, table.path, table.prefix)
        drive = Waveform.from_table(table, U_ABS_MAX, "V")
    return OpenLoop(OpenLoopParams(Ts=Ts, u_limit=float(ov.get("u_limit", U_ABS_MAX)),
                                   name=head.string("name", Path(path).stem),
                                   source=str(path), drive=drive))

