"""Validation and the report of ``piezoctl identify``: held-out time-domain fit %,
measured vs model frequency response, measured vs model hysteresis loops."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from piezoctl.analysis.identify import IdentResult, fit_percent, measured_loop
from piezoctl.analysis.identify_hysteresis import mrc_loop, pi_loop

__all__ = ["loop_curves", "simulate_log", "validate", "write_report"]


def simulate_log(plant_toml: str | Path, u: np.ndarray, Ts: float,
                 substeps: int = 4) -> np.ndarray:
    """Run the emulator's plant (with its hysteresis) on the recorded command sequence.

    Parameters
    ----------
    plant_toml : str or Path
        The identified plant file.
    u : numpy.ndarray
        The recorded command [V] per sample.
    Ts : float
        Sample period [s].
    substeps : int, optional
        RK4 substeps per period.

    Returns
    -------
    numpy.ndarray, shape (n, 3)
        y, Q, Qdot at the sample instants (the state before each command, as logged).
    """
    from piezoctl_emulator.plant import Plant
    from piezoctl_emulator.presets import load_plant

    params, hyst = load_plant(str(Path(plant_toml).resolve()))
    plant = Plant(params, hyst, Ts, substeps=substeps)
    plant.reset()
    out = np.empty((u.size, 3))
    for i, v in enumerate(u):
        x = plant.x
        out[i] = (params.phi_l * x[0], x[2], x[3])
        plant.step(float(v))
    return out


def validate(plant_toml: Path, run: dict[str, np.ndarray]) -> dict[str, float]:
    """Fit % of y, Q, Qdot of the identified plant driven by a run's recorded u.

    Parameters
    ----------
    plant_toml : Path
        The identified plant file.
    run : dict of str to numpy.ndarray
        A run's columns (``t, u, y, Q, Qdot``).
    """
    Ts = float(run["t"][1] - run["t"][0])
    sim = simulate_log(plant_toml, run["u"], Ts)
    return {"fit_y": fit_percent(run["y"], sim[:, 0]), "fit_Q": fit_percent(run["Q"], sim[:, 1]),
            "fit_Qdot": fit_percent(run["Qdot"], sim[:, 2]),
            "source": str(run["source"])}


def _frf(u: np.ndarray, y: np.ndarray, Ts: float) -> tuple[np.ndarray, np.ndarray]:

    from scipy import signal

    nper = min(u.size, int(round(2.0 / Ts)))
    f, Puu = signal.welch(u, fs=1 / Ts, nperseg=nper)
    _, Puy = signal.csd(u, y, fs=1 / Ts, nperseg=nper)
    return f, Puy / np.where(Puu > 0, Puu, np.inf)


def loop_curves(res: IdentResult, run: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Hysteresis loops along one run: ``Q``, the ``measured`` element voltage
    (:func:`piezoctl.analysis.identify.measured_loop`) and each fitted model class's ``k2 Q + f(Q)``
    on the measured Q (``MRC``; ``PI`` when it was fitted), from the virgin state.

    Parameters
    ----------
    res : IdentResult
        The fit.
    run : dict of str to numpy.ndarray
        A run's columns (:func:`piezoctl.analysis.identify.load_run`).
    """
    Q, v = measured_loop(res, run)
    k2 = res.combos["k2"][0]
    Qr = run["Q"]
    out = {"Q": Q, "measured": v,
           "MRC": mrc_loop(Qr, res.area, res.h_p, k2, res.beta, res.e_rc)[1:-1]}
    if res.pi_widths:
        out["PI"] = pi_loop(Qr, res.area, res.h_p, res.pi_k2, res.pi_widths,
                            res.pi_weights)[1:-1]
    return out


def _loops_png(path: Path, res: IdentResult, runs: list) -> list[str]:
    """Measured vs model loops on the run with the largest charge; the report's lines."""
    import matplotlib.pyplot as plt

    run = max(runs, key=lambda r: float(np.max(np.abs(r["Q"]))))
    c = loop_curves(res, run)
    Q, models = c["Q"], [k for k in ("MRC", "PI") if k in c]
    # the hysteretic part is a few % of the voltage: also plot it less the measured
    # loop's least-squares line through the origin
    slope = float(Q @ c["measured"] / (Q @ Q)) if np.any(Q) else 0.0
    fig, ax = plt.subplots(1, 2, figsize=(11, 4.5))
    for a, sub in ((ax[0], 0.0), (ax[1], slope)):
        a.plot(1e6 * Q, c["measured"] - sub * Q, lw=2.5, color="0.6", label="measured")
        for k, style in zip(models, ("--", ":")):
            a.plot(1e6 * Q, c[k] - sub * Q, style, label=f"{k} fit")
        a.set_xlabel("Q [uC]")
    ax[0].set_ylabel("k2 Q + f(Q) [V]")
    ax[1].set_ylabel(f"less {slope:.4g} V/C x Q [V]")
    ax[0].legend()
    ax[0].set_title("hysteresis element: V - L Q'' - R Q' - (k3/phi) y")
    ax[1].set_title("the hysteretic part")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    lines = ["", f"hysteresis loops: `{path.name}` (run `{run['source']}`; measured = "
             "V - L Q'' - R Q' - (k3/phi) y with the fitted values)", "",
             "| model | max abs(model - measured) [V] | rms [V] |", "|---|---|---|"]
    for k in models:
        e = c[k] - c["measured"]
        lines.append(f"| {k} | {np.max(np.abs(e)):.4g} | {np.sqrt(np.mean(e**2)):.4g} |")
    return lines


def write_report(out: Path, res: IdentResult, runs: list, held: Any, plant_toml: Path,
                 summary: dict[str, Any], plant_name: Path | None = None) -> None:
    """``out/frf.png`` (measured vs model u -> y), ``out/validation.png``,
    ``out/loops.png`` (measured vs MRC and PI loops), ``out/identify.md``.
    ``plant_name``: the plant file the report names (default ``plant_toml``, the file read;
    ``identify`` reads a partial file that is moved there once complete).

    Parameters
    ----------
    out : Path
        The report folder.
    res : IdentResult
        The fit.
    runs : list of dict
        The runs fitted (their columns).
    held : dict or None
        The held-out validation run, if any.
    plant_toml : Path
        The plant file read for the simulations.
    summary : dict
        The figures of ``identify.json`` (combinations, fit %, warnings).
    plant_name : Path, optional
        The plant file the report names (default ``plant_toml``, the file read; ``identify``
        reads a partial file that is moved there once complete).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from piezoctl_core.plant_model import linear_model
    from piezoctl_emulator.presets import load_plant

    out.mkdir(parents=True, exist_ok=True)
    params, hyst = load_plant(str(Path(plant_toml).resolve()))
    run = runs[0]
    Ts = float(run["t"][1] - run["t"][0])
    f, H = _frf(run["u"], run["y"], Ts)
    k2x = hyst.slope_at_origin() if hyst is not None else 0.0
    A, B, _ = linear_model(params, k2_extra=k2x)
    C = np.array([[params.phi_l, 0, 0, 0]])
    sel = (f > 0.5) & (f < 0.4 / Ts)
    Hm = np.array([(C @ np.linalg.solve(2j * np.pi * fk * np.eye(4) - A, B))[0, 0]
                   for fk in f[sel]])
    fig, ax = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    ax[0].loglog(f[sel], np.abs(H[sel]), label="measured (Welch)")
    ax[0].loglog(f[sel], np.abs(Hm), "--", label="identified model")
    ax[0].set_ylabel("|y/V| [m/V]")
    ax[0].legend()
    ax[1].semilogx(f[sel], np.degrees(np.angle(H[sel])))
    ax[1].semilogx(f[sel], np.degrees(np.angle(Hm)), "--")
    ax[1].set_ylabel("phase [deg]")
    ax[1].set_xlabel("f [Hz]")
    fig.savefig(out / "frf.png", dpi=100)
    plt.close(fig)
    val = held if held is not None else run
    sim = simulate_log(plant_toml, val["u"], Ts)
    fig, ax = plt.subplots(figsize=(8, 4))
    ax.plot(val["t"], val["y"], label="measured")
    ax.plot(val["t"], sim[:, 0], "--", label="model")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("y [m]")
    ax.legend()
    fig.savefig(out / "validation.png", dpi=100)
    plt.close(fig)
    lines = ["# piezoctl identify", "", f"plant written: `{plant_name or plant_toml}`", "",
             "| combination | value | std. error |", "|---|---|---|"]
    lines += [f"| {k} | {v:.6g} | {s:.2g} |" for k, (v, s) in res.combos.items()]
    if "validation" in summary:
        v = summary["validation"]
        lines += ["", f"validation on `{v['source']}`"
                  f"{'' if v.get('held_out', True) else ' (a fitting run, not held out)'}: "
                  f"fit y {v['fit_y']:.2f} %, Q {v['fit_Q']:.2f} %, Qdot {v['fit_Qdot']:.2f} %"]
    warnings = summary.get("warnings") or []
    lines += ["", "## Warnings: what the data cannot identify", ""]
    lines += [f"- {w}" for w in warnings] or ["none (standard errors, open loop, excitation "
                                              "band: docs/identification.md)"]
    lines += ["", "MRC elements (beta V m/C, e_rc V/m): "
              + json.dumps(list(zip(res.beta, res.e_rc)))]
    if res.pi_widths:
        lines += ["", f"Prandtl-Ishlinskii comparison: {len(res.pi_widths)} plays, small-signal "
                  f"slope {res.pi_k2:.6g} V/C (k2 included), weights in identify.json"]
    lines += _loops_png(out / "loops.png", res, runs)
    (out / "identify.md").write_text("\n".join(lines) + "\n")
