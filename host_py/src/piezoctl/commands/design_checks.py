"""The checks ``piezoctl design`` runs on a candidate before it writes it: the ideal-bench
check (:func:`run_check`), the noise on a bench (:func:`run_noise`), the chain check
(:func:`run_chain_check`), the ``--auto`` search (:func:`run_auto`), and the feedforward
form of a design (:func:`with_feedforward`)."""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import TextIO

from piezoctl_core.config import ConfigError

from piezoctl.analysis import design as _d

__all__ = ["run_auto", "run_chain_check", "run_check", "run_noise", "with_feedforward"]


def with_feedforward(design: dict, smooth_s: float) -> dict:
    """The ICSMC ``design`` as the feedforward ICSMC, kind ``icsmc_ff``: the same tables and a
    ``[feedforward]`` table with the inverse's model (the design's nominal plant) and the
    smoothing time of the reference (:mod:`piezoctl.laws.icsmc_ff`). The ideal-bench check
    and the noise gains are the feedback's (the feedforward adds a function of the reference
    alone: the loop's linearization is the same); the chain check (:func:`run_chain_check`)
    runs this law, along the feedforward's smoothed reference.

    Parameters
    ----------
    design : dict
        The tables of :func:`piezoctl.analysis.design.design_icsmc`, plant references resolved.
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
    :class:`~piezoctl.analysis.design.auto.ChainSpec` (None: the ideal bench with no observer, the
    design as before)."""
    from piezoctl.analysis.design.auto import ChainSpec
    from piezoctl.analysis.design.noise import LOOP_DELAY, load_bench, obs_fhat_slope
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
    (:mod:`piezoctl.analysis.design.noise`); prints them, records them in ``design["noise"]`` for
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

    from piezoctl.analysis.design.noise import controller_noise_gains, limits_text
    from piezoctl.laws.controller import load_controller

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
    :mod:`piezoctl.analysis.robust_chain` is there, every corner of ``box`` through the observer and
    the bench's devices; the reasons to refuse (empty: it passed, or the chain check is not
    available: then the design is checked by :mod:`piezoctl.analysis.robust` as before).
    ``ff_smooth`` (``--feedforward``): the law checked is :func:`with_feedforward` of
    ``design`` with that smoothing time, the file ``design`` writes.

    Parameters
    ----------
    design : dict
        The design (:func:`piezoctl.analysis.design.icsmc.design_icsmc`).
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
        from piezoctl.analysis import robust_chain  # noqa: F401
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


def run_auto(args: argparse.Namespace, rate_hz: float, box, unc, out: TextIO, chain=None,
             notches=None):
    """``--auto``: :func:`piezoctl.analysis.design.auto.auto_design`, its trade-off table and plot.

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
    notches : list of (float, Section), optional
        ``--notch-from``'s notches: on a plant with higher modes the search's loop with
        every mode has them, as the check after it.
    """
    from piezoctl_core.experiment import Reference

    from piezoctl.analysis.design.auto import auto_design
    from piezoctl.analysis.design.auto_plot import plot_tradeoff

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
                      ff_smooth=args.ff_smooth if args.feedforward else None,
                      sections=[sec for _, sec in notches] if notches else None)
    feas = sum(res.feasible(c) for c in res.candidates)
    dly = f" with a {args.delay}-period command delay" if args.delay else ""
    if chain is not None:
        dly += (f" on bench {chain.bench.label} through observer {args.observer} (u noise "
                f"<= {chain.u_noise_max * 1e3:g} mV rms"
                + (f", tip <= {chain.tip_ratio_max:g}x the sensor" if chain.tip_ratio_max
                   else "") + ", 3 sigma of du within the slew, noise within the ranges)")
    modes = ("" if not any(math.isfinite(c.modal_rho) for c in res.candidates) else
             ", the loop with every mode of the beam"
             + (" and the filter stage" if notches else "") + " < 1 at every corner")
    print(f"--auto{dly}: {len(res.candidates)} candidates evaluated, {feas} feasible (every corner "
          f"spectral radius <= {1 - eps:.6g}{modes}, peak |u| <= {res.u_max_V:g} V, no rail on "
          f"the {args.ref_amplitude * 1e6:g} um {args.ref_frequency:g} Hz sine); trade-off:",
          file=out)
    print(res.table(), file=out)
    plot = Path(args.plot) if args.plot else (
        Path(args.out).with_name(Path(args.out).stem + "_tradeoff.png") if args.out else None)
    if plot is not None:
        print(f"trade-off plot: {plot_tradeoff(res, plot)}", file=out)
    return res


def run_check(design: dict, args: argparse.Namespace, rate_hz: float,
              box: float | dict[str, float], out: TextIO, notches=None):
    """Write ``design`` to a temporary file, check it (:mod:`piezoctl.analysis.design.check`), print
    the verdict, the failing corners and what to change; returns the
    :class:`~piezoctl.analysis.design.check.DesignCheck`. On a plant with higher modes the
    check's loop has every mode and, with ``notches`` (``--notch-from``), the filter stage
    the file will have; on a single-mode plant the law is checked without it, as before.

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
    notches : list of (float, float), optional
        The notches of ``--notch-from`` (frequency [Hz], depth), written as the [filter].
    """
    import tempfile

    from piezoctl_core.plant import PlantParams

    from piezoctl.analysis.design.check import check_controller_design
    from piezoctl.laws.filters import render_filter_table

    with tempfile.TemporaryDirectory() as tmp:
        tmp_design = {k: dict(v) for k, v in design.items()}
        _file_refs(tmp_design, args.plant, None)
        path = _d.write_controller_toml(Path(tmp) / "candidate.toml", tmp_design)
        if notches and PlantParams.from_preset(_plant_ref(args.plant, absolute=True)).modes:
            path = Path(path)
            path.write_text(path.read_text(encoding="utf-8").rstrip("\n") + "\n\n"
                            + render_filter_table([(f, 0.2 * f) for f, _ in notches],
                                                  args.notch_depth, str(args.notch_from)),
                            encoding="utf-8")
        check = check_controller_design(path, _plant_ref(args.plant, absolute=True), rate_hz,
                                        box, eps=args.margin, delay=args.delay)
    print(check.verdict_line(), file=out)
    bad = check.failing()
    for corner in bad[:10]:
        modal = ("" if not math.isfinite(corner.modal_spectral_radius) else
                 f", with every mode {corner.modal_spectral_radius:.6f} (pole at "
                 f"{corner.worst_pole_hz:.4g} Hz)")
        print(f"  failing corner #{corner.index} {corner.label()}: spectral radius "
              f"{corner.spectral_radius:.6f}{modal}", file=out)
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

