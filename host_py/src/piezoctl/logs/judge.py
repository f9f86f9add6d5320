"""A finished run judged with its flags, and the one ``metrics.json`` that says so.

:func:`judge_with_flags` adds the chain's flags (noisy, out of range:
:func:`piezoctl.logs.verdict.log_flags`) to the law's own verdict of a ``sim`` / ``run``;
:func:`metrics_record` assembles what ``metrics.json`` holds (the run's meta and figures,
the command line's overrides, the flags' figures, the verdict), so an engine writes the
file once (:func:`write_metrics`).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

__all__ = ["Interrupted", "flags_line", "judge_with_flags", "metrics_record", "verdict_fields",
           "write_metrics"]


@dataclass(frozen=True)
class Interrupted:
    """The verdict of a run stopped by Ctrl-C, SIGTERM or SIGHUP (:mod:`piezoctl.signals`):
    its log, metrics and plot hold the samples done."""

    reason: str
    exit_code: int
    kind: str = "interrupted"

    def line(self) -> str:
        """``verdict: interrupted (terminated (SIGTERM) at sample k of n)``."""
        return f"verdict: {self.kind} ({self.reason})"


def judge_with_flags(exp: Any, log: Mapping[str, Any], law: Any, *, u_limit: float,
                     driven: bool = False, front_end: str = "host",
                     slew_v_per_s: float = math.inf,
                     not_logged: tuple[str, ...] | list[str] = ()) -> tuple[Any, dict[str, Any]]:
    """The verdict of a finished ``sim`` / ``run``: the law's own (``law``) with the flags
    of :func:`piezoctl.logs.verdict.log_flags` (noisy, out of range; the precedence of
    :data:`piezoctl.logs.verdict.PRECEDENCE`), and the figures for metrics.json (with
    ``flags``: the kinds raised).

    Parameters
    ----------
    exp : Experiment
        The experiment run.
    log : mapping of str to numpy.ndarray
        The run's log.
    law : Verdict
        The law's own verdict.
    u_limit : float
        The law's voltage limit [V] (:class:`piezoctl.setup.Checks`).
    driven : bool, optional
        An open-loop drive: the u noise is not judged.
    front_end : {"host", "target"}, optional
        The front end whose ranges flag ``out of range`` (``--front-end``).
    slew_v_per_s : float, optional
        The amplifier's slew rate [V/s] (inf: none).
    not_logged : sequence of str, optional
        Columns the run does not log (NaN by construction, not judged).

    Notes
    -----
    With ``[learning]`` the u noise's cut-off is at least twice the learning's ``filter``
    (the learned harmonics are in the command by design: a 10 Hz triangle learned up to
    100 Hz has a 1 V harmonic at 90 Hz, which a 100 Hz cut-off counted as 226 mV of noise).
    """
    from piezoctl.logs.verdict import FrontEnd, log_flags, with_flags

    f_ref = float(getattr(exp.reference, "frequency", 0.0) or 0.0)
    lr = getattr(exp, "learning", None)
    if lr:  # the learned correction's harmonics up to [learning] filter are the loop's
        # pace, not noise: the u noise's low-pass cuts at twice that band at least
        f_ref = max(f_ref, 0.2 * float(lr["filter"]))
    fe = FrontEnd.target() if front_end == "target" else FrontEnd.host()
    figs, flags = log_flags(log, exp.Ts, f_ref=f_ref, slew_v_per_s=slew_v_per_s,
                            front_end=fe, judge_noise=not driven, not_logged=not_logged,
                            u_limit=u_limit)
    figs["flags"] = [f.kind for f in flags]
    return with_flags(law, *flags), figs


def flags_line(figs: dict[str, Any]) -> str:
    """``u noise 38.6 mV rms (limit 50 mV), |du| p99 0.13 V; peak tip 10 um, ... (host
    front end ±1000 um, ...)``: the figures behind the noisy / out of range flags.

    Parameters
    ----------
    figs : dict
        The figures of :func:`judge_with_flags`.
    """
    fe = figs["front_end"]

    def um(v: float | None) -> str:
        return "-" if v is None else f"{v * 1e6:.4g}"

    noise = ("u noise not judged (open-loop drive)" if figs["u_noise_V"] is None else
             f"u noise {figs['u_noise_V'] * 1e3:.3f} mV rms (limit "
             f"{figs['u_noise_limit_V'] * 1e3:.4g} mV)")
    slew = figs["slew_limit_V_per_s"]
    return (f"{noise}, |du| p99 {figs['du_p99_V']:.3g} V per sample"
            + (f" (slew {slew * 1e-6:g} V/us)" if slew else "")
            + f"; peak tip {um(figs['peak_tip_m'])} um, charge {um(figs['peak_charge_C'])} uC, "
            f"current {um(figs['peak_current_A'])} uA ({fe['name']} front end "
            f"±{um(fe['tip_m'])} um, ±{um(fe['charge_c'])} uC, ±{um(fe['current_a'])} uA)"
            f"; flags: {', '.join(figs['flags']) or 'none'}")


def verdict_fields(data: dict[str, Any], verdict: Any,
                   figs: dict[str, Any] | None = None) -> dict[str, Any]:
    """``data`` (a metrics.json's content) with the verdict and the flags' figures added.

    Parameters
    ----------
    data : dict
        The metrics.json content so far (updated in place and returned).
    verdict : Verdict or Interrupted or None
        The run's verdict (None: none, e.g. a host run that stopped keeps its exit code).
    figs : dict, optional
        The flags' figures (:func:`judge_with_flags`), None: none judged.
    """
    if figs is not None:  # the flags' figures (noisy, out of range) beside the verdict
        data.update(figs, noisy="noisy" in figs["flags"],
                    out_of_range="out of range" in figs["flags"])
    if verdict is not None:
        data.update(verdict=verdict.kind, verdict_reason=verdict.reason,
                    verdict_exit_code=verdict.exit_code)
    return data


def metrics_record(head: Mapping[str, Any], overrides: Mapping[str, Any] | None,
                   verdict: Any = None, figs: dict[str, Any] | None = None) -> dict[str, Any]:
    """What ``metrics.json`` holds, in its order: ``head`` (the run's meta and metrics),
    ``overrides`` (what ``--set`` changed; None: not recorded), then the flags' figures and
    the verdict (None: not judged). Values pass through JSON as the file would hold them.

    Parameters
    ----------
    head : mapping
        The run's meta and figures.
    overrides : mapping or None
        Dotted key -> value, as ``--set`` gave them.
    verdict : Verdict or Interrupted, optional
        The run's verdict.
    figs : dict, optional
        The flags' figures.
    """
    data = json.loads(json.dumps(dict(head), default=float))
    if overrides is not None:
        data["overrides"] = dict(overrides)
        data = json.loads(json.dumps(data, default=str))
    return verdict_fields(data, verdict, figs)


def write_metrics(path: Path, data: Mapping[str, Any]) -> None:
    """Write ``metrics.json`` (``data`` from :func:`metrics_record`), once.

    Parameters
    ----------
    path : Path
        The file.
    data : mapping
        Its content.
    """
    path.write_text(json.dumps(data, indent=2, default=str) + "\n")
