"""``piezoctl identify RUN_DIR [RUN_DIR...] --out PLANT.toml [--report DIR]``: fit eq. (8)
to recorded runs and write a plant preset (docs/identification.md).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from piezoctl.commands._common import add_command

#: The line of ``piezoctl --help`` and the text of ``piezoctl identify --help``.
HELP = "fit eq. (8) to recorded runs and write a plant TOML"
DESCRIPTION = (
    "Read RUN_DIR/log.csv of each run (sim, run or a target's recorder: "
    "columns t, u, y, Q, Qdot), fit the identifiable combinations of eq. (8) (g/m, "
    "k/m, phi*k1/m, L, R, k2, k3/phi) by least squares with standard errors and the "
    "MRC hysteresis elements (non-negative, ordered slip widths: a grid fit refined by "
    "bounded nonlinear least squares), a Prandtl-Ishlinskii comparison (signed weights, "
    "monotone loading curve), and write a plant "
    "preset that sim, design and robust accept. The modal mass and phi(l) are not "
    "identifiable from V, y, Q, dQ/dt: they come from --geometry (a plant preset, "
    "default euler_bernoulli: the Table 2 beam) or --mass/--phi-l. See "
    "docs/identification.md. Warns (one line each, also in the report) when the data "
    "cannot identify: a standard error above 5 %% of its value, a run recorded in closed "
    "loop, a narrowband excitation; --strict refuses then (exit 2, no plant written). "
    "Prints the validation fit (the identified plant simulated on a run's recorded u). "
    "The plant, its hysteresis and the report are put in place only when complete: "
    "stopped by Ctrl-C, SIGTERM or SIGHUP (exit 130, 143, 129), identify leaves none of "
    "them (nor a partial file). With --frf DIR/frf.csv (a piezoctl frf measurement) "
    "instead of runs: the linear model of --geometry (every mode of its [modes]) fitted "
    "in the frequency domain (scipy least_squares on log(H_model/H_measured) of tip and "
    "charge, lines with coherence >= 0.99): each mode's frequency, damping and coupling, "
    "and k2, L, R; the path's command delay and bench from DIR/frf.json; docs/frf.md."
)

#: Plant values fitted, in the order of the written file.
_ORDER = ("m", "g", "k", "k1", "k2", "k3", "L", "R")


def _fail(msg: str) -> int:
    print(f"piezoctl identify: error: {msg}", file=sys.stderr)
    return 2


def cmd_identify(args: argparse.Namespace) -> int:
    """Run ``piezoctl identify``; returns the exit status."""
    from piezoctl_core.plant import load_plant_params

    from piezoctl.analysis.identify import fit_runs, load_run
    from piezoctl.analysis.identify_checks import data_warnings

    try:
        geom = load_plant_params(args.geometry)
    except FileNotFoundError as exc:
        return _fail(f"--geometry: {exc}")
    if args.frf is not None:
        if args.runs:
            return _fail(f"--frf: takes no RUN_DIR, got {' '.join(args.runs)}")
        return _identify_frf(args, geom)
    if not args.runs:
        return _fail("RUN_DIR: at least one run folder (or --frf DIR/frf.csv)")
    m = args.mass if args.mass is not None else geom.m
    phi = args.phi_l if args.phi_l is not None else geom.phi_l
    for name, v in (("--mass", m), ("--phi-l", phi)):
        if not (v > 0 and v < float("inf")):
            return _fail(f"{name}: must be a positive finite number, got {v!r}")
    if not 0 <= args.iv <= 20:
        return _fail(f"--iv: must be an integer in 0..20, got {args.iv!r}")
    if args.amp_bandwidth is not None and not math.isfinite(args.amp_bandwidth):
        return _fail(f"--amp-bandwidth: must be a finite number (0: none), got "
                     f"{args.amp_bandwidth!r}")
    try:
        runs = [load_run(d) for d in args.runs]
        held = load_run(args.validate) if args.validate else None
    except (FileNotFoundError, ValueError) as exc:
        return _fail(str(exc))
    res = fit_runs(runs, m=m, phi_l=phi, h_p=geom.h_p, area=geom.area,
                   cutoff=None if args.cutoff <= 0 else args.cutoff,
                   hysteresis=not args.no_hysteresis, iv=args.iv,
                   amp_bandwidth=None if args.amp_bandwidth is None else
                   (math.inf if args.amp_bandwidth <= 0 else args.amp_bandwidth),
                   refine=not args.no_refine)
    vals = res.plant_values()
    bad = [k for k in ("m", "k", "L", "R", "k2") if not vals[k] > 0]
    if bad:
        return _fail(f"fit gave non-positive {', '.join(bad)} (is the excitation broadband "
                     "and are y, Q, Qdot recorded?)")
    warnings = data_warnings(res.combos, runs)
    if warnings and args.strict:
        for w in warnings:
            print(f"piezoctl identify: refused (--strict): {w}", file=sys.stderr)
        return 2
    out = Path(args.out)
    hyst_path = out.with_name(out.stem + "_hysteresis.toml") if res.beta else None
    hyst_ref = hyst_path.name if hyst_path else "none"
    stated_hyst = None
    if hyst_path is None and geom.hysteresis_preset not in (None, "none"):
        # nothing slipped: the elements' slope is in the fitted k2 and cannot be split
        # from it, so take the geometry's hysteresis as a stated input and subtract its
        # small-signal slope (k2 + slope = the fitted value either way)
        from piezoctl_emulator.presets import load_plant

        _, h = load_plant(args.geometry)
        if h is not None:
            stated_hyst = geom.hysteresis_preset
            hyst_ref = str(Path(geom.source).parent / stated_hyst) if (
                "/" in stated_hyst or stated_hyst.endswith(".toml")) else stated_hyst
            vals["k2"] = vals["k2"] - h.slope_at_origin()
    plant_doc = {
        "plant": {"name": out.stem, "description": f"identified by piezoctl identify from "
                  f"{', '.join(str(r) for r in args.runs)}",
                  **{k: float(vals[k]) for k in _ORDER}, "phi_l": float(phi)},
        "patch": {"h_p": geom.h_p, "w_p": geom.w_p, "l_p": geom.l_p},
        "hysteresis": {"preset": hyst_ref},
    }
    out.parent.mkdir(parents=True, exist_ok=True)
    # written only when complete: validation (and --report) read partial files beside the
    # outputs (so relative preset paths resolve alike), then os.replace puts them in place
    partial = _Partial(out, hyst_path, Path(args.report) if args.report else None)
    try:
        return _validate_and_write(args, partial, plant_doc, hyst_path, res, runs, held,
                                   vals, m, phi, stated_hyst, warnings)
    finally:
        partial.discard()


class _Partial:
    """The partial files of one identify: ``.NAME.partial-PID.toml`` beside the plant (and
    its hysteresis) and ``.DIR.partial-PID/`` beside the report; :meth:`commit` moves them
    into place (the plant last), :meth:`discard` removes what was not moved."""

    def __init__(self, out: Path, hyst: Path | None, report: Path | None) -> None:
        import os

        tag = f"partial-{os.getpid()}"
        self.out, self.hyst, self.report = out, hyst, report
        self.plant = out.with_name(f".{out.stem}.{tag}.toml")
        self.hyst_tmp = hyst.with_name(f".{hyst.stem}.{tag}.toml") if hyst else None
        self.report_tmp = report.with_name(f".{report.name}.{tag}") if report else None

    def commit(self, plant_doc: dict) -> None:
        """Everything into place under :func:`piezoctl.signals.deferred` (all or nothing
        for a stop signal): the report's files, the hysteresis, then the plant."""
        import os

        import tomli_w

        from piezoctl.signals import deferred

        with deferred():
            if self.report_tmp is not None and self.report is not None:
                self.report.mkdir(parents=True, exist_ok=True)
                for f in sorted(self.report_tmp.iterdir()):
                    os.replace(f, self.report / f.name)
            if self.hyst_tmp is not None and self.hyst is not None:
                os.replace(self.hyst_tmp, self.hyst)
            with open(self.plant, "wb") as fh:  # naming the hysteresis file in place
                tomli_w.dump(plant_doc, fh)
            os.replace(self.plant, self.out)

    def discard(self) -> None:
        """Remove the partial files left (all of them after a stop or an error)."""
        import shutil

        for f in (self.plant, self.hyst_tmp):
            if f is not None:
                f.unlink(missing_ok=True)
        if self.report_tmp is not None:
            shutil.rmtree(self.report_tmp, ignore_errors=True)


def _validate_and_write(args, partial: _Partial, plant_doc: dict, hyst_path, res, runs, held,
                        vals, m, phi, stated_hyst, warnings) -> int:
    """The validation fit and the report on the partial files, then the files in place and
    the result printed."""
    import tomli_w

    out = partial.out
    if hyst_path is not None and partial.hyst_tmp is not None:
        with open(partial.hyst_tmp, "wb") as fh:
            tomli_w.dump({"hysteresis": {"name": hyst_path.stem,
                                         "description": "MRC elements fitted by piezoctl "
                                         "identify (non-negative, ordered slip widths)",
                                         "beta": res.beta, "e_rc": res.e_rc,
                                         "gamma": 0.0}}, fh)
        staged = {**plant_doc, "hysteresis": {"preset": partial.hyst_tmp.name}}
    else:
        staged = plant_doc
    with open(partial.plant, "wb") as fh:
        tomli_w.dump(staged, fh)
    summary = {"combinations": {k: {"value": v, "stderr": s}
                                for k, (v, s) in res.combos.items()},
               "stated": {"m": m, "phi_l": phi, "hysteresis": stated_hyst}, "plant": vals,
               "mrc": {"beta": res.beta, "e_rc": res.e_rc},
               "pi": {"widths": res.pi_widths, "weights": res.pi_weights, "k2": res.pi_k2},
               "residual_rms": res.rms, "refine_evaluations": res.refine_nfev,
               "amplifier_bandwidth_hz": (res.amp_bandwidth
                                          if math.isfinite(res.amp_bandwidth) else None),
               "warnings": warnings}
    from piezoctl.analysis.identify_report import validate, write_report

    # the validation fit: the held-out run, else the first fitting run (said so)
    summary["validation"] = {**validate(partial.plant, held if held is not None else runs[0]),
                             "held_out": held is not None}
    if partial.report_tmp is not None:
        write_report(partial.report_tmp, res, runs, held, partial.plant, summary,
                     plant_name=out)
        (partial.report_tmp / "identify.json").write_text(json.dumps(summary, indent=2))
    partial.commit(plant_doc)
    for k, (val, se) in res.combos.items():
        print(f"{k:<10s} {val: .6g} ± {se:.2g}")
    print(f"amplifier bandwidth {res.amp_bandwidth:.4g} Hz"
          f"{' (fitted)' if args.amp_bandwidth is None else ''}")
    v = summary["validation"]
    print(f"validation fit y {v['fit_y']:.2f} %  Q {v['fit_Q']:.2f} %  on {v['source']} "
          + ("(held out)" if v["held_out"] else "(a fitting run, not held out: --validate "
                                                "RUN_DIR)"))
    for w in warnings:
        print(f"warning: {w}")
    if stated_hyst:
        print(f"no MRC element slipped: hysteresis '{stated_hyst}' of --geometry taken as "
              f"stated, its slope subtracted from k2 (k2 = {vals['k2']:.6g} V/C)")
    print(f"identify: {out}")
    return 0


def _identify_frf(args: argparse.Namespace, geom) -> int:
    """``identify --frf``: the frequency-domain fit, the plant written with its modes."""
    import tomli_w

    from piezoctl.analysis.frf_fit import fit_frf_file, plant_document

    if not (100.0 <= args.rate <= 100000.0):
        return _fail(f"--rate: must be in 100..100000 Hz, got {args.rate!r}")
    src = Path(args.frf)
    try:
        fit, geom = fit_frf_file(src, args.geometry, args.rate, mass=args.mass,
                                 phi_l=args.phi_l)
    except ValueError as exc:
        return _fail(f"--frf: {exc}")  # names the file
    p, delay, amp = fit.params, fit.delay, fit.amp
    out = Path(args.out)
    doc = plant_document(fit, geom, out.stem, f"identified by piezoctl identify --frf {src} "
                         f"(geometry {args.geometry})")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.stem}.partial.toml")
    with open(tmp, "wb") as fh:
        tomli_w.dump(doc, fh)
    import os

    os.replace(tmp, out)
    for i, md in enumerate(fit.modes, 1):
        print(f"mode {i}: {md['f_hz']:.4f} Hz  zeta {md['zeta']:.5g}  "
              f"static tip per charge {md['tip_per_charge_m_per_c']:.6g} m/C")
    print(f"k2 {p.k2:.6g} V/C  L {p.L:.6g} H  R {p.R:.6g} ohm")
    print(f"fit: {fit.lines[0]} tip + {fit.lines[1]} charge lines, rms {fit.rms_db:.3g} dB, "
          f"{fit.rms_deg:.3g} deg ({fit.nfev} evaluations)")
    if args.report:
        rep = Path(args.report)
        rep.mkdir(parents=True, exist_ok=True)
        (rep / "identify.json").write_text(json.dumps(
            {"frf": str(src), "geometry": args.geometry, "command_delay": delay, **amp,
             "modes": fit.modes, "lines": fit.lines, "rms_db": fit.rms_db,
             "rms_deg": fit.rms_deg, "plant": doc["plant"]}, indent=2))
    print(f"identify: {out}")
    return 0


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Register the ``identify`` subcommand."""
    p = add_command(subparsers, "identify", cmd_identify, help=HELP, description=DESCRIPTION)
    p.add_argument("runs", nargs="*", metavar="RUN_DIR", help="run folders with log.csv")
    p.add_argument("--frf", metavar="DIR/frf.csv",
                   help="fit the linear model in the frequency domain to a piezoctl frf "
                   "measurement instead of runs (start and geometry: --geometry)")
    p.add_argument("--rate", type=float, default=10000.0, metavar="HZ",
                   help="--frf: the sample rate the frf was measured at (default 10000)")
    p.add_argument("--out", required=True, metavar="PLANT.toml", help="plant file written")
    p.add_argument("--report", metavar="DIR", help="write plots and identify.json here")
    p.add_argument("--validate", metavar="RUN_DIR",
                   help="held-out run for the validation fit %% (default: the first run)")
    p.add_argument("--geometry", default="euler_bernoulli", metavar="PLANT",
                   help="plant preset giving m, phi(l) and the patch (default "
                   "euler_bernoulli)")
    p.add_argument("--mass", type=float, help="modal mass m [kg] (overrides --geometry)")
    p.add_argument("--phi-l", type=float, help="tip mode-shape value (overrides --geometry)")
    p.add_argument("--cutoff", type=float, default=1000.0,
                   help="zero-phase low-pass on every signal [Hz] (0: none; default 1000)")
    p.add_argument("--iv", type=int, default=2, metavar="N",
                   help="instrumental-variable iterations after the least squares "
                   "(instruments: the fitted model simulated on the recorded commands; "
                   "removes the bias of sensor noise in the regressors; 0: plain LS; "
                   "default 2)")
    p.add_argument("--amp-bandwidth", type=float, metavar="HZ",
                   help="first-order bandwidth of the voltage amplifier between the logged "
                   "command and the patch (0: none, V = u; default: fitted)")
    p.add_argument("--no-hysteresis", action="store_true",
                   help="fit only the linear electrical equation")
    p.add_argument("--strict", action="store_true",
                   help="refuse (exit 2, no plant file) when the data cannot identify: a "
                   "standard error above 5 %% of its value, a closed-loop run, or a "
                   "narrowband excitation (otherwise these are warnings)")
    p.add_argument("--no-refine", action="store_true",
                   help="keep the MRC elements on the grid of slip widths (default: refine "
                   "widths and beta by bounded nonlinear least squares)")
    return p
