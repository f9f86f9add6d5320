"""``piezoctl design``: manifold by pole placement, robustness bounds, controller TOML.

    piezoctl design --plant paper --poles -4,-80,-1500,-2000 --lambda 1e-5 \\
        --out config/controllers/my.toml [--kind icsmc|csmc]
    piezoctl design --auto --plant paper_strong --feedforward --out my_ff.toml
"""

from __future__ import annotations

import argparse
import math
import re
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any, TextIO

from piezoctl_core.config import ConfigError
from piezoctl_core.plant import PlantParams
from piezoctl_core.plant_model import residual_design_params

from piezoctl.analysis import design as _d
from piezoctl.commands._common import add_command
from piezoctl.commands.design_checks import (
    _chain,
    _chain_record,
    _file_refs,
    run_auto,
    run_chain_check,
    run_check,
    run_noise,
    with_feedforward,
)
from piezoctl.laws.ffref import SMOOTH_S

__all__ = ["DESCRIPTION", "HELP", "add_parser", "cmd_design", "parse_poles", "print_csmc",
           "print_icsmc", "run_auto", "run_chain_check", "run_check", "run_noise",
           "with_feedforward"]

#: The line of ``piezoctl --help`` and the text of ``piezoctl design --help``.
HELP = "design a sliding manifold and its bounds (Tables 3/5), write a controller TOML"
DESCRIPTION = (
    "Place the sliding-mode poles (eq. 31 = eq. 32 for ICSMC, Appendix B for "
    "CSMC), compute alpha/beta/gamma(/tau) over the +-REL parameter box by term-by-term "
    "interval arithmetic, print them, and for ICSMC write a controller preset in the "
    "schema of config/controllers/icsmc_paper.toml (with --feedforward: the feedforward "
    "ICSMC, kind icsmc_ff, as config/controllers/icsmc_auto_strong_ff.toml)."
)

#: Lets ``--poles -4,-80,-1500,-2000`` (a value that starts with '-') parse as a value.
_NEGATIVE_VALUE = re.compile(r"^-(\d|\.\d)[\d.eE+\-,j ]*$")


def parse_poles(text: str | Sequence[str]) -> list[complex]:
    """Poles from ``"-4,-80,-1500,-2000"`` (or several such words); ``-3+4j`` allowed.

    Raises
    ------
    argparse.ArgumentTypeError
        An entry that is not a number.
    """
    words = [text] if isinstance(text, str) else list(text)
    out: list[complex] = []
    for w in words:
        for item in w.replace(";", ",").split(","):
            item = item.strip()
            if not item:
                continue
            try:
                v = complex(item.replace(" ", ""))
            except ValueError:
                raise argparse.ArgumentTypeError(f"not a pole: {item!r}") from None
            out.append(v.real if v.imag == 0 else v)  # type: ignore[arg-type]
    return out


def _fmt(v: float) -> str:
    return f"{v: .6g}"


def _print_rows(rows: list[tuple[str, ...]], out: TextIO) -> None:
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    for j, r in enumerate(rows):
        print("  " + "  ".join(x.rjust(w) if i else x.ljust(w) for i, (x, w) in
                               enumerate(zip(r, widths, strict=True))), file=out)
        if j == 0:
            print("  " + "  ".join("-" * w for w in widths), file=out)


def _print_sliding_design(kind: str, plant: PlantParams, poles, c, b,
                          extra: list[tuple[str, str, str, str]], out: TextIO) -> None:
    """Coefficients and the alpha/beta/gamma bounds (plus ``extra`` rows) of a design."""
    print(f"{kind} design on plant {plant.name!r}, poles "
          f"{{{', '.join(_d.fmt_pole(w) for w in poles)}}} rad/s", file=out)
    _print_rows([("coefficient", "value")] +
                [(f"c{i + 1}", _fmt(v)) for i, v in enumerate(c)], out)
    print(file=out)
    rows = [("bound", "bar", "sup", "inf")]
    for i in range(4):
        rows.append((f"alpha{i + 1}", _fmt(b.alpha_bar[i]), _fmt(b.alpha_sup[i]),
                     _fmt(b.alpha_inf[i])))
    rows.append(("beta", _fmt(b.beta_bar), _fmt(b.beta_sup), _fmt(b.beta_inf)))
    rows.append(("gamma", _fmt(b.gamma_bar), _fmt(b.gamma_sup), _fmt(b.gamma_inf)))
    _print_rows(rows + extra, out)


def print_icsmc(plant: PlantParams, poles, c, b: _d.IcsmcBounds, out: TextIO = sys.stdout) -> None:
    """The coefficients and the Table 5 style bounds of an ICSMC design.

    Parameters
    ----------
    plant : PlantParams
        The nominal plant.
    poles : sequence of complex
        The sliding-mode poles [rad/s].
    c : sequence of float
        The manifold coefficients.
    b : IcsmcBounds
        The bounds (:func:`piezoctl.analysis.design.bounds.icsmc_bounds`).
    out : TextIO, optional
        Where to print.
    """
    _print_sliding_design("ICSMC", plant, poles, c, b, [], out)
    print("  (alpha bar = nominal; beta bar = (sup+inf)/2 with F_m in [0, F_m_max])", file=out)


def print_csmc(plant: PlantParams, poles, c, b: _d.CsmcBounds, out: TextIO = sys.stdout) -> None:
    """The coefficients and the Table 3 style bounds of a CSMC design.

    Parameters
    ----------
    plant : PlantParams
        The nominal plant.
    poles : sequence of complex
        The sliding-mode poles [rad/s].
    c : sequence of float
        The manifold coefficients.
    b : CsmcBounds
        The bounds (:func:`piezoctl.analysis.design.bounds.csmc_bounds`).
    out : TextIO, optional
        Where to print.
    """
    _print_sliding_design("CSMC", plant, poles, c, b,
                          [("tau", _fmt(b.tau_bar), _fmt(b.tau_sup), _fmt(b.tau_inf))], out)
    print("  (alpha bar = nominal; beta, gamma, tau bar = (sup+inf)/2)", file=out)


def cmd_design(args: argparse.Namespace) -> int:
    """Run ``piezoctl design``; returns the exit status."""

    from piezoctl.preflight import check_plant

    out = getattr(args, "stdout", None) or sys.stdout
    from piezoctl.cli_lab import setup_logging

    setup_logging(None, getattr(args, "verbose", False))
    try:
        for opt, v, lo in (("--lambda", args.lam, 0.0), ("--delta", args.delta, 0.0),
                           ("--delta-d", args.delta_d, 0.0), ("--fm-max", args.fm_max, None),
                           ("--rel-uncertainty", args.rel_uncertainty, None),
                           ("--c4", args.c4, None)):
            if not math.isfinite(v) or (lo is not None and not v > lo):
                raise ConfigError(opt, None, f"must be a finite number{' > 0' if lo is not None else ''}"
                                  f", got {v!r}")
        if not (math.isfinite(args.ff_smooth) and args.ff_smooth >= 0):
            raise ConfigError("--ff-smooth", None, f"must be a finite number >= 0 s, got "
                              f"{args.ff_smooth!r}")
        if args.feedforward and args.kind != "icsmc":
            raise ConfigError("--feedforward", None, f"is for --kind icsmc (the feedforward "
                              f"ICSMC, kind icsmc_ff), got --kind {args.kind}")
        if not 0 <= args.rel_uncertainty < 1:
            raise ConfigError("--rel-uncertainty", None,
                              f"must be in [0, 1), got {args.rel_uncertainty!r}")
        poles = parse_poles(args.poles) if args.poles else None
        if poles and not all(math.isfinite(abs(w)) for w in poles):
            raise ConfigError("--poles", None, "every pole must be finite")
        if args.frf is not None:  # a measured frf: identify's fit, the plant designed on
            args.plant = _plant_from_frf(args, out)
        check_plant(args.plant)
        beam = PlantParams.from_preset(args.plant)
        # on a beam with higher modes the law is designed on its design model: mode 1 with
        # the residual modes' static compliance (a one-mode plant is its own)
        plant = residual_design_params(beam)
        if beam.modes and args.kind == "icsmc":
            print(f"design model of {beam.name} ({beam.n_modes} modes): mode 1 with the static "
                  f"compliance of modes 2..{beam.n_modes} (k1 x {plant.k1 / beam.k1:.5f}, k3 x "
                  f"{plant.k3 / beam.k3:.5f}; piezoctl_core.plant_model.residual_design_params);"
                  " the checks close the loop with every mode", file=out)
        rate_hz, box = _rate_and_box(args)
        notches = _notches(args, plant, rate_hz)
        _check_delay(args)
        chain = _chain(args, rate_hz)
        unc = _d.Uncertainty.uniform(args.rel_uncertainty)
        if args.kind == "csmc":
            poles = poles or list(_d.PAPER_CSMC_POLES)
            c = _d.csmc_manifold_coefficients(plant, poles, c4=args.c4)
            b = _d.csmc_bounds(plant, c, unc, args.fm_max)
            print_csmc(plant, poles, c, b, out)
            if args.out and not getattr(args, "quiet", False):
                print("note: --out is ignored for --kind csmc (no CSMC controller preset yet)",
                      file=sys.stderr)
            return 0
        lam, delta, delta_d = args.lam, args.delta, args.delta_d
        auto = None
        if args.auto:
            if poles:
                raise ConfigError("--poles", None, "--auto chooses the poles; give one or "
                                  "the other")
            auto = run_auto(args, rate_hz, box, unc, out, chain, notches=notches)
            if auto.best is None:
                print("piezoctl design: --auto found no design that meets the margin and the "
                      "voltage limit: widen the rate, shrink the box or lower --margin",
                      file=sys.stderr)
                return 1
            poles, lam, delta, delta_d = (list(auto.best.poles), auto.best.lam,
                                          auto.best.delta, auto.best.delta)
        poles = poles or list(_d.PAPER_ICSMC_POLES)
        design = _d.design_icsmc(
            plant, poles, lam=lam, delta=delta, delta_d=delta_d,
            uncertainty=unc, c4=args.c4, F_m_max=args.fm_max,
            name=args.name or (Path(args.out).stem if args.out else "icsmc_design"),
        )
        _file_refs(design, args.plant, Path(args.out).parent if args.out else None)
        c = design["manifold"]["c"]
        b = _d.icsmc_bounds(plant, c, unc, args.fm_max)
        if args.out and Path(args.out).exists() and not args.force:
            raise FileExistsError(f"{args.out} exists (pass --force to replace it)")
        print_icsmc(plant, poles, c, b, out)
        check = run_check(design, args, rate_hz, box, out, notches=notches)
        noise_refused: list[str] = []
        if chain is not None:
            noise_refused = run_noise(design, args, rate_hz, chain, out)
        # the chain checks the law written: with --feedforward the icsmc_ff file, its
        # reference smoothed and differentiated as sim and run give it
        chain_refused = run_chain_check(design, args, rate_hz, box, chain, out,
                                        args.ff_smooth if args.feedforward else None)
        design["checked"] = check.record()
        if chain is not None:
            design["checked"].update(_chain_record(chain, args))
            if "_chain" in design:
                design["checked"]["chain"] = design.pop("_chain")
            g = design.pop("_noise")
            design["checked"]["noise"] = {
                "u_rms_V": g.u_rms_V, "du_p99_V": g.du_p99_V, "tip_rms_ratio": g.tip_ratio,
                "current_rms_A": g.current_rms_a, "limit_u_rms_V": chain.u_noise_max}
        # as nominal_plant: a preset name, or a file relative to the written file's folder
        design["checked"]["plant"] = design["controller"]["nominal_plant"]
        if auto is not None:
            design["checked"]["auto"] = (
                f"seed {args.seed}, margin {auto.eps:g}, peak |u| <= {auto.u_max_V:g} V on a "
                f"{args.ref_amplitude * 1e6:g} um {args.ref_frequency:g} Hz sine "
                f"({auto.best.peak_u_V:.1f} V, peak error {auto.best.peak_err_rel:.2%})")
        refused = noise_refused + chain_refused
        if refused and args.force:
            design["checked"]["verdict"] = "failed (written with --force)"
        if (not check.ok or refused) and not args.force:
            why = "its check" if not check.ok else "the bench: " + "; ".join(refused)
            print(f"piezoctl design: {'not writing ' + args.out if args.out else 'refused'}: "
                  f"the design fails {why} (--force writes it anyway)", file=sys.stderr)
            return 1
        if args.feedforward:
            design = with_feedforward(design, args.ff_smooth)
        if args.out:
            path = _d.write_controller_toml(args.out, design, overwrite=args.force)
            if notches is not None:
                _write_notches(Path(path), notches, args)
            print(f"wrote {path}", file=out)
        if notches is not None:
            print("filter stage on u (--notch-from " + args.notch_from + "): " + (", ".join(
                f"notch {f:.2f} Hz ({0.2 * f:.1f} Hz wide, {args.notch_depth:g} dB)"
                for f, _ in notches) or "no resonance above "
                f"{_notch_above(args, plant):g} Hz"), file=out)
    except (ValueError, FileNotFoundError, FileExistsError, ConfigError,
            argparse.ArgumentTypeError) as exc:
        print(f"piezoctl design: error: {exc}", file=sys.stderr)
        return 2
    return 0

def _plant_from_frf(args: argparse.Namespace, out: TextIO) -> str:
    """``--frf DIR/frf.csv``: the linear model of ``--plant`` (the start and the geometry)
    fitted to the measurement by ``identify --frf``'s frequency-domain fit
    (:func:`piezoctl.analysis.frf_fit.fit_frf_file`), written as a plant file the design
    and its preset name: ``--out``'s folder / ``<stem>_plant.toml``, or a temporary file
    without ``--out``. Returns its path."""
    import tempfile

    import tomli_w

    from piezoctl.analysis.frf_fit import fit_frf_file, plant_document

    src = Path(args.frf)
    if not src.is_file():
        raise ConfigError("--frf", None, f"{src}: no such file")
    try:
        fit, geom = fit_frf_file(src, args.plant)
    except ValueError as exc:
        raise ConfigError("--frf", None, str(exc)) from None
    if args.out:
        path = Path(args.out).with_name(f"{Path(args.out).stem}_plant.toml")
    else:
        path = Path(tempfile.mkdtemp(prefix="design_frf_")) / "frf_plant.toml"
    path.parent.mkdir(parents=True, exist_ok=True)
    doc = plant_document(fit, geom, path.stem, f"fitted by piezoctl design --frf {src} "
                         f"(start and geometry {args.plant}; identify --frf's fit)")
    with open(path, "wb") as fh:
        tomli_w.dump(doc, fh)
    for i, md in enumerate(fit.modes, 1):
        print(f"frf fit, mode {i}: {md['f_hz']:.4f} Hz, zeta {md['zeta']:.5g}, static tip "
              f"per charge {md['tip_per_charge_m_per_c']:.6g} m/C", file=out)
    print(f"frf fit: {fit.lines[0]} tip + {fit.lines[1]} charge lines, rms "
          f"{fit.rms_db:.3g} dB, {fit.rms_deg:.3g} deg; plant: {path}", file=out)
    return str(path)


def _notch_above(args: argparse.Namespace, plant: PlantParams) -> float:
    """``--notch-above`` (default: twice the nominal plant's mode, the modelled one)."""
    return float(args.notch_above) if args.notch_above is not None else \
        2.0 * plant.natural_frequency_hz


def _notches(args: argparse.Namespace, plant: PlantParams, rate_hz: float) -> Any:
    """The notches ``--notch-from FRF.csv`` places (None without it): one per resonance of
    the measured tip response above :func:`_notch_above`, 0.2 f wide, ``--notch-depth``."""
    if getattr(args, "notch_from", None) is None:
        return None
    from piezoctl.laws.filters import notches_from_frf

    if not (math.isfinite(args.notch_depth) and args.notch_depth > 0):
        raise ConfigError("--notch-depth", None, f"must be > 0 dB, got {args.notch_depth!r}")
    above = _notch_above(args, plant)
    if not (math.isfinite(above) and above > 0):
        raise ConfigError("--notch-above", None, f"must be > 0 Hz, got {above!r}")
    if not Path(args.notch_from).is_file():
        raise ConfigError("--notch-from", None, f"{args.notch_from}: no such file (an frf.csv "
                          "of piezoctl frf)")
    try:
        return notches_from_frf(args.notch_from, rate_hz, above, depth_db=args.notch_depth)
    except ValueError as exc:
        raise ConfigError("--notch-from", None, str(exc)) from None


def _write_notches(path: Path, notches: Any, args: argparse.Namespace) -> None:
    """Append the ``[filter]`` table of the placed notches to the written preset."""
    from piezoctl.laws.filters import render_filter_table

    text = path.read_text()
    ran = ("the checks above ran with it, on every mode of the plant"
           if PlantParams.from_preset(args.plant).modes
           else "the checks above ran without it")
    path.write_text(text.rstrip("\n") + "\n\n# The filter stage on the command, placed by "
                    f"--notch-from on the measured resonances ({ran})\n"
                    + render_filter_table([(f, 0.2 * f) for f, _ in notches], args.notch_depth,
                                          str(args.notch_from)))


def _rate_and_box(args: argparse.Namespace) -> tuple[float, float | dict[str, float]]:
    """``--rate`` (default: ``--experiment``'s rate, else 10 kHz) and ``--box``."""
    import math

    from piezoctl.analysis.design.check import parse_box

    rate = args.rate
    if rate is None and args.experiment:
        from piezoctl_core.experiment import Experiment

        rate = Experiment.load(args.experiment).rate_hz
    from piezoctl_core.experiment import RATE_MAX_HZ, RATE_MIN_HZ

    rate = 1e4 if rate is None else rate
    if not (math.isfinite(rate) and RATE_MIN_HZ <= rate <= RATE_MAX_HZ):  # as experiments
        raise ConfigError("--rate", None, f"{rate:g} Hz is outside {RATE_MIN_HZ:g}.."
                          f"{RATE_MAX_HZ:g} Hz (the limits of an experiment's rate_hz)")
    try:
        box = parse_box(args.box)
    except ValueError as exc:
        raise ConfigError("--box", None, str(exc).removeprefix("--box: ")) from None
    if not (math.isfinite(args.margin) and 0 <= args.margin < 1):
        raise ConfigError("--margin", None, f"must be in [0, 1), got {args.margin!r}")
    return rate, box


def _check_delay(args: argparse.Namespace) -> None:
    """``--delay`` is a whole number of periods in 0..COMMAND_DELAY_MAX."""
    from piezoctl_core.experiment import COMMAND_DELAY_MAX

    if not 0 <= args.delay <= COMMAND_DELAY_MAX:
        raise ConfigError("--delay", None, f"must be 0..{COMMAND_DELAY_MAX} periods, got "
                          f"{args.delay!r}")


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Register the ``design`` subcommand (``func`` default: :func:`cmd_design`)."""
    p = add_command(subparsers, "design", cmd_design, help=HELP, description=DESCRIPTION)
    # a value such as "-4,-80,-1500,-2000" must not be taken for an option
    p._negative_number_matcher = _NEGATIVE_VALUE
    p.add_argument("--kind", choices=["icsmc", "csmc"], default="icsmc",
                   help="controller (default icsmc; csmc prints only)")
    p.add_argument("--plant", default="paper",
                   help="plant preset name or TOML path (default paper)")
    p.add_argument("--poles", nargs="+", metavar="P",
                   help="sliding poles in rad/s, comma separated, e.g. -4,-80,-1500,-2000 "
                   "(4 for icsmc, 3 for csmc; default: the paper's)")
    p.add_argument("--lambda", dest="lam", type=float, default=1e-5,
                   help="boundary layer thickness (default 1e-5)")
    p.add_argument("--delta", type=float, default=0.1, help="delta_1..4 (default 0.1)")
    p.add_argument("--delta-d", dest="delta_d", type=float, default=0.1,
                   help="delta_d (default 0.1)")
    p.add_argument("--c4", type=float, default=1.0, help="manifold scale c4 (default 1)")
    p.add_argument("--fm-max", dest="fm_max", type=float, default=1e-5,
                   help="disturbance bound, generalized force F_m in [0, FM] (default 1e-5)")
    p.add_argument("--rel-uncertainty", dest="rel_uncertainty", type=float, default=0.10,
                   help="relative bound on m, g, k, k1, k2, k3, L, R (default 0.10)")
    p.add_argument("--name", help="[controller] name (default: the output file's stem)")
    p.add_argument("--out", metavar="FILE", help="controller TOML to write (icsmc only)")
    p.add_argument("--frf", metavar="DIR/frf.csv", help="design on the plant fitted to this "
                   "piezoctl frf measurement (identify --frf's frequency-domain fit, started "
                   "from --plant, which gives m, phi(l), the patch, the modes kept and the "
                   "hysteresis; the path's delay and bench from DIR/frf.json); the fitted "
                   "plant is written beside --out as <stem>_plant.toml and the preset names "
                   "it")
    p.add_argument("--notch-from", metavar="FRF.csv", help="place a notch on each resonance "
                   "of a measured frequency response (piezoctl frf's frf.csv) above "
                   "--notch-above and write them as the preset's [filter] stage on the command "
                   "(0.2 f wide, --notch-depth deep); the checks run on the law without it, "
                   "or with it on a plant with [modes] (the loop with every mode)")
    p.add_argument("--notch-above", type=float, default=None, metavar="HZ",
                   help="--notch-from: only resonances above HZ (default twice the nominal "
                   "plant's mode)")
    p.add_argument("--notch-depth", type=float, default=40.0, metavar="DB",
                   help="--notch-from: depth of each notch (default 40 dB)")
    p.add_argument("--force", action="store_true",
                   help="overwrite FILE if it exists, and write it even when the check fails")
    p.add_argument("--rate", type=float, metavar="HZ",
                   help="control rate the design is checked at, 100..100000 as an "
                   "experiment's rate_hz (default: --experiment's, else 10000)")
    p.add_argument("--experiment", metavar="EXP",
                   help="experiment whose rate_hz is the default --rate")
    p.add_argument("--box", default="0.1", metavar="REL",
                   help="uncertainty box of the check: REL for every parameter (default 0.1 "
                   "= +-10 %%) or per parameter, e.g. m=0.3,k=0.3 (others nominal)")
    p.add_argument("--delay", type=int, default=0, metavar="N",
                   help="whole periods between sampling and the command taking effect, in "
                   "the check and in --auto (default 0: the command acts in its own period, "
                   "as in sim and on the target, whose servo ISR writes the DAC microseconds "
                   "after sampling). Use 1 for a host-in-the-loop real-time bench over a wire "
                   "(piezoctl run --clock realtime), which applies command k from the next "
                   "period boundary; the file records it ([checked] command_delay), sim "
                   "models it with [emulator] command_delay")
    p.add_argument("--bench", metavar="ideal|realistic|FILE.toml", default=None,
                   help="design for this bench (the emulator's and piezoctl run's --bench): "
                   "the amplifier's bandwidth, slew rate and gain, each channel's sensor noise "
                   "and quantisation, and the target front end's ranges (tip ±25.6 um, charge "
                   "±10.24 uC, current ±102.4 uA). The loop is closed through --observer; the "
                   "noise gains are printed, and a design whose noise alone breaks "
                   "--noise-limit, the slew rate or a range is refused (exit 1, nothing "
                   "written, unless --force). Default: ideal, no observer")
    p.add_argument("--loop", choices=["lockstep", "realtime", "target"], default=None,
                   help="the loop the design runs in, for its command delay: lockstep 0, "
                   "realtime 1 period (a host over a wire), target 0 (the servo writes the "
                   "DAC microseconds after the conversion). Default lockstep; --delay "
                   "overrides it")
    p.add_argument("--observer", metavar="PRESET", default=None,
                   help="observer preset (config/observers) the loop is closed through "
                   "(default paper_kalman when --bench is given; strong_kalman is matched to "
                   "paper_strong and the realistic bench's sensor noise)")
    p.add_argument("--noise-limit", dest="noise_limit", type=float, default=0.05,
                   metavar="V", help="with --bench: refuse a design whose sensor noise alone "
                   "drives u above this rms (default 0.05 V)")
    p.add_argument("--tip-noise-ratio", dest="tip_ratio", type=float, default=0.0,
                   metavar="X", help="with --bench: also refuse a design whose measured tip "
                   "rms at zero reference exceeds X times the tip sensor's (default 0: no "
                   "limit; --auto then treats it as a constraint)")
    p.add_argument("--popsize", type=int, default=None, metavar="N",
                   help="--auto: differential-evolution population per parameter (default "
                   "5; with --budget 1 --popsize 2 a quick search of a few seconds)")
    p.add_argument("--margin", type=float, default=0.0, metavar="EPS",
                   help="a corner passes when its spectral radius is <= 1 - EPS (default 0; "
                   "--auto: 1e-4)")
    p.add_argument("--auto", action="store_true",
                   help="choose the poles, lambda and delta by optimisation: the largest "
                   "bandwidth with every corner within the margin and the peak voltage on "
                   "the reference sine within 95 %% of the limit; on a plant with [modes] "
                   "the law is designed on its design model (mode 1 with the static "
                   "compliance of the higher modes) and every corner's loop with every mode "
                   "and the filter stage must be stable (docs/design.md)")
    p.add_argument("--feedforward", action="store_true",
                   help="write the feedforward ICSMC (kind icsmc_ff, with a [feedforward] "
                   "table: the inverse of the nominal plant along the reference, "
                   "docs/design.md) around the designed feedback; the check (--rate, --box) "
                   "is the feedback's, which the feedforward does not change. With or "
                   "without --auto")
    p.add_argument("--ff-smooth", dest="ff_smooth", type=float, default=SMOOTH_S,
                   metavar="S", help="--feedforward: time over which a reference jump or a "
                   f"sine start is smoothed (default {SMOOTH_S:g} s; 0: none)")
    p.add_argument("--seed", type=int, default=0, help="--auto: search seed (default 0)")
    p.add_argument("--budget", type=int, default=8, metavar="N",
                   help="--auto: differential-evolution generations (default 8)")
    p.add_argument("--ref-amplitude", dest="ref_amplitude", type=float, default=1e-5,
                   metavar="M", help="--auto: reference sine amplitude in m (default 1e-5)")
    p.add_argument("--ref-frequency", dest="ref_frequency", type=float, default=1.0,
                   metavar="HZ", help="--auto: reference sine frequency (default 1)")
    p.add_argument("--plot", metavar="PNG",
                   help="--auto: trade-off plot (default: next to --out, <stem>_tradeoff.png)")
    from piezoctl.cli_lab import add_output_options

    add_output_options(p)
    return p
