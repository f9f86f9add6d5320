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


@dataclass
class CaseOutcome:
    """One case study's result: its claims, its figure, the runs' metrics."""

    case: CaseStudy
    claims: list[ClaimResult]
    figure: Path | None
    run_metrics: dict[str, dict[str, Any]] = field(default_factory=dict)
    wall_s: float = 0.0


class ProgressBar:
    """The report's progress over its runs (tqdm on stderr), the current run as its label."""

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


def _units(case_: CaseStudy) -> int:
    return len(case_.runs) + (1 if case_.special else 0)


def run_case(c: CaseStudy, fig_dir: Path, bar: ProgressBar | None = None) -> CaseOutcome:
    """Run a case study's simulations (and analysis), evaluate its claims, draw its figure."""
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
    return CaseOutcome(c, claims, fig, metrics, time.monotonic() - t0)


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
                 extra: Sequence[str] = ()) -> Path:
    """Write ``report.md`` for the outcomes into ``out`` (``extra``: markdown lines of
    further sections, e.g. :func:`piezoctl.tracking.tracking_markdown`)."""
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
          "## Claims", "", claims_table(outcomes), ""]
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
        if o.run_metrics:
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
    claims = [{"case": cl.case, "figure": cl.figure, "quote": cl.quote, "measured": cl.measured,
               "verdict": cl.verdict, "why": cl.why,
               "values": {k: (v if isinstance(v, (int, float)) and math.isfinite(v) else str(v))
                          for k, v in cl.values.items()}}
              for o in outcomes for cl in o.claims]
    (out / "claims.json").write_text(json.dumps(claims, indent=2, ensure_ascii=False) + "\n",
                                     encoding="utf-8")
    return path


def run_report(out: str | Path, only: Sequence[str] | None = None, progress: bool = True
               ) -> tuple[Path, list[CaseOutcome]]:
    """Run the case studies (all, or those named in ``only``) and write ``out/report.md``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    cases = [case(n) for n in only] if only else list(CASES)
    bar = ProgressBar(sum(_units(c) for c in cases), enabled=progress)
    outcomes = []
    try:
        for c in cases:
            outcomes.append(run_case(c, out / "figures", bar))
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
    return write_report(outcomes, out, extra), outcomes
