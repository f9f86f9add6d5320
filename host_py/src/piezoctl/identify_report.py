"""Validation and the report of ``piezoctl identify``: held-out time-domain fit %,
measured vs model frequency response, measured vs model hysteresis loops."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from piezoctl.identify import IdentResult, fit_percent

__all__ = ["simulate_log", "validate", "write_report"]


def simulate_log(plant_toml: str | Path, u: np.ndarray, Ts: float,
                 substeps: int = 4) -> np.ndarray:
    """Run the emulator's plant (with its hysteresis) on the recorded command sequence.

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
    """Fit % of y, Q, Qdot of the identified plant driven by a run's recorded u."""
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


def write_report(out: Path, res: IdentResult, runs: list, held: Any, plant_toml: Path,
                 summary: dict[str, Any]) -> None:
    """``out/frf.png`` (measured vs model u -> y), ``out/validation.png``,
    ``out/loops.png`` (f(Q) vs Q from the data vs the fitted MRC), ``out/identify.md``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from piezoctl_core.plant import linear_model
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
    lines = ["# piezoctl identify", "", f"plant written: `{plant_toml}`", "",
             "| combination | value | std. error |", "|---|---|---|"]
    lines += [f"| {k} | {v:.6g} | {s:.2g} |" for k, (v, s) in res.combos.items()]
    if "validation" in summary:
        v = summary["validation"]
        lines += ["", f"validation on `{v['source']}`: fit y {v['fit_y']:.2f} %, "
                  f"Q {v['fit_Q']:.2f} %, Qdot {v['fit_Qdot']:.2f} %"]
    lines += ["", "MRC elements (beta V m/C, e_rc V/m): "
              + json.dumps(list(zip(res.beta, res.e_rc)))]
    (out / "identify.md").write_text("\n".join(lines) + "\n")
