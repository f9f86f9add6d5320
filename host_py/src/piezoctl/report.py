"""``piezoctl report``: run the paper's case studies and write ``report.md``.

For every case study of :data:`piezoctl.casestudies.CASES` (or the ``only`` subset): run
its experiments in process (:func:`piezoctl.sim.simulate`, no logs written), or its
analysis (Bode, robustness), extract the metrics of its claims, draw one PNG figure, and
collect a claims table -- claim (quoted), measured values, verdict, why.
"""

from __future__ import annotations

import json
import math
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from piezoctl.casestudies import CASES, CaseStudy, ClaimResult, case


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

        from piezoctl.verdict import FrontEnd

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


class ProgressBar:
    """The report's progress over its runs (tqdm on stderr), the current run as its label.

    Parameters
    ----------
    total : int
        Number of steps.
    enabled : bool, optional
        False: print nothing.
    """

    def __init__(self, total: int, enabled: bool = True) -> None:
        self.total, self.enabled = max(total, 1), enabled
        self._bar: Any = None
        if enabled:
            from tqdm import tqdm

            tty = sys.stderr.isatty()
            self._bar = tqdm(total=self.total, unit="run", file=sys.stderr, ascii=not tty,
                             mininterval=0.5 if tty else 5.0)

    @property
    def done(self) -> int:
        """Runs finished."""
        return self._bar.n if self._bar is not None else 0

    def show(self, label: str) -> None:
        """Name what runs now.

        Parameters
        ----------
        label : str
        """
        if self._bar is not None:
            self._bar.set_postfix_str(label[:50])

    def step(self, label: str) -> None:
        """One run finished.

        Parameters
        ----------
        label : str
        """
        if self._bar is not None:
            self._bar.update(1)
            self.show(label)

    def close(self) -> None:
        """End the bar (a newline on stderr)."""
        if self._bar is not None:
            self._bar.close()
            self._bar = None


def _units(case_: CaseStudy, chain: bool = False) -> int:
    return (len(case_.runs) + (1 if case_.special else 0)) * (2 if chain else 1)


def run_verdict_with_flags(res: Any, chain: ChainSpec, through: bool = False
                           ) -> tuple[Any, dict[str, Any]]:
    """A run's verdict (:func:`piezoctl.verdict.sim_verdict`) with the flags of
    :func:`piezoctl.verdict.log_flags` against ``chain``'s front end (and, for a run
    through the chain, its amplifier's slew rate), as ``sim`` and ``run`` give it; and the
    flags' figures.

    Parameters
    ----------
    res : SimResult
        The run.
    chain : ChainSpec
        The front end (and bench) judged against.
    through : bool, optional
        The run went through the chain (its amplifier's slew rate applies).
    """
    import math as _m

    from piezoctl.commands.sim import _driven
    from piezoctl.sim import build_controller
    from piezoctl.verdict import log_flags, sim_verdict, with_flags

    exp = res.experiment
    u_limit = float(build_controller(exp).params.u_limit)
    f_ref = float(getattr(exp.reference, "frequency", 0.0) or 0.0)
    figs, flags = log_flags(res.log, exp.Ts, f_ref=f_ref, front_end=chain.front_end,
                            slew_v_per_s=chain.devices.amp_slew_v_per_s if through else _m.inf,
                            judge_noise=not _driven(exp), u_limit=u_limit)
    return with_flags(sim_verdict(res.log, u_limit), *flags), figs


class _ChainAsRobust:
    """A :class:`piezoctl.robust_chain.ChainResult` read as the robust case's evaluator
    reads a :class:`piezoctl.robust.RobustResult`: a corner is stable unless its verdict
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
    """The case study's runs again through ``chain`` (:func:`piezoctl.sim.simulate` with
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

    from piezoctl.sim import simulate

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
        from piezoctl.robust_chain import check_chain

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
            cl.why = (f"Through the chain ({chain.label()}): piezoctl.robust_chain.check_chain, "
                      "every corner's linearized chain (plant, observer, amplifier) at 0 and "
                      "±10 µm and its 1 s step run through the devices; a corner counts as "
                      "unstable when its verdict is. " + cl.why.split(". ", 1)[-1])
    out.claims = claims
    return out


def run_case(c: CaseStudy, fig_dir: Path, bar: ProgressBar | None = None,
             chain: ChainSpec | None = None) -> CaseOutcome:
    """Run a case study's simulations (and analysis), evaluate its claims, draw its figure;
    with ``chain``, also the same through the chain (:func:`run_case_chain`).

    Parameters
    ----------
    c : CaseStudy
        The case study.
    fig_dir : Path
        Where its figure is written.
    bar : ProgressBar, optional
        Progress over the runs.
    chain : ChainSpec, optional
        Also run it through this chain.
    """
    from piezoctl.sim import simulate

    t0 = time.monotonic()
    results: dict[str, Any] = {}
    metrics: dict[str, dict[str, Any]] = {}
    if c.special is not None:
        if bar:
            bar.show(f"{c.name}: analysis")
        results.update(c.special())
        if bar:
            bar.step(f"{c.name}: analysis")
    for run in c.runs:
        exp = run.load()
        if bar:
            bar.show(f"{c.name}: {exp.name}")
        res = simulate(exp)
        results[run.label] = res
        metrics[run.label] = {"experiment": exp.name, "plant": exp.plant,
                              "controller": exp.controller, **res.metrics}
        if bar:
            bar.step(f"{c.name}: {exp.name}")
    if c.name == "fig08_sine_lqr_vs_icsmc":  # the Fig. 7 10 % frequency, for the 'why'
        from piezoctl_core.experiment import Experiment

        from piezoctl.casestudies import bode_data, bode_metrics

        results["_f10"] = bode_metrics(bode_data(Experiment.load("fig07_bode")))[
            "tracking_error_10pct_f_hz"]
    claims = c.evaluate(results)
    fig = None
    if c.plot is not None:
        fig_dir.mkdir(parents=True, exist_ok=True)
        fig = c.plot(results, fig_dir / f"{c.name}.png")
    outcome = CaseOutcome(c, claims, fig, metrics)
    if chain is not None:
        for label in metrics:
            verdict, figs = run_verdict_with_flags(results[label], chain)
            outcome.run_verdicts[label] = verdict
            metrics[label]["u_noise_V"] = figs["u_noise_V"]
        outcome.chain = run_case_chain(c, chain, results, bar)
    outcome.wall_s = time.monotonic() - t0
    return outcome


def _cell(text: str) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def claims_table(outcomes: Sequence[CaseOutcome]) -> str:
    """The Markdown table of every claim and its verdict."""
    lines = ["| # | Figure | Claim (quoted from the paper) | Measured | Verdict | Why |",
             "|---|---|---|---|---|---|"]
    i = 0
    for o in outcomes:
        for cl in o.claims:
            i += 1
            lines.append(f"| {i} | {_cell(cl.figure)} | “{_cell(cl.quote)}” | "
                         f"{_cell(cl.measured)} | **{_cell(cl.verdict)}** | {_cell(cl.why)} |")
    return "\n".join(lines)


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


def hysteresis_table(o: CaseOutcome) -> str:
    """The Markdown table of the hysteresis-compensation runs."""
    v = o.claims[0].values
    lines = ["| plant (hysteresis) | controller | RMS error (last period) | peak abs(e)/A (last "
             "period) | peak abs(u) |", "|---|---|---|---|---|"]
    for pl, name in (("paper", "paper (table1)"), ("strong", "paper_strong (strong_pzt)")):
        for c, cname in (("icsmc", "ICSMC + fhat"), ("icsmc_nofhat", "ICSMC, no fhat"),
                         ("lqr", "LQR (lqr_fig8)")):
            lines.append(f"| {name} | {cname} | {v[f'{pl}_{c}_rms_m'] * 1e9:.2f} nm | "
                         f"{v[f'{pl}_{c}_peak_pct']:.2f} % | {v[f'{pl}_{c}_peak_u_V']:.3f} V |")
    return "\n".join(lines)


def write_report(outcomes: Sequence[CaseOutcome], out: Path,
                 extra: Sequence[str] = (), chain: ChainSpec | None = None) -> Path:
    """Write ``report.md`` for the outcomes into ``out`` (``extra``: markdown lines of
    further sections, e.g. :func:`piezoctl.tracking.tracking_markdown`); with ``chain``,
    both verdicts side by side and every change explained (:func:`explain_change`).

    Parameters
    ----------
    outcomes : sequence of CaseOutcome
        The case studies run.
    out : Path
        The report's folder.
    extra : sequence of str, optional
        Markdown lines of further sections.
    chain : ChainSpec, optional
        Both verdicts side by side.
    """
    from piezoctl import __version__

    md = [f"# piezoctl {__version__}: reproduction of the paper's Section 4",
          "",
          "Generated by `piezoctl report`. All runs: in-process closed loop (C controllers via "
          "cffi, f64), 10 kHz, full state feedback, RK4 plant with 4 sub-steps "
          "(`piezoctl.sim`). Plant `paper` (Tables 3-5 coefficients, Table 1 MRC) unless a "
          "row says `paper_strong` (strong_pzt actuator, config/hysteresis/strong_pzt.toml). "
          "Every experiment is a file in config/experiments and runs alone with "
          "`piezoctl sim FILE`. Amplitudes, frequencies, noise levels and initial velocities "
          "the paper does not give were fixed in those files before the comparison; nothing "
          "was tuned to make a claim pass.",
          "",
          ""]
    if chain is None:
        md += ["## Claims", "", claims_table(outcomes), ""]
    else:
        fe = chain.front_end
        changes = [(o, k) for o in outcomes for k in range(len(o.claims))
                   if explain_change(o, k, chain)]
        md += [f"Through the chain: every case study's runs again with `{chain.observer}` "
               f"estimating the state from the `{chain.bench}` bench's sensors and the plant "
               "driven by its amplifier (`piezoctl.sim.simulate(..., devices=)`, the C loop: "
               "the readings of `piezoctl run --transport inproc --bench "
               f"{chain.bench}` to the bit; noise seed {chain.devices.seed}); the claims "
               "evaluated on those runs by the same code. Each run's own verdict has the "
               "noisy / out of range flags of `piezoctl sim` (u noise limit 50 mV rms, the "
               f"{fe.name} front end: ±{fe.tip_m * 1e6:.4g} µm, ±{fe.charge_c * 1e6:.4g} µC, "
               f"±{fe.current_a * 1e6:.4g} µA, in both columns). The robustness claim is "
               "checked with `piezoctl robust --bench --observer`.", "",
               "## Claims: full state on the ideal bench, then through the chain", "",
               chain_claims_table(outcomes, chain), "",
               f"{len(changes)} of {sum(len(o.claims) for o in outcomes)} verdicts change "
               "through the chain.", ""]
        if changes:
            md += ["### Why the verdicts change", ""]
            for o, k in changes:
                md += [f"- {o.claims[k].figure} (`{o.case.name}`): {explain_change(o, k, chain)}"]
            md.append("")
    for o in outcomes:
        if o.case.name == "hysteresis_fhat":
            md += ["## Hysteresis compensation: errors", "", hysteresis_table(o), ""]
    for o in outcomes:
        c = o.case
        md += [f"## {c.figure}: {c.title} (`{c.name}`)", ""]
        if o.figure is not None:
            md += [f"![{c.name}]({o.figure.relative_to(out).as_posix()})", ""]
        for cl in o.claims:
            md += [f"- Claim: “{cl.quote}”", f"- Measured: {cl.measured}",
                   f"- Verdict: **{cl.verdict}** — {cl.why}", ""]
        if o.chain is not None:
            for k, cl in enumerate(o.chain.claims or []):
                md += [f"- Through the chain: measured {cl.measured}",
                       f"- Verdict through the chain: **{cl.verdict}**"
                       + (f" — {explain_change(o, k, chain)}" if chain is not None
                          and explain_change(o, k, chain) else " (unchanged)"), ""]
            if o.chain.note:
                md += [f"- Through the chain: {o.chain.note}", ""]
        if o.run_metrics and o.chain is not None:
            md += ["| run | controller | plant | verdict (ideal) | verdict (chain) | peak abs(u) "
                   "[V] ideal / chain | u noise [mV rms] ideal / chain | RMS e [nm] ideal / "
                   "chain |", "|---|---|---|---|---|---|---|---|"]
            for label, m in o.run_metrics.items():
                mc = o.chain.run_metrics.get(label, {})
                vi, vc = o.run_verdicts.get(label), o.chain.run_verdicts.get(label)

                def noise(mm: dict[str, Any]) -> str:
                    v = mm.get("u_noise_V")
                    return "-" if v is None else "< 0.001" if v < 1e-6 else f"{v * 1e3:.3g}"

                md.append(f"| {label} | {m['controller']} | {m['plant']} | "
                          f"{vi.kind if vi else '-'} | {vc.kind if vc else '-'} | "
                          f"{m['peak_abs_u_V']:.3f} / {mc.get('peak_abs_u_V', math.nan):.3f} | "
                          f"{noise(m)} / {noise(mc)} | {m['rms_error_m'] * 1e9:.2f} / "
                          f"{mc.get('rms_error_m', math.nan) * 1e9:.2f} |")
            md.append("")
        elif o.run_metrics:
            md += ["| run | experiment | controller | plant | peak abs(u) [V] | max abs(Δu) [V] "
                   "| RMS e [nm] | peak abs(e) [µm] | at limit [s] |",
                   "|---|---|---|---|---|---|---|---|---|"]
            for label, m in o.run_metrics.items():
                md.append(f"| {label} | {m['experiment']} | {m['controller']} | {m['plant']} | "
                          f"{m['peak_abs_u_V']:.3f} | {m['max_abs_du_V']:.3f} | "
                          f"{m['rms_error_m'] * 1e9:.2f} | {m['peak_abs_error_m'] * 1e6:.4f} | "
                          f"{m['time_at_limit_s']:.4f} |")
            md.append("")
        md += [f"_wall time {o.wall_s:.1f} s_", ""]
    md += list(extra)
    path = out / "report.md"
    path.write_text("\n".join(md), encoding="utf-8")
    def vals(cl: ClaimResult) -> dict[str, Any]:
        return {k: (v if isinstance(v, (int, float)) and math.isfinite(v) else str(v))
                for k, v in cl.values.items()}

    claims = []
    for o in outcomes:
        for k, cl in enumerate(o.claims):
            row: dict[str, Any] = {"case": cl.case, "figure": cl.figure, "quote": cl.quote,
                                   "measured": cl.measured, "verdict": cl.verdict,
                                   "why": cl.why, "values": vals(cl)}
            if chain is not None:
                ch = _chain_claim(o, k)
                row["chain"] = ({"bench": chain.bench, "observer": chain.observer,
                                 "seed": chain.devices.seed, "measured": ch.measured,
                                 "verdict": ch.verdict, "why": ch.why, "values": vals(ch),
                                 "runs": {lb: {"verdict": v.kind, "reason": v.reason}
                                          for lb, v in o.chain.run_verdicts.items()}}
                                if ch is not None and o.chain is not None else
                                {"bench": chain.bench, "observer": chain.observer,
                                 "verdict": None,
                                 "note": o.chain.note if o.chain is not None else ""})
                row["changed"] = ch is not None and ch.verdict != cl.verdict
                row["change_explained"] = explain_change(o, k, chain)
            claims.append(row)
    (out / "claims.json").write_text(json.dumps(claims, indent=2, ensure_ascii=False) + "\n",
                                     encoding="utf-8")
    return path


def run_report(out: str | Path, only: Sequence[str] | None = None, progress: bool = True,
               chain: ChainSpec | None = None) -> tuple[Path, list[CaseOutcome]]:
    """Run the case studies (all, or those named in ``only``) and write ``out/report.md``;
    with ``chain``, every case study also through it (:func:`run_case_chain`).

    Parameters
    ----------
    out : str or Path
        The report's folder.
    only : sequence of str, optional
        Names of the case studies to run (default all).
    progress : bool, optional
        A progress bar on stderr.
    chain : ChainSpec, optional
        Also run every case study through this chain.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    cases = [case(n) for n in only] if only else list(CASES)
    bar = ProgressBar(sum(_units(c, chain is not None) for c in cases), enabled=progress)
    outcomes = []
    try:
        for c in cases:
            outcomes.append(run_case(c, out / "figures", bar, chain))
    finally:
        bar.close()
    extra: list[str] = []
    if not only:  # the whole report: also the tracking section (issue 15.3)
        from piezoctl.tracking import (
            equal_voltage_markdown,
            equal_voltage_rows,
            plot_equal_voltage,
            tracking_markdown,
            tracking_rows,
        )

        eq = equal_voltage_rows()
        (out / "figures").mkdir(parents=True, exist_ok=True)
        plot_equal_voltage(eq, out / "figures" / "tracking_equal_voltage.png")
        extra = tracking_markdown(tracking_rows()) + equal_voltage_markdown(
            eq, "figures/tracking_equal_voltage.png")
    return write_report(outcomes, out, extra, chain), outcomes
