"""What the host connects to: the bench's rate, clock mode and protocol version, read over
the link before sample 0 and checked against the run.

:func:`query_bench` sends ``ParamGet`` for ``PROTOCOL_VERSION``, ``SAMPLE_RATE`` and
``CLOCK_MODE`` (addressed to the DAQ, the node that sets the sample clock) and waits for the
three ``ParamValue`` answers; :func:`check_bench` refuses a mismatch with one line:

* another protocol version, no answer, or a bench that does not serve one of the three:
  a link/protocol error (exit 3);
* the bench samples at another rate than the experiment, or runs another clock than
  ``--clock``: a configuration error (exit 2).

The plant, the disturbance and x0 of a run over a wire are the bench's (an emulator's
own experiment, or the hardware), not the host's experiment file's: :func:`bench_summary`
says so in the metrics.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

from piezoctl.errors import PiezoctlError
from piezoctl.exitcodes import EXIT_CONFIG, EXIT_LINK

__all__ = ["BENCH_PARAMS", "BenchInfo", "BenchMismatch", "bench_summary", "check_bench",
           "query_bench"]

#: The parameters read at connect, in the order they are checked.
BENCH_PARAMS = ("PROTOCOL_VERSION", "SAMPLE_RATE", "CLOCK_MODE")
#: CLOCK_MODE values (config/protocol/piezoctl_protocol.toml).
CLOCK_MODES = {0: "lockstep", 1: "realtime"}
#: Seq of the first ParamGet of the check (the answers carry it back).
_SEQ0 = 0xC000


class BenchMismatch(PiezoctlError, ValueError):
    """The bench is not what the run needs; ``exit_code`` is 2 (rate, clock) or 3 (link,
    protocol), the message one line.

    Parameters
    ----------
    exit_code : int
        2 (a configuration mismatch) or 3 (a link/protocol one).
    message : str
        What differs, one line.
    """

    def __init__(self, exit_code: int, message: str) -> None:
        super().__init__(message)
        self.exit_code = exit_code


@dataclass(frozen=True)
class BenchInfo:
    """What the bench said at connect.

    Attributes
    ----------
    sample_rate_hz : float
    clock : str
        ``"lockstep"`` or ``"realtime"``.
    protocol_version : int
    """

    sample_rate_hz: float
    clock: str
    protocol_version: int


def query_bench(transport: Any, timeout: float = 1.0) -> BenchInfo:
    """Read :data:`BENCH_PARAMS` from the bench behind ``transport``.

    Measurements that arrive meanwhile (a bench that already streams) are discarded.

    Parameters
    ----------
    transport : piezoctl.link.transport.Transport
    timeout : float
        Seconds to wait for all three answers.

    Returns
    -------
    BenchInfo

    Raises
    ------
    BenchMismatch
        (exit 3) No answer in time, or a bench that does not serve a parameter.
    piezoctl.link.transport.LinkError
        The link failed (or the bench refused the connection: BUSY).
    """
    from piezoctl_core.protocol import load_protocol

    proto = load_protocol()
    pid = {p.name: p.id for p in proto.params}
    err = {e.code: e.name for e in proto.errors}
    seqs = {name: (_SEQ0 + i) & 0xFFFF for i, name in enumerate(BENCH_PARAMS)}
    for name in BENCH_PARAMS:
        transport.send("ParamGet", {"target": proto.nodes["daq"], "param": pid[name]},
                       seqs[name])
    got: dict[str, float] = {}
    deadline = time.monotonic() + timeout
    while True:
        for msg, seq, fields in list(transport.replies):
            for name in BENCH_PARAMS:
                # the low 8 bits: CAN frames carry seq mod 256
                if msg == "ParamValue" and (seq - seqs[name]) & 0xFF == 0 and \
                        int(fields["param"]) == pid[name]:
                    result = int(fields["result"])
                    if result != 0:
                        raise BenchMismatch(EXIT_LINK, f"the bench on {transport.name} does "
                                            f"not serve {name} (ParamValue result "
                                            f"{err.get(result, result)}): it is not a bench "
                                            f"of protocol version {proto.version}")
                    got[name] = float(fields["value"])
        if len(got) == len(BENCH_PARAMS):
            break
        remaining = deadline - time.monotonic()
        if remaining <= 0:
            missing = ", ".join(n for n in BENCH_PARAMS if n not in got)
            raise BenchMismatch(EXIT_LINK, f"the bench on {transport.name} did not answer "
                                f"ParamGet {missing} within {timeout:g} s (a piezoctl bench "
                                "answers it at connect)")
        transport.read_measurement(min(remaining, 0.05))
    transport.replies[:] = [r for r in transport.replies
                            if not (r[0] == "ParamValue" and int(r[2]["param"]) in
                                    {pid[n] for n in BENCH_PARAMS})]
    mode = int(got["CLOCK_MODE"])
    if mode not in CLOCK_MODES or mode != got["CLOCK_MODE"]:
        raise BenchMismatch(EXIT_LINK, f"the bench on {transport.name} reports CLOCK_MODE "
                            f"{got['CLOCK_MODE']:g} (0 lockstep, 1 realtime)")
    return BenchInfo(got["SAMPLE_RATE"], CLOCK_MODES[mode], int(got["PROTOCOL_VERSION"]))


def check_bench(info: BenchInfo, rate_hz: float, clock: str, link: str,
                experiment: str = "") -> None:
    """Refuse a bench that does not fit the run (see the module docstring).

    Parameters
    ----------
    info : BenchInfo
    rate_hz : float
        The experiment's rate.
    clock : str
        The host's ``--clock``.
    link : str
        The transport's name (for the message).
    experiment : str
        The experiment's name (for the message).

    Raises
    ------
    BenchMismatch
    """
    from piezoctl_core.protocol import load_protocol

    ours = load_protocol().version
    if info.protocol_version != ours:
        raise BenchMismatch(EXIT_LINK, f"the bench on {link} speaks protocol version "
                            f"{info.protocol_version}, this host {ours}")
    if abs(info.sample_rate_hz - rate_hz) > 1e-6 * max(rate_hz, 1.0):
        exp = f" {experiment}" if experiment else ""
        raise BenchMismatch(EXIT_CONFIG, f"the bench on {link} samples at "
                            f"{info.sample_rate_hz:g} Hz, the experiment{exp} runs at "
                            f"{rate_hz:g} Hz: use --rate {info.sample_rate_hz:g} (or "
                            f"rate_hz = {info.sample_rate_hz:g}), or restart the bench at "
                            f"{rate_hz:g} Hz")
    if info.clock != clock:
        raise BenchMismatch(EXIT_CONFIG, f"--clock {clock}, but the bench on {link} runs "
                            f"{'in lockstep' if info.clock == 'lockstep' else 'in real time'}"
                            f": use --clock {info.clock}, or restart the bench with --clock "
                            f"{clock}")


def bench_summary(info: BenchInfo | None, inproc: bool) -> dict[str, Any]:
    """The ``bench`` entry of ``metrics.json``: what came from the bench.

    Parameters
    ----------
    info : BenchInfo or None
        What the bench said at connect (None: not asked).
    inproc : bool
        The bench was built in this process from the run's own experiment.

    Returns
    -------
    dict
        ``sample_rate_hz``, ``clock``, ``protocol_version`` (read at connect) and
        ``plant_disturbance_x0``: whose they are.
    """
    out: dict[str, Any] = {}
    if info is not None:
        out.update(sample_rate_hz=info.sample_rate_hz, clock=info.clock,
                   protocol_version=info.protocol_version, read_at_connect=True)
    out["plant_disturbance_x0"] = (
        "the experiment's (an inproc bench is built from it)" if inproc else
        "the bench's own (its experiment or the hardware), not the experiment file's")
    return out
