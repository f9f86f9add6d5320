"""``[controller] kind = "open_loop"``: a zero-output controller (u = 0 V, status 0) for the
uncontrolled cases (Fig. 5, Fig. 15)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from piezoctl_core.config import Table, load_toml

from piezoctl.controller import U_ABS_MAX, StepOutput


@dataclass(frozen=True)
class OpenLoopParams:
    """Parameters of the zero-output controller: its period and the voltage limit."""

    Ts: float
    u_limit: float = U_ABS_MAX
    name: str = "open_loop"
    source: str = ""


class OpenLoop:
    """u = 0 V at every step (the uncontrolled beam; the RL shunt stays closed)."""

    def __init__(self, params: OpenLoopParams) -> None:
        self.params = params

    def reset(self) -> None:
        """Nothing to reset."""

    def step(self, x: Sequence[float], r: float) -> StepOutput:
        """0 V, status 0, whatever the state and reference."""
        return StepOutput(0.0, 0.0, 0.0, 0.0, 0.0, 0)


def factory(path: Path, Ts: float, precision: str, ov: Mapping[str, Any]) -> OpenLoop:
    """The ``open_loop`` kind of :data:`piezoctl.controller.CONTROLLER_KINDS`."""
    root = Table(load_toml(path), path)
    root.reject_unknown(["controller"])
    head = root.sub("controller")
    head.reject_unknown(["kind", "name", "description"])
    return OpenLoop(OpenLoopParams(Ts=Ts, name=head.string("name", Path(path).stem),
                                   source=str(path)))

