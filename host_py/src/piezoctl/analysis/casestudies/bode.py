"""Fig. 7 and ``[analysis] kind = "bode"`` experiments: the Bode diagram of the sliding
dynamics (eqs. 29-30), its metrics and plot; :func:`run_analysis` is what ``piezoctl sim``
calls for an analysis experiment.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from pathlib import Path

import numpy as np
from piezoctl_core.config import Table, load_toml
from piezoctl_core.plant import PlantParams


def bode_data(exp) -> dict[str, np.ndarray]:
    """Signal (r_d -> y) and disturbance (F_m -> y) responses of eq. (29)-(30).

    A_sm from :func:`piezoctl.analysis.design.sliding_matrix` with the experiment's plant and the
    manifold c1..c5 of its controller; B_sm = [[0, 0], [0, 1/m], [0, 0], [1, 0]]
    (columns r_d, F_m), C_sm = [phi, 0, 0, 0].
    """
    from piezoctl_emulator.presets import load_plant

    from piezoctl.analysis.design import sliding_matrix

    plant = PlantParams.from_preset(exp.plant)
    c = _manifold(exp.controller)
    A = sliding_matrix(plant, c)
    B = np.array([[0.0, 0.0], [0.0, 1.0 / plant.m], [0.0, 0.0], [1.0, 0.0]])
    C = np.array([[plant.phi_l, 0.0, 0.0, 0.0]])
    a = exp.analysis or {"f_min_hz": 0.01, "f_max_hz": 1000.0, "n_points": 400}
    f = np.logspace(math.log10(a["f_min_hz"]), math.log10(a["f_max_hz"]), a["n_points"])
    w = 2 * np.pi * f
    out: dict[str, np.ndarray] = {"f_hz": f, "poles": np.linalg.eigvals(A)}
    # H(jw) = C (jw I - A)^-1 B, solved directly (a transfer-function detour is ill-conditioned)
    H = np.array([(C @ np.linalg.solve(1j * wk * np.eye(4) - A, B))[0] for wk in w])
    out["H_r"], out["H_F"] = H[:, 0], H[:, 1]
    # reference: the uncontrolled shunted plant (u = 0), F_m -> y (hysteresis slope at 0)
    params, hyst = load_plant(exp.plant)
    Ao, _, Do = params.linear_model(hyst.slope_at_origin() if hyst is not None else 0.0)
    Co = np.array([[params.phi_l, 0.0, 0.0, 0.0]])
    out["H_F_open"] = np.array([(Co @ np.linalg.solve(1j * wk * np.eye(4) - Ao, Do))[0, 0]
                                for wk in w])
    return out


def _manifold(controller: str) -> list[float]:
    from piezoctl_core.config import resolve_preset

    path = resolve_preset("controllers", controller)
    return Table(load_toml(path), path).sub("manifold").numbers("c", 5)


def bode_metrics(b: Mapping[str, np.ndarray]) -> dict[str, float]:
    """The numbers the Fig. 7 claims are judged on (gains, bandwidth, slopes, poles)."""
    f, hr, hf = b["f_hz"], np.abs(b["H_r"]), np.abs(b["H_F"])
    below = np.nonzero(hr < 10 ** (-3 / 20))[0]
    err = np.abs(1 - b["H_r"])  # tracking error |e|/|r| of the sliding dynamics
    e10 = np.nonzero(err >= 0.10)[0]
    return {
        "signal_gain_fmin_dB": float(20 * np.log10(hr[0])),
        "signal_gain_fmax_dB": float(20 * np.log10(hr[-1])),
        "signal_bandwidth_3dB_hz": float(f[below[0]]) if below.size else math.nan,
        "signal_peak_gain_dB": float(20 * np.log10(hr.max())),
        "disturbance_gain_fmin_m_per_N": float(hf[0]),
        "disturbance_peak_gain_m_per_N": float(hf.max()),
        "disturbance_peak_f_hz": float(f[np.argmax(hf)]),
        "disturbance_gain_fmax_m_per_N": float(hf[-1]),
        "disturbance_lowf_slope_dB_per_dec": float(
            20 * (np.log10(hf[1]) - np.log10(hf[0])) / (np.log10(f[1]) - np.log10(f[0]))),
        "disturbance_max_over_open_loop": float(np.max(hf / np.abs(b["H_F_open"]))),
        "open_loop_peak_m_per_N": float(np.max(np.abs(b["H_F_open"]))),
        "disturbance_exceeds_open_loop_from_hz": _first_above(f, hf / np.abs(b["H_F_open"])),
        "tracking_error_10pct_f_hz": float(f[e10[0]]) if e10.size else math.nan,
        "slowest_pole_rad_s": float(-np.max(b["poles"].real)),
    }


def _first_above(f: np.ndarray, ratio: np.ndarray, level: float = 1.0) -> float:
    k = np.nonzero(ratio > level)[0]
    return float(f[k[0]]) if k.size else math.inf


def plot_bode(b: Mapping[str, np.ndarray], path: str | Path, title: str = "") -> Path:
    """Magnitude and phase of the signal and disturbance responses, written to ``path``.

    Parameters
    ----------
    b : mapping of str to numpy.ndarray
        The responses: ``f_hz`` [Hz] and the complex ``H_r`` (r -> y), ``H_F`` and
        ``H_F_open`` (F_m -> y closed and open loop [m/N]).
    path : str or Path
        The PNG to write.
    title : str, optional
        Figure title.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    f = b["f_hz"]
    fig, ax = plt.subplots(2, 1, figsize=(8, 6.5), sharex=True)
    ax[0].semilogx(f, 20 * np.log10(np.abs(b["H_r"])), "k-", label="signal r_d -> y")
    ax[0].set_ylabel("|G_rd,y| [dB]")
    ax2 = ax[0].twinx()
    ax2.semilogx(f, 20 * np.log10(np.abs(b["H_F"])), "C3-.", label="disturbance F_m -> y")
    if "H_F_open" in b:
        ax2.semilogx(f, 20 * np.log10(np.abs(b["H_F_open"])), "C7:",
                     label="F_m -> y, uncontrolled (u = 0)")
    ax2.set_ylabel("|G_Fm,y| [dB re 1 m/N]", color="C3")
    ax[0].legend(loc="lower left")
    ax2.legend(loc="upper right")
    ax[1].semilogx(f, np.degrees(np.unwrap(np.angle(b["H_r"]))), "k-")
    ax[1].semilogx(f, np.degrees(np.unwrap(np.angle(b["H_F"]))), "C3-.")
    ax[1].set_ylabel("phase [deg]")
    ax[1].set_xlabel("frequency [Hz]")
    for a in ax:
        a.grid(True, which="both", alpha=0.3)
    fig.suptitle(title or "Sliding dynamics, eq. (30)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


def run_analysis(exp, out: str | Path) -> int:
    """``piezoctl sim`` of an ``[analysis]`` experiment: write bode.png/.csv, metrics.json.

    Parameters
    ----------
    exp : Experiment
        An experiment with an ``[analysis]`` table (``kind = "bode"``).
    out : str or Path
        The folder written.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    b = bode_data(exp)
    m = bode_metrics(b)
    hr, hf = b["H_r"], b["H_F"]
    cols = np.column_stack([b["f_hz"], 20 * np.log10(np.abs(hr)), np.degrees(np.angle(hr)),
                            np.abs(hf), np.degrees(np.angle(hf))])
    np.savetxt(out / "bode.csv", cols, delimiter=",", fmt="%.9g", comments="",
               header="f_hz,signal_mag_dB,signal_phase_deg,disturbance_mag_m_per_N,"
               "disturbance_phase_deg")
    meta = {"experiment": exp.name, "source": exp.source, "plant": exp.plant,
            "controller": exp.controller, "analysis": exp.analysis,
            "poles_rad_s": [str(complex(p)) for p in b["poles"]]}
    (out / "metrics.json").write_text(json.dumps({**meta, **m}, indent=2) + "\n")
    plot_bode(b, out / "bode.png", f"{exp.name}: eq. (30), {exp.controller} on {exp.plant}")
    print(f"{exp.name}: Bode of the sliding dynamics ({exp.controller} on {exp.plant})")
    print(f"  signal: {m['signal_gain_fmin_dB']:.3f} dB at {b['f_hz'][0]:g} Hz, -3 dB at "
          f"{m['signal_bandwidth_3dB_hz']:.3g} Hz, {m['signal_gain_fmax_dB']:.1f} dB at "
          f"{b['f_hz'][-1]:g} Hz")
    print(f"  disturbance: {m['disturbance_gain_fmin_m_per_N']:.3g} m/N at {b['f_hz'][0]:g} Hz,"
          f" peak {m['disturbance_peak_gain_m_per_N']:.3g} m/N at "
          f"{m['disturbance_peak_f_hz']:.3g} Hz")
    for name in ("bode.csv", "metrics.json", "bode.png"):
        print(f"  {name}: {out / name}")
    return 0
