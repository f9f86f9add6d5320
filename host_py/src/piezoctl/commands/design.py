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
from typing import TextIO

from piezoctl_core.config import ConfigError
from piezoctl_core.plant import PlantParams

from piezoctl import design as _d
from piezoctl.commands._common import add_command
from piezoctl.design.ffref import SMOOTH_S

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
        The bounds (:func:`piezoctl.design.bounds.icsmc_bounds`).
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
        The bounds (:func:`piezoctl.design.bounds.csmc_bounds`).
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
        check_plant(args.plant)
        plant = PlantParams.from_preset(args.plant)
        rate_hz, box = _rate_and_box(args)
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
            auto = run_auto(args, rate_hz, box, unc, out, chain)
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
        check = run_check(design, args, rate_hz, box, out)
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
            print(f"wrote {path}", file=out)
    except (ValueError, FileNotFoundError, FileExistsError, ConfigError,
            argparse.ArgumentTypeError) as exc:
        print(f"piezoctl design: error: {exc}", file=sys.stderr)
        return 2
    return 0


def with_feedforward(design: dict, smooth_s: float) -> dict:
    """The ICSMC ``design`` as the feedforward ICSMC, kind ``icsmc_ff``: the same tables and a
    ``[feedforward]`` table with the inverse's model (the design's nominal plant) and the
    smoothing time of the reference (:mod:`piezoctl.controller_ff`). The ideal-bench check
    and the noise gains are the feedback's (the feedforward adds a function of the reference
    alone: the loop's linearization is the same); the chain check (:func:`run_chain_check`)
    runs this law, along the feedforward's smoothed reference.

    Parameters
    ----------
    design : dict
        The tables of :func:`piezoctl.design.design_icsmc`, plant references resolved.
    smooth_s : float
        ``[feedforward] smooth_s`` [s], >= 0.

    Returns
    -------
    dict
        A new design; ``design`` is not changed.
    """
    ff = {k: dict(v) for k, v in design.items()}
    head = ff["controller"]
    head["kind"] = "icsmc_ff"
    head["description"] = (f"{head.get('description', 'ICSMC')}, with the reference "
                           "feedforward (the inverse of the nominal model along the reference)")
    ff["feedforward"] = {"model": head["nominal_plant"], "smooth_s": float(smooth_s)}
    return ff


def _chain(args: argparse.Namespace, rate_hz: float):
    """The bench and observer of ``--bench`` / ``--loop`` / ``--observer`` as a
    :class:`~piezoctl.design.auto.ChainSpec` (None: the ideal bench with no observer, the
    design as before)."""
    from piezoctl.design.auto import ChainSpec
    from piezoctl.design.noise import LOOP_DELAY, load_bench, obs_fhat_slope
    from piezoctl.observer import load_observer_design

    bench_spec = args.bench
    observer = args.observer
    if bench_spec in (None, "ideal") and observer is None:
        if args.loop not in (None, "lockstep") and args.delay == 0:
            args.delay = LOOP_DELAY.get(args.loop, 0)
        return None
    if observer is None:
        observer = "paper_kalman"
    loop = args.loop or "lockstep"
    if loop not in LOOP_DELAY:
        raise ConfigError("--loop", None, f"must be one of {', '.join(LOOP_DELAY)}, got {loop!r}")
    delay = args.delay if args.delay else None
    try:
        bench = load_bench(bench_spec, loop, delay, rate_hz)
    except ValueError as exc:
        msg = str(exc)
        raise ConfigError("--bench", None, msg.removeprefix("--bench: ")) from None
    args.delay = bench.delay
    for opt, v in (("--noise-limit", args.noise_limit), ("--tip-noise-ratio", args.tip_ratio)):
        if not (math.isfinite(v) and v >= 0):
            raise ConfigError(opt, None, f"must be a finite number >= 0, got {v!r}")
    try:
        obs = load_observer_design(observer, 1.0 / rate_hz)
    except (ValueError, FileNotFoundError) as exc:
        raise ConfigError("--observer", None, f"{observer!r}: {exc}") from None
    args.observer = observer
    return ChainSpec(bench, obs, obs_fhat_slope(obs), args.noise_limit, args.tip_ratio)


def _chain_record(chain, args: argparse.Namespace) -> dict[str, object]:
    """``[checked]`` entries of the bench: which bench, loop and observer."""
    return {"bench": str(chain.bench.label), "loop": args.loop or "lockstep",
            "observer": str(args.observer)}


def run_noise(design: dict, args: argparse.Namespace, rate_hz: float, chain,
              out: TextIO) -> list[str]:
    """Noise gains of ``design`` with the bench and observer of ``chain``
    (:mod:`piezoctl.design.noise`); prints them, records them in ``design["noise"]`` for
    ``[checked]``, returns the reasons to refuse (empty: none).

    Parameters
    ----------
    design : dict
        The design.
    args : argparse.Namespace
        The parsed ``piezoctl design`` command line.
    rate_hz : float
        Control rate [Hz].
    chain : ChainSpec
        The bench and observer.
    out : TextIO
        Where to print.
    """
    import tempfile

    from piezoctl.controller import load_controller
    from piezoctl.design.noise import controller_noise_gains, limits_text

    Ts = 1.0 / rate_hz
    with tempfile.TemporaryDirectory() as tmp:
        tmp_design = {k: dict(v) for k, v in design.items()}
        _file_refs(tmp_design, args.plant, None)
        path = _d.write_controller_toml(Path(tmp) / "candidate.toml", tmp_design)
        g = controller_noise_gains(lambda: load_controller(path, Ts),
                                   _plant_ref(args.plant, absolute=True), Ts, chain.observer,
                                   chain.bench)
    sn = chain.bench.sensor_rms()
    fe = chain.bench.front_end
    print(f"noise on bench {chain.bench.label} ({args.loop or 'lockstep'}, "
          f"{chain.bench.delay}-period delay) through observer {args.observer}: sensor rms "
          f"tip {sn['tip'] * 1e9:.3g} nm, charge {sn['charge'] * 1e9:.3g} nC, current "
          f"{sn['current'] * 1e6:.3g} uA", file=out)
    per = ", ".join(f"{k} {v['u_rms_V'] * 1e3:.3g}" for k, v in g.per_channel.items())
    print(f"  u {g.u_rms_V * 1e3:.4g} mV rms (per channel, mV: {per}); |du| p99 "
          f"{g.du_p99_V:.3g} V (slew {chain.bench.slew_per_sample(Ts):.3g} V/period); tip "
          f"{g.tip_meas_rms_m * 1e9:.3g} nm rms measured"
          + (f" = {g.tip_ratio:.3f}x the sensor" if math.isfinite(g.tip_ratio) else "") +
          " "
          f"(true tip {g.tip_rms_m * 1e9:.3g} nm); current {g.current_rms_a * 1e6:.3g} uA "
          f"rms of ±{fe.current_a * 1e6:.4g} uA; loop spectral radius "
          f"{g.spectral_radius:.6f}", file=out)
    refused = limits_text(g, chain.bench, Ts, chain.u_noise_max)
    if chain.tip_ratio_max and g.tip_ratio > chain.tip_ratio_max:
        refused.append(f"tip rms {g.tip_ratio:.3g}x the sensor noise (limit "
                       f"{chain.tip_ratio_max:g}x, --tip-noise-ratio)")
    for r in refused:
        print(f"  refused: {r}", file=out)
    design["_noise"] = g
    return refused


def run_chain_check(design: dict, args: argparse.Namespace, rate_hz: float, box,
                    chain, out: TextIO, ff_smooth: float | None = None) -> list[str]:
    """Hook for the one check through the chain (issue 20 point 3): when
    :mod:`piezoctl.robust_chain` is there, every corner of ``box`` through the observer and
    the bench's devices; the reasons to refuse (empty: it passed, or the chain check is not
    available: then the design is checked by :mod:`piezoctl.robust` as before).
    ``ff_smooth`` (``--feedforward``): the law checked is :func:`with_feedforward` of
    ``design`` with that smoothing time, the file ``design`` writes.

    Parameters
    ----------
    design : dict
        The design (:func:`piezoctl.design.icsmc.design_icsmc`).
    args : argparse.Namespace
        The parsed ``piezoctl design`` command line.
    rate_hz : float
        Control rate [Hz].
    box : float or dict of str to float
        The uncertainty box.
    chain : ChainSpec
        The bench and observer.
    out : TextIO
        Where to print.
    ff_smooth : float, optional
        ``--feedforward``'s smoothing time [s].
    """
    if chain is None:
        return []
    try:
        from piezoctl import robust_chain  # noqa: F401
    except ImportError:
        return []
    fn = getattr(robust_chain, "design_check", None)
    if fn is None:
        return []
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        tmp_design = {k: dict(v) for k, v in design.items() if not k.startswith("_")}
        _file_refs(tmp_design, args.plant, None)
        if ff_smooth is not None:
            tmp_design = with_feedforward(tmp_design, ff_smooth)
        path = _d.write_controller_toml(Path(tmp) / "candidate.toml", tmp_design)
        res = fn(path, _plant_ref(args.plant, absolute=True), rate_hz=rate_hz, box=box,
                 bench=chain.bench.label, observer=args.observer, delay=chain.bench.delay)
    line = getattr(res, "summary", lambda: str(res))()
    law = ("" if ff_smooth is None else f" of the feedforward law (the step smoothed over "
           f"{ff_smooth:g} s, as sim and run)")
    print(f"chain check{law} (piezoctl robust --bench {chain.bench.label} --observer "
          f"{args.observer}: every corner's seeded 10 um step through the devices and the "
          f"observer, and its linearization): {line}", file=out)
    bad = list(getattr(res, "refusals", lambda: [])())
    for b in bad:
        print(f"  refused by the chain check: {b}", file=out)
    design["_chain"] = line
    return bad


def run_auto(args: argparse.Namespace, rate_hz: float, box, unc, out: TextIO, chain=None):
    """``--auto``: :func:`piezoctl.design.auto.auto_design`, its trade-off table and plot.

    Parameters
    ----------
    args : argparse.Namespace
        The parsed ``piezoctl design`` command line.
    rate_hz : float
        Control rate [Hz].
    box : float or dict of str to float
        The uncertainty box (``--rel-uncertainty``).
    unc : Uncertainty
        The same box for the bounds.
    out : TextIO
        Where to print.
    chain : ChainSpec, optional
        The bench and observer of ``--bench`` (None: the ideal bench).
    """
    from piezoctl_core.experiment import Reference

    from piezoctl.design.auto import auto_design, plot_tradeoff

    for opt, v in (("--ref-amplitude", args.ref_amplitude), ("--ref-frequency", args.ref_frequency)):
        if not (math.isfinite(v) and v > 0):
            raise ConfigError(opt, None, f"must be a finite number > 0, got {v!r}")
    if not 1 <= args.budget <= 200:
        raise ConfigError("--budget", None, f"must be in 1..200, got {args.budget!r}")
    if args.popsize is not None and not 1 <= args.popsize <= 50:
        raise ConfigError("--popsize", None, f"must be in 1..50, got {args.popsize!r}")
    # on a bench the default margin is 1e-3 (slowest mode 10 rad/s at 10 kHz): a slower
    # mode leaves the start transient of the constant beta_bar offset in every run
    eps = args.margin if args.margin > 0 else (1e-3 if chain is not None else 1e-4)
    ref = Reference("sine", args.ref_amplitude, 0.0, args.ref_frequency)
    res = auto_design(_plant_ref(args.plant, absolute=True), rate_hz, box, eps=eps,
                      reference=ref, duration=max(2.0, 2.0 / args.ref_frequency),
                      seed=args.seed, maxiter=args.budget,
                      design_kw={"uncertainty": unc, "F_m_max": args.fm_max, "c4": args.c4},
                      delay=args.delay, chain=chain, popsize_override=args.popsize,
                      ff_smooth=args.ff_smooth if args.feedforward else None)
    feas = sum(res.feasible(c) for c in res.candidates)
    dly = f" with a {args.delay}-period command delay" if args.delay else ""
    if chain is not None:
        dly += (f" on bench {chain.bench.label} through observer {args.observer} (u noise "
                f"<= {chain.u_noise_max * 1e3:g} mV rms"
                + (f", tip <= {chain.tip_ratio_max:g}x the sensor" if chain.tip_ratio_max
                   else "") + ", 3 sigma of du within the slew, noise within the ranges)")
    print(f"--auto{dly}: {len(res.candidates)} candidates evaluated, {feas} feasible (every corner "
          f"spectral radius <= {1 - eps:.6g}, peak |u| <= {res.u_max_V:g} V, no rail on the "
          f"{args.ref_amplitude * 1e6:g} um {args.ref_frequency:g} Hz sine); trade-off:", file=out)
    print(res.table(), file=out)
    plot = Path(args.plot) if args.plot else (
        Path(args.out).with_name(Path(args.out).stem + "_tradeoff.png") if args.out else None)
    if plot is not None:
        print(f"trade-off plot: {plot_tradeoff(res, plot)}", file=out)
    return res


def _rate_and_box(args: argparse.Namespace) -> tuple[float, float | dict[str, float]]:
    """``--rate`` (default: ``--experiment``'s rate, else 10 kHz) and ``--box``."""
    import math

    from piezoctl.design.check import parse_box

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


def run_check(design: dict, args: argparse.Namespace, rate_hz: float,
              box: float | dict[str, float], out: TextIO):
    """Write ``design`` to a temporary file, check it (:mod:`piezoctl.design.check`), print
    the verdict, the failing corners and what to change; returns the
    :class:`~piezoctl.design.check.DesignCheck`.

    Parameters
    ----------
    design : dict
        The design.
    args : argparse.Namespace
        The parsed ``piezoctl design`` command line.
    rate_hz : float
        Control rate [Hz].
    box : float or dict of str to float
        The uncertainty box.
    out : TextIO
        Where to print.
    """
    import tempfile

    from piezoctl.design.check import check_controller_design

    with tempfile.TemporaryDirectory() as tmp:
        tmp_design = {k: dict(v) for k, v in design.items()}
        _file_refs(tmp_design, args.plant, None)
        path = _d.write_controller_toml(Path(tmp) / "candidate.toml", tmp_design)
        check = check_controller_design(path, _plant_ref(args.plant, absolute=True), rate_hz,
                                        box, eps=args.margin, delay=args.delay)
    print(check.verdict_line(), file=out)
    bad = check.failing()
    for corner in bad[:10]:
        print(f"  failing corner #{corner.index} {corner.label()}: spectral radius "
              f"{corner.spectral_radius:.6f}", file=out)
    if len(bad) > 10:
        print(f"  ... and {len(bad) - 10} more failing corners", file=out)
    for tip in check.advice():
        print(f"  to change: {tip}", file=out)
    return check


def _file_refs(design: dict, plant: str, folder: Path | None) -> None:
    """The plant and hysteresis references of ``design`` as its file will resolve them:
    preset names unchanged, files relative to ``folder`` (the output's; None: absolute)."""
    import os

    from piezoctl_core.config import is_path, resolve_preset

    def ref(p: Path) -> str:
        return str(p.resolve()) if folder is None else os.path.relpath(p.resolve(), folder)

    if not is_path(plant):
        design["controller"]["nominal_plant"] = plant
        return
    plant_file = Path(plant).resolve()
    design["controller"]["nominal_plant"] = ref(plant_file)
    hyst = design["hysteresis_estimate"].get("preset")
    if hyst and is_path(hyst):
        design["hysteresis_estimate"]["preset"] = ref(
            resolve_preset("hysteresis", hyst, base=plant_file.parent))


def _plant_ref(plant: str, absolute: bool = False) -> str:
    """A plant preset name as is; a plant file as its (absolute) path."""
    p = Path(plant)
    if p.suffix == ".toml" or p.exists():
        return str(p.resolve()) if absolute else str(p)
    return plant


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
                   "the reference sine within 95 %% of the limit")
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
