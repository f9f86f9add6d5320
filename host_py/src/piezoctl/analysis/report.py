"""``piezoctl report``: run the paper's case studies and write ``report.md``.

For every case study of :data:`piezoctl.analysis.casestudies.CASES` (or the ``only`` subset): run
its experiments in process (:func:`piezoctl.engines.sim.simulate`, no logs written), or its
analysis (Bode, robustness), extract the metrics of its claims, draw one PNG figure, and
collect a claims table -- claim (quoted), measured values, verdict, why.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from piezoctl.analysis.casestudies import CASES, CaseStudy, ClaimResult, case
from piezoctl.analysis.report_chain import (
    CaseOutcome,
    ChainOutcome,
    ChainSpec,
    _cell,
    _chain_claim,
    chain_claims_table,
    explain_change,
    run_case_chain,
    run_verdict_with_flags,
)
from piezoctl.analysis.report_progress import ProgressBar

__all__ = ["CaseOutcome", "ChainOutcome", "ChainSpec", "ProgressBar", "chain_claims_table",
           "claims_table", "explain_change", "hysteresis_table", "run_case", "run_case_chain",
           "run_report", "run_verdict_with_flags", "write_report"]


def _units(case_: CaseStudy, chain: bool = False) -> int:
    return (len(case_.runs) + (1 if case_.special else 0)) * (2 if chain else 1)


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
    from piezoctl.engines.sim import simulate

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

        from piezoctl.analysis.casestudies import bode_data, bode_metrics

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
    further sections, e.g. :func:`piezoctl.analysis.tracking.tracking_markdown`); with ``chain``,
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
          "(`piezoctl.engines.sim`). Plant `paper` (Tables 3-5 coefficients, Table 1 MRC) unless a "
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
               "driven by its amplifier (`piezoctl.engines.sim.simulate(..., devices=)`, the C loop: "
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
        from piezoctl.analysis.tracking import (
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
