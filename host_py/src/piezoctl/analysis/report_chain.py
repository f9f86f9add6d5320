"""``piezoctl report --bench B --observer O``: the case studies again through the chain
(:class:`ChainSpec`: the bench's devices, the observer, the front end), each claim's second
verdict, the table of both verdicts and the words explaining a change
(:func:`explain_change`); the outcomes :mod:`piezoctl.analysis.report` collects
(:class:`CaseOutcome`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from piezoctl.analysis.casestudies import CaseStudy, ClaimResult
from piezoctl.analysis.report_progress import ProgressBar

__all__ = ["CaseOutcome", "ChainOutcome", "ChainSpec", "chain_claims_table", "explain_change",
           "run_case_chain", "run_verdict_with_flags"]


@dataclass(frozen=True)
class ChainSpec:
    """The chain the report runs every case study through as well (``report --bench B
    --observer O``): the bench's devices (:class:`~piezoctl_emulator.devices.DeviceConfig`),
    the observer, and the front end whose ranges the runs' flags judge (both columns are
    judged against it, so a change is the chain's alone)."""

    bench: str
    devices: Any
    observer: str
    front_end: Any

    @classmethod
    def make(cls, bench: str = "realistic", observer: str = "paper_kalman",
             seed: int | None = None) -> ChainSpec:
        """From the ``--bench``, ``--observer`` and ``--seed`` spellings (the target board's
        front end, as ``robust --bench``).

        Parameters
        ----------
        bench : str, optional
            ``--bench``: ``ideal``, ``realistic`` or a ``[bench]`` FILE.toml.
        observer : str, optional
            ``--observer`` preset.
        seed : int, optional
            ``--seed`` of the devices' noise.
        """
        from piezoctl_emulator.options import device_config

        from piezoctl.logs.verdict import FrontEnd

        return cls(bench, device_config(bench, seed), observer, FrontEnd.target())

    def label(self) -> str:
        """``bench realistic (seed 0), observer paper_kalman``."""
        return f"bench {self.bench} (seed {self.devices.seed}), observer {self.observer}"


@dataclass
class ChainOutcome:
    """A case study run through the chain: its claims evaluated on those runs (None with a
    ``note`` when it has no runs to put through it), the runs' metrics and verdicts."""

    claims: list[ClaimResult] | None
    run_metrics: dict[str, dict[str, Any]] = field(default_factory=dict)
    run_verdicts: dict[str, Any] = field(default_factory=dict)
    note: str = ""


@dataclass
class CaseOutcome:
    """One case study's result: its claims, its figure, the runs' metrics (with a chain:
    the runs' verdicts, and the same through the chain)."""

    case: CaseStudy
    claims: list[ClaimResult]
    figure: Path | None
    run_metrics: dict[str, dict[str, Any]] = field(default_factory=dict)
    wall_s: float = 0.0
    run_verdicts: dict[str, Any] = field(default_factory=dict)
    chain: ChainOutcome | None = None


def run_verdict_with_flags(res: Any, chain: ChainSpec, through: bool = False
                           ) -> tuple[Any, dict[str, Any]]:
    """A run's verdict (:func:`piezoctl.logs.verdict.sim_verdict`) with the flags of
    :func:`piezoctl.logs.verdict.log_flags` against ``chain``'s front end (and, for a run
    through the chain, its amplifier's slew rate), as ``sim`` and ``run`` give it; and the
    flags' figures.

    Parameters
    ----------
    res : RunResult
        The run.
    chain : ChainSpec
        The front end (and bench) judged against.
    through : bool, optional
        The run went through the chain (its amplifier's slew rate applies).
    """
    import math as _m

    from piezoctl.engines.sim import build_controller
    from piezoctl.logs.verdict import log_flags, sim_verdict, with_flags

    exp = res.experiment
    ctrl = build_controller(exp)
    u_limit = float(ctrl.params.u_limit)
    driven = bool(getattr(ctrl, "driven", False))
    f_ref = float(getattr(exp.reference, "frequency", 0.0) or 0.0)
    figs, flags = log_flags(res.log, exp.Ts, f_ref=f_ref, front_end=chain.front_end,
                            slew_v_per_s=chain.devices.amp_slew_v_per_s if through else _m.inf,
                            judge_noise=not driven, u_limit=u_limit)
    return with_flags(sim_verdict(res.log, u_limit), *flags), figs


class _ChainAsRobust:
    """A :class:`piezoctl.analysis.robust_chain.ChainResult` read as the robust case's evaluator
    reads a :class:`piezoctl.analysis.robust.RobustResult`: a corner is stable unless its verdict
    is unstable."""

    def __init__(self, res: Any) -> None:
        from types import SimpleNamespace

        self.result = res
        self.corners = [SimpleNamespace(spectral_radius=c.spectral_radius, label=c.label,
                                        stable=c.verdict.kind != "unstable")
                        for c in res.corners]
        self.n_unstable = sum(not c.stable for c in self.corners)


def run_case_chain(c: CaseStudy, chain: ChainSpec, ideal: dict[str, Any],
                   bar: ProgressBar | None = None) -> ChainOutcome:
    """The case study's runs again through ``chain`` (:func:`piezoctl.engines.sim.simulate` with
    the bench's devices and the observer), its claims evaluated on them.

    Parameters
    ----------
    c : CaseStudy
        The case study.
    chain : ChainSpec
        The bench and observer of the second verdict.
    ideal : dict
        Its runs on the ideal bench (name -> result).
    bar : ProgressBar, optional
        Progress over the runs.
    """
    from dataclasses import replace as _replace

    from piezoctl.engines.sim import simulate

    results: dict[str, Any] = {k: v for k, v in ideal.items() if k.startswith("_")}
    out = ChainOutcome(None)
    if c.special is not None:
        if bar:
            bar.show(f"{c.name}: chain analysis")
        if c.name != "robust_table5":
            out.note = ("a linear analysis of the paper's model, no bench in it: not run "
                        "through the chain")
            if bar:
                bar.step(f"{c.name}: chain analysis")
            return out
        from piezoctl.analysis.robust_chain import check_chain

        for ctrl in ("icsmc_paper", "icsmc_robust"):
            results[ctrl] = _ChainAsRobust(check_chain(
                ctrl, "paper", bench=chain.devices, observer=chain.observer,
                front_end=chain.front_end))
        if bar:
            bar.step(f"{c.name}: chain analysis")
    for run in c.runs:
        exp = _replace(run.load(), observer=chain.observer)
        if bar:
            bar.show(f"{c.name}: {exp.name} (chain)")
        try:
            res = simulate(exp, engine="c", devices=chain.devices)
        except ValueError as exc:
            out.note = f"not run through the chain: {exc}"
            return out
        results[run.label] = res
        verdict, figs = run_verdict_with_flags(res, chain, through=True)
        out.run_verdicts[run.label] = verdict
        out.run_metrics[run.label] = {"experiment": exp.name, "plant": exp.plant,
                                      "controller": exp.controller, **res.metrics,
                                      "u_noise_V": figs["u_noise_V"]}
        if bar:
            bar.step(f"{c.name}: {exp.name} (chain)")
    claims = c.evaluate(results)
    if c.name == "robust_table5":
        for cl in claims:
            cl.why = (f"Through the chain ({chain.label()}): piezoctl.analysis.robust_chain.check_chain, "
                      "every corner's linearized chain (plant, observer, amplifier) at 0 and "
                      "±10 µm and its 1 s step run through the devices; a corner counts as "
                      "unstable when its verdict is. " + cl.why.split(". ", 1)[-1])
    out.claims = claims
    return out


def _cell(text: str) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def chain_claims_table(outcomes: Sequence[CaseOutcome], chain: ChainSpec) -> str:
    """The Markdown table of every claim with both verdicts: full state on the ideal bench,
    then through ``chain``; a changed verdict is explained (:func:`explain_change`).

    Parameters
    ----------
    outcomes : sequence of CaseOutcome
        The case studies run.
    chain : ChainSpec
        The bench and observer of the second verdict.
    """
    lines = ["| # | Figure | Claim (quoted from the paper) | Measured: full state, ideal bench "
             "| Verdict | Measured: through the chain | Verdict through the chain | Changed |",
             "|---|---|---|---|---|---|---|---|"]
    i = 0
    for o in outcomes:
        for k, cl in enumerate(o.claims):
            i += 1
            ch = _chain_claim(o, k)
            lines.append(f"| {i} | {_cell(cl.figure)} | “{_cell(cl.quote)}” | "
                         f"{_cell(cl.measured)} | **{_cell(cl.verdict)}** | "
                         f"{_cell(ch.measured if ch else o.chain.note if o.chain else '')} | "
                         f"**{_cell(ch.verdict if ch else 'not run')}** | "
                         f"{'yes' if ch and ch.verdict != cl.verdict else 'no'} |")
    return "\n".join(lines)


def _chain_claim(o: CaseOutcome, k: int) -> ClaimResult | None:
    if o.chain is None or o.chain.claims is None or k >= len(o.chain.claims):
        return None
    return o.chain.claims[k]


def _num(v: Any) -> float | None:
    return float(v) if isinstance(v, (int, float)) and math.isfinite(float(v)) else None


def explain_change(o: CaseOutcome, k: int, chain: ChainSpec) -> str:
    """Why claim ``k`` of a case has another verdict through the chain, in words built from
    the figures: the claim's values that moved by more than 10 %, the runs whose own
    verdict is not ok through the chain (with its reason), and per run the peak command,
    the u noise and the RMS error in both columns. "" when the verdict is the same.

    Parameters
    ----------
    o : CaseOutcome
        The case study.
    k : int
        Index of its claim.
    chain : ChainSpec
        The bench and observer of the second verdict.
    """
    cl, ch = o.claims[k], _chain_claim(o, k)
    if ch is None or ch.verdict == cl.verdict:
        return ""
    parts = [f"The verdict goes from {cl.verdict} to {ch.verdict} through the chain "
             f"({chain.label()})."]
    moved = []
    for key, a in cl.values.items():
        a, b = _num(a), _num(ch.values.get(key))
        if a is None or b is None:
            continue
        if abs(b - a) > 0.1 * max(abs(a), abs(b), 1e-300):
            moved.append(f"{key} {_fmt(a)} → {_fmt(b)}")
    if moved:
        parts.append("The claim's figures that moved by more than 10 %: " + "; ".join(moved)
                     + ".")
    assert o.chain is not None
    bad = [f"{label} {v.kind} ({v.reason})" for label, v in o.chain.run_verdicts.items()
           if v.kind != "ok"]
    if bad:
        parts.append("Runs whose own verdict through the chain is not ok: " + "; ".join(bad)
                     + ".")
    for label, mc in o.chain.run_metrics.items():
        mi = o.run_metrics.get(label)
        if mi is None:
            continue
        parts.append(f"{label}: peak |u| {mi['peak_abs_u_V']:.3g} → {mc['peak_abs_u_V']:.3g} V, "
                     f"RMS error {mi['rms_error_m'] * 1e9:.3g} → {mc['rms_error_m'] * 1e9:.3g} nm"
                     + (f", u noise {mi['u_noise_V'] * 1e3:.3g} → {mc['u_noise_V'] * 1e3:.3g} mV "
                        "rms" if mi.get("u_noise_V") is not None
                        and mc.get("u_noise_V") is not None else "") + ".")
    if not moved and not bad:
        parts.append("No figure of the claim moved by more than 10 % and every run is ok: the "
                     "claim sits at its threshold.")
    return " ".join(parts)


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        if math.isnan(v) or math.isinf(v):
            return str(v)
        return f"{v:.4g}"
    return str(v)
