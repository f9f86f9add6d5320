"""The paper's case studies (Section 4, Figs. 5 and 7-15): experiments, claims, metrics.

* ``open_loop``: a zero-output controller kind (u = 0 V, status 0) for the uncontrolled
  cases (Fig. 5, Fig. 15). Registered with :func:`piezoctl.controller.register_controller`
  when this module is imported (``controller._load_plugins`` imports it).
* :func:`run_analysis`: ``[analysis] kind = "bode"`` experiments (Fig. 7, eq. 30), called
  by ``piezoctl sim``.
* :data:`CASES`: every case study -- the experiments it runs, the claims it checks (quoted
  from the paper) and the metric extraction per claim. :mod:`piezoctl.report` runs them.
* :func:`fit_lqr_equal_peak`: the Fig. 8 LQR input-weight search that produced
  ``config/controllers/lqr_fig8.toml`` (``python -m piezoctl.casestudies fit-lqr-fig8``).

Nothing here tunes a controller to make a claim pass: the experiments are fixed files in
``config/experiments``; a claim that fails is reported as such, with its numbers.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from piezoctl_core.config import Table, load_toml
from piezoctl_core.plant import PlantParams

from piezoctl.controller import U_ABS_MAX, StepOutput, register_controller

# ------------------------------------------------------------------ open loop


@dataclass(frozen=True)
class OpenLoopParams:
    Ts: float
    u_limit: float = U_ABS_MAX
    name: str = "open_loop"
    source: str = ""


class OpenLoop:
    """u = 0 V at every step (the uncontrolled beam; the RL shunt stays closed)."""

    def __init__(self, params: OpenLoopParams) -> None:
        self.params = params

    def reset(self) -> None:
        pass

    def step(self, x: Sequence[float], r: float) -> StepOutput:
        return StepOutput(0.0, 0.0, 0.0, 0.0, 0.0, 0)


def _open_loop_factory(path: Path, Ts: float, precision: str, ov: Mapping[str, Any]) -> OpenLoop:
    root = Table(load_toml(path), path)
    root.reject_unknown(["controller"])
    head = root.sub("controller")
    head.reject_unknown(["kind", "name", "description"])
    return OpenLoop(OpenLoopParams(Ts=Ts, name=head.string("name", Path(path).stem),
                                   source=str(path)))


register_controller("open_loop", _open_loop_factory)


# ------------------------------------------------------------------ Fig. 7: Bode


def bode_data(exp) -> dict[str, np.ndarray]:
    """Signal (r_d -> y) and disturbance (F_m -> y) responses of eq. (29)-(30).

    A_sm from :func:`piezoctl.design.sliding_matrix` with the experiment's plant and the
    manifold c1..c5 of its controller; B_sm = [[0, 0], [0, 1/m], [0, 0], [1, 0]]
    (columns r_d, F_m), C_sm = [phi, 0, 0, 0].
    """
    from piezoctl_emulator.presets import load_plant

    from piezoctl.design import sliding_matrix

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
    """``piezoctl sim`` of an ``[analysis]`` experiment: write bode.png/.csv, metrics.json."""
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


# ------------------------------------------------------------------ metric helpers


def window(log: Mapping[str, np.ndarray], t0: float, t1: float) -> np.ndarray:
    t = log["t"]
    return (t >= t0 - 1e-9) & (t < t1 - 1e-9)


def du_metrics(log: Mapping[str, np.ndarray], t0: float, t1: float) -> tuple[float, float]:
    """max |Delta u| and total variation of u over samples in [t0, t1)."""
    u = log["u"][window(log, t0, t1)]
    d = np.abs(np.diff(u))
    return float(d.max()), float(d.sum())


def hysteresis_voltage(plant: str, charge: np.ndarray) -> np.ndarray:
    """The plant's f(Q) [V] along a logged charge trajectory (fresh slider memory)."""
    from piezoctl_emulator.presets import load_plant

    _, hyst = load_plant(plant)
    if hyst is None:
        return np.zeros_like(charge)
    h = hyst.copy()
    h.reset()
    return np.array([h.update(float(q)) for q in charge])


def loop_width_at_zero(Q: np.ndarray, f: np.ndarray) -> float:
    """Largest opening of the f(Q) loop at Q = 0: |f(up-crossing) - f(next down-crossing)|
    over the trajectory (linear interpolation at the sign changes of Q)."""
    s = np.sign(Q)
    idx = np.nonzero(s[:-1] * s[1:] < 0)[0]
    if idx.size < 2:
        return 0.0
    fz = f[idx] + (f[idx + 1] - f[idx]) * (-Q[idx]) / (Q[idx + 1] - Q[idx])
    return float(np.max(np.abs(np.diff(fz))))


def quasi_static_loop(plant: str, amplitude_C: float, n: int = 2001) -> dict[str, float]:
    """f(Q) on a quasi-static cycle 0 -> A -> 0 (second cycle), plant's MRC preset.

    Returns the largest vertical width between the branches [V], and A, V for the stroke.
    """
    from piezoctl_emulator.presets import load_plant

    params, hyst = load_plant(plant)
    up = np.linspace(0.0, amplitude_C, n)
    if hyst is None:
        return {"width_V": 0.0}
    h = hyst.copy()
    h.reset()
    for _ in range(2):
        fu = np.array([h.update(q) for q in up])
        fd = np.array([h.update(q) for q in up[::-1]])[::-1]
    return {"width_V": float(np.max(np.abs(fu - fd))), "f_max_V": float(np.max(np.abs(fu)))}


def stroke_charge_voltage(plant: str, tip_m: float = 1e-5) -> tuple[float, float]:
    """Static charge [C] and voltage [V] (linear part) for a tip stroke ``tip_m``."""
    p = PlantParams.from_preset(plant)
    q = tip_m / p.phi_l
    Q = -p.k * q / p.k1
    return Q, p.k2 * Q + p.k3 * q


def oscillation(t: np.ndarray, y: np.ndarray, t_max: float | None = None) -> dict[str, float]:
    """Frequency from zero crossings and decay rate from successive |peaks| of y(t)."""
    sel = np.ones_like(t, bool) if t_max is None else t < t_max
    t, y = t[sel], y[sel]
    s = np.sign(y)
    idx = np.nonzero(s[:-1] * s[1:] < 0)[0]
    tz = t[idx] - y[idx] * (t[idx + 1] - t[idx]) / (y[idx + 1] - y[idx])
    freq = 0.5 / float(np.mean(np.diff(tz))) if tz.size > 2 else math.nan
    peaks_t, peaks = [], []
    for a, b in zip(idx[:-1], idx[1:], strict=False):
        k = a + 1 + int(np.argmax(np.abs(y[a + 1:b + 1])))
        peaks_t.append(t[k])
        peaks.append(abs(y[k]))
    decay = math.nan
    if len(peaks) > 3:
        decay = float(-np.polyfit(peaks_t, np.log(peaks), 1)[0])
    return {"freq_hz": freq, "decay_rate_1_s": decay,
            "first_peak_m": float(peaks[0]) if peaks else math.nan,
            "n_zero_crossings": int(idx.size)}


def settling(t: np.ndarray, y: np.ndarray, band: float) -> float:
    """Last time |y| > band (s from the start); inf if still outside at the end."""
    out = np.nonzero(np.abs(y) > band)[0]
    if out.size == 0:
        return 0.0
    if out[-1] >= y.size - 1:
        return math.inf
    return float(t[out[-1] + 1] - t[0])


def overshoot(y: np.ndarray) -> tuple[float, float]:
    """(first excursion |y| [m], largest excursion of the opposite sign [m])."""
    k = int(np.argmax(np.abs(y)))
    first = float(abs(y[k]))
    sgn = np.sign(y[k])
    after = y[k:] * -sgn
    return first, float(max(0.0, np.max(after)))


def rail_switches(u: np.ndarray, lim: float) -> int:
    """Number of transitions between the +lim and -lim rails (chattering at the rails)."""
    state, n = 0, 0
    for v in u:
        s = 1 if v >= lim * (1 - 1e-6) else (-1 if v <= -lim * (1 - 1e-6) else 0)
        if s and state and s != state:
            n += 1
        if s:
            state = s
    return n


def du_sign_changes(u: np.ndarray) -> int:
    d = np.diff(u)
    d = d[np.abs(d) > 1e-9]
    return int(np.count_nonzero(d[:-1] * d[1:] < 0))


# ------------------------------------------------------------------ case studies


REPRODUCED = "reproduced"
NOT_REPRODUCED = "not reproduced"
CONDITIONAL = "reproduced only under stated conditions"


@dataclass
class ClaimResult:
    """One checked claim: the quote, what was measured, the verdict and why."""

    case: str
    figure: str
    quote: str
    measured: str
    verdict: str
    why: str
    values: dict[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class Run:
    """One simulation of a case: an experiment file, optionally modified."""

    label: str
    experiment: str
    changes: Mapping[str, Any] = field(default_factory=dict)

    def load(self):
        from piezoctl_core.experiment import Experiment

        exp = Experiment.load(self.experiment)
        return replace(exp, **self.changes) if self.changes else exp


@dataclass(frozen=True)
class CaseStudy:
    name: str
    figure: str
    title: str
    runs: tuple[Run, ...]
    evaluate: Callable[[dict[str, Any]], list[ClaimResult]]
    plot: Callable[[dict[str, Any], Path], Path] | None = None
    special: Callable[[], dict[str, Any]] | None = None  # non-simulation work (Bode, robust)


def _um(x: float) -> str:
    return f"{x * 1e6:.3f} µm"


def _nm(x: float) -> str:
    return f"{x * 1e9:.2f} nm"


# --- Fig. 5 ------------------------------------------------------------------

Q_FIG5 = ("The piezoelectric hysteresis effect f(Q) in Eq. (8) ... is demonstrated in Fig. 5, "
          "where an initial velocity is imposed on the tip of the beam with both external "
          "disturbance F_m and input voltage V_i being zero.")


FIG05_LARGE_QDOT = 0.5  # m/s: 20x the file's initial velocity (tip 45 mm/s), see _eval_fig05
FIG05_KEYS = ("table1", "strong", "strong_large")


def _eval_fig05(res: dict[str, Any]) -> list[ClaimResult]:
    vals: dict[str, float] = {}
    for key in FIG05_KEYS:
        r = res[key]
        log, plant = r.log, r.experiment.plant
        Q = log["Q"]
        f = hysteresis_voltage(plant, Q)
        osc = oscillation(log["t"], log["y"])
        w = loop_width_at_zero(Q, f)
        fmax = float(np.max(np.abs(f)))
        vals.update({f"{key}_loop_width_V": w, f"{key}_f_max_V": fmax,
                     f"{key}_width_pct": 100 * w / fmax if fmax > 0 else 0.0,
                     f"{key}_Q_max_C": float(np.max(np.abs(Q))),
                     f"{key}_freq_hz": osc["freq_hz"], f"{key}_decay_1_s": osc["decay_rate_1_s"],
                     f"{key}_peak_tip_m": float(np.max(np.abs(log["y"])))})
    txt = []
    for key, lab in zip(FIG05_KEYS, ("table1, q'0 = 0.025 m/s", "strong_pzt, q'0 = 0.025 m/s",
                                     f"strong_pzt, q'0 = {FIG05_LARGE_QDOT} m/s"), strict=True):
        txt.append(f"{lab}: peak tip {_um(vals[f'{key}_peak_tip_m'])}, |Q| ≤ "
                   f"{vals[f'{key}_Q_max_C'] * 1e6:.3f} µC, {vals[f'{key}_freq_hz']:.2f} Hz, "
                   f"decay {vals[f'{key}_decay_1_s']:.1f} 1/s, loop opening at Q = 0 "
                   f"{vals[f'{key}_loop_width_V'] * 1e3:.3f} mV of |f| ≤ "
                   f"{vals[f'{key}_f_max_V'] * 1e3:.2f} mV ({vals[f'{key}_width_pct']:.1f} %)")
    why = ("The paper gives no initial velocity; the file uses a tip velocity of 2.25 mm/s "
           "(≈ 10 µm free amplitude, the working stroke). In free vibration with u = 0 the "
           "charge is driven only through k3: ≈ 0.05 µC per 10 µm, far below where any element "
           "slips (Table 1: ≥ 0.52 mC, i.e. a tip amplitude of order 0.1 m; strong_pzt: "
           "≥ 0.26 µC), so f(Q) is a straight line (loop closed) on both presets at that "
           "amplitude. An open loop appears only with the strong_pzt actuator at 20× the "
           "velocity (stated condition). The beam rings at the shunted beam frequency "
           "(√(k/m)/2π = 36.7 Hz; coupled modes 36.5/37.7 Hz). Criterion for a visible loop: "
           "opening ≥ 10 % of max |f|.")
    if vals["table1_width_pct"] >= 10:
        verdict = REPRODUCED
    elif vals["strong_large_width_pct"] >= 10:
        verdict = CONDITIONAL
    else:
        verdict = NOT_REPRODUCED
    return [ClaimResult("fig05_free_vibration", "Fig. 5", Q_FIG5, "; ".join(txt), verdict, why,
                        vals)]


def _plot_fig05(res: dict[str, Any], path: Path) -> Path:
    plt = _plt()
    fig, ax = plt.subplots(1, 4, figsize=(16, 4))
    for i, key in enumerate(FIG05_KEYS):
        r = res[key]
        Q = r.log["Q"]
        f = hysteresis_voltage(r.experiment.plant, Q)
        ax[i].plot(Q * 1e6, f * 1e3, "C0-", lw=0.8)
        ax[i].set_xlabel("Q [µC]")
        ax[i].set_ylabel("f(Q) [mV]")
        ax[i].set_title(f"{r.experiment.plant}, q'0 = {r.experiment.x0[1]:g} m/s", fontsize=9)
        ax[i].grid(True, alpha=0.3)
        ax[3].plot(r.log["t"], r.log["y"] / np.max(np.abs(r.log["y"])), lw=0.8,
                   label=f"{r.experiment.plant}, q'0 = {r.experiment.x0[1]:g}")
    ax[3].set_xlabel("t [s]")
    ax[3].set_ylabel("tip y / max|y|")
    ax[3].legend(fontsize=7)
    ax[3].grid(True, alpha=0.3)
    fig.suptitle("Fig. 5: free vibration, u = 0, F_m = 0, initial tip velocity: f(Q) vs Q")
    return _save(fig, path)


# --- Fig. 7 ------------------------------------------------------------------

Q_FIG7 = ("the transfer function from the reference input signal to the output has low-pass "
          "filter characteristic",
          "while the transfer function from the disturbance to output plays an attenuation "
          "role")


def _special_fig07() -> dict[str, Any]:
    from piezoctl_core.experiment import Experiment

    exp = Experiment.load("fig07_bode")
    b = bode_data(exp)
    return {"bode": b, "metrics": bode_metrics(b), "experiment": exp}


def _eval_fig07(res: dict[str, Any]) -> list[ClaimResult]:
    m = res["metrics"]
    measured_r = (f"signal {m['signal_gain_fmin_dB']:.3f} dB at 0.01 Hz, −3 dB at "
                  f"{m['signal_bandwidth_3dB_hz']:.3f} Hz, {m['signal_gain_fmax_dB']:.0f} dB at "
                  f"1 kHz (peak {m['signal_peak_gain_dB']:.3f} dB); |1 − G_rd,y| reaches 10 % "
                  f"at {m['tracking_error_10pct_f_hz']:.3f} Hz; slowest pole "
                  f"−{m['slowest_pole_rad_s']:.3f} rad/s")
    ok_r = abs(m["signal_gain_fmin_dB"]) < 0.1 and m["signal_gain_fmax_dB"] < -40 \
        and m["signal_peak_gain_dB"] < 0.5
    why_r = ("Eq. (30) with the Table 5 manifold on the paper plant: unit DC gain, no peaking, "
             "roll-off. Criterion: |DC gain| < 0.1 dB, peak < 0.5 dB, ≤ −40 dB at 1 kHz. The "
             "−4 rad/s pole makes the band narrow: a sine is tracked to 10 % only below "
             f"{m['tracking_error_10pct_f_hz']:.3f} Hz.")
    measured_f = (f"disturbance {m['disturbance_gain_fmin_m_per_N']:.2e} m/N at 0.01 Hz, "
                  f"low-f slope {m['disturbance_lowf_slope_dB_per_dec']:+.1f} dB/dec, peak "
                  f"{m['disturbance_peak_gain_m_per_N']:.2e} m/N at "
                  f"{m['disturbance_peak_f_hz']:.2f} Hz; vs the uncontrolled beam (peak "
                  f"{m['open_loop_peak_m_per_N']:.3g} m/N): ratio ≤ 1 up to "
                  f"{m['disturbance_exceeds_open_loop_from_hz']:.0f} Hz, max "
                  f"{m['disturbance_max_over_open_loop']:.3f} above it")
    lowf = abs(m["disturbance_lowf_slope_dB_per_dec"] - 20) < 2
    if lowf and m["disturbance_max_over_open_loop"] <= 1.0:
        verdict = REPRODUCED
    elif lowf and m["disturbance_exceeds_open_loop_from_hz"] > 100:
        verdict = CONDITIONAL
    else:
        verdict = NOT_REPRODUCED
    why_f = ("The F_m path has a zero at s = 0 (integral action): steps and slow forces are "
             "rejected, and around the 36.7 Hz beam mode the gain is ~100× below the "
             "uncontrolled beam's. Criterion for 'attenuation': +20 dB/dec at low frequency "
             "and a gain at or below the uncontrolled beam's (u = 0) at every frequency; it "
             "holds only below the frequency given — above it the sliding dynamics pass up to "
             "the stated factor more than the bare beam (both ~3e-5 m/N, ≈ −90 dB).")
    return [ClaimResult("fig07_bode", "Fig. 7", Q_FIG7[0], measured_r,
                        REPRODUCED if ok_r else NOT_REPRODUCED, why_r, dict(m)),
            ClaimResult("fig07_bode", "Fig. 7", Q_FIG7[1], measured_f, verdict, why_f, dict(m))]


def _plot_fig07(res: dict[str, Any], path: Path) -> Path:
    return plot_bode(res["bode"], path, "Fig. 7: sliding dynamics eq. (30), Table 5 manifold")


# --- Fig. 8 ------------------------------------------------------------------

Q_FIG8 = ("ICSMC has a 10% peak tracking error as compared to the 25% tracking error under "
          "LQR", "the peak control voltage requirements for both controllers are the same "
          "under zero external excitations")


def sine_errors(r) -> dict[str, float]:
    """Steady peak |e| / amplitude over the last full period, and rms, for a sine run."""
    exp, log = r.experiment, r.log
    T = 1.0 / exp.reference.frequency
    sel = log["t"] >= exp.duration - T - 1e-9
    e = (log["r"] - log["y"])[sel]
    amp = abs(exp.reference.amplitude)
    return {"peak_err_pct": float(100 * np.max(np.abs(e)) / amp),
            "rms_err_m": float(np.sqrt(np.mean(e ** 2))),
            "peak_err_m": float(np.max(np.abs(e))),
            "peak_err_whole_pct": float(100 * r.metrics["peak_abs_error_m"] / amp),
            "peak_u_V": float(r.metrics["peak_abs_u_V"])}


def _fig08_evaluator(case_id: str, if_ok: str) -> Callable[[dict[str, Any]], list[ClaimResult]]:
    """Fig. 8's claim on one sine: ``if_ok`` is the verdict when both errors are in range
    (``CONDITIONAL`` where the frequency itself is a stated condition)."""

    def evaluate(res: dict[str, Any]) -> list[ClaimResult]:
        ic, lq = sine_errors(res["icsmc"]), sine_errors(res["lqr"])
        vals = {f"icsmc_{k}": v for k, v in ic.items()} | {f"lqr_{k}": v for k, v in lq.items()}
        eq = abs(ic["peak_u_V"] - lq["peak_u_V"]) / ic["peak_u_V"]
        vals["peak_u_mismatch_pct"] = 100 * eq
        ref = res["icsmc"].experiment.reference
        lqr_name = res["lqr"].experiment.controller
        measured = (f"{ref.amplitude * 1e6:g} µm, {ref.frequency:g} Hz: peak |e|/A over the "
                    f"last period: ICSMC {ic['peak_err_pct']:.1f} %, LQR "
                    f"{lq['peak_err_pct']:.1f} % (whole run {ic['peak_err_whole_pct']:.1f} % / "
                    f"{lq['peak_err_whole_pct']:.1f} %); peak |u| ICSMC {ic['peak_u_V']:.3f} V, "
                    f"LQR {lq['peak_u_V']:.3f} V (mismatch {100 * eq:.2f} %)")
        ok = 5 <= ic["peak_err_pct"] <= 15 and 15 <= lq["peak_err_pct"] <= 37.5
        lower = "lower" if ic["peak_err_pct"] < lq["peak_err_pct"] else "higher"
        why = (f"{ref.amplitude * 1e6:g} µm, {ref.frequency:g} Hz sine (the paper gives "
               f"neither), paper plant (Table 1 hysteresis, ≈ linear here), LQR input weight "
               f"found for equal peak |u| ({lqr_name}). The ICSMC error is {lower} than the "
               f"LQR's; its magnitude is set by the −4 rad/s sliding pole (Fig. 7: 10 % "
               f"sliding-dynamics error at 0.062 Hz), not by hysteresis. Criterion: ICSMC in "
               f"[5, 15] %, LQR in [15, 37.5] %.")
        return [ClaimResult(case_id, "Fig. 8", Q_FIG8[0], measured,
                            if_ok if ok else NOT_REPRODUCED, why, vals)]

    return evaluate


_eval_fig08 = _fig08_evaluator("fig08_sine_lqr_vs_icsmc", REPRODUCED)


# --- Fig. 9 / 10 -------------------------------------------------------------

Q_FIG9 = ("Once the external step disturbance is imposed onto the system, however, CSMC fails "
          "to eliminate the tracking error.")
Q_FIG10 = ("Under the assumption that the saturation voltage is ±80 V ... Obviously the "
           "chattering phenomenon is present due to the saturation of control input voltage, "
           "and the system performs very badly.")


def _mean_err(log, t0, t1) -> float:
    sel = window(log, t0, t1)
    return float(np.mean((log["r"] - log["y"])[sel]))


def _eval_fig09(res: dict[str, Any]) -> list[ClaimResult]:
    cs, ic = res["csmc"].log, res["icsmc"].log
    vals = {"csmc_before_m": _mean_err(cs, 2.3, 2.5), "csmc_after_m": _mean_err(cs, 4.5, 5.0),
            "icsmc_before_m": _mean_err(ic, 2.3, 2.5), "icsmc_after_m": _mean_err(ic, 4.5, 5.0),
            "csmc_peak_u_V": res["csmc"].metrics["peak_abs_u_V"]}
    measured = (f"mean error [2.3, 2.5) s → [4.5, 5.0) s: CSMC {_nm(vals['csmc_before_m'])} → "
                f"{_nm(vals['csmc_after_m'])}; ICSMC {_nm(vals['icsmc_before_m'])} → "
                f"{_nm(vals['icsmc_after_m'])}; CSMC peak |u| {vals['csmc_peak_u_V']:.1f} V")
    ok = (abs(vals["csmc_after_m"]) > 10 * abs(vals["csmc_before_m"])
          and abs(vals["csmc_after_m"]) > 20 * abs(vals["icsmc_after_m"]))
    why = ("CSMC has no integral action: the constant F_m leaves a constant offset (the tip "
           "ends past the reference), while the ICSMC's integral removes it. Table 3 with the "
           "sup γ erratum fixed, rate-limited reference (1e-4 m/s).")
    return [ClaimResult("fig09_csmc_step_disturbance", "Fig. 9", Q_FIG9, measured,
                        REPRODUCED if ok else NOT_REPRODUCED, why, vals)]


def _eval_fig10(res: dict[str, Any]) -> list[ClaimResult]:
    log, m = res["csmc_step"].log, res["csmc_step"].metrics
    lim = res["csmc_step"].experiment.controller_overrides.get("u_limit", 80.0)
    late = window(log, 0.2, 5.0)
    vals = {"time_at_limit_s": m["time_at_limit_s"],
            "rail_switches": float(rail_switches(log["u"], lim)),
            "du_sign_changes_after_0p2s": float(du_sign_changes(log["u"][late])),
            "max_abs_du_after_0p2s_V": float(np.max(np.abs(np.diff(log["u"][late])))),
            "max_abs_du_V": m["max_abs_du_V"],
            "mean_err_before_m": _mean_err(log, 2.3, 2.5),
            "mean_err_after_m": _mean_err(log, 4.5, 5.0),
            "peak_abs_error_after_0p2s_m": float(np.max(np.abs((log["r"] - log["y"])[late])))}
    rl = res["csmc_rate"].log
    vals["rate_limited_time_at_limit_s"] = res["csmc_rate"].metrics["time_at_limit_s"]
    vals["rate_limited_max_abs_du_after_0p2s_V"] = float(
        np.max(np.abs(np.diff(rl["u"][window(rl, 0.2, 5.0)]))))
    measured = (f"paper-literal step: {vals['time_at_limit_s'] * 1e3:.1f} ms at ±{lim:g} V, "
                f"{int(vals['rail_switches'])} rail-to-rail switches, max |Δu| "
                f"{vals['max_abs_du_V']:.1f} V at the step, {vals['max_abs_du_after_0p2s_V']:.3f}"
                f" V after 0.2 s; error after 0.2 s ≤ {_um(vals['peak_abs_error_after_0p2s_m'])},"
                f" mean {_nm(vals['mean_err_before_m'])} before / "
                f"{_nm(vals['mean_err_after_m'])} after the disturbance (rate-limited preset: "
                f"{vals['rate_limited_time_at_limit_s'] * 1e3:.1f} ms at the limit)")
    chatter = vals["rail_switches"] >= 10 or vals["time_at_limit_s"] > 0.05
    why = ("With the sup γ erratum fixed and the law sampled at 10 kHz the step saturates only "
           "briefly at the 80 V rail and the loop then tracks (only Fig. 9's disturbance "
           "offset remains); no chattering and no bad tracking. Criterion for chattering: "
           "≥ 10 rail-to-rail switches or > 50 ms at the limit. docs/decisions/005.")
    return [ClaimResult("fig10_csmc_saturated", "Fig. 10", Q_FIG10, measured,
                        REPRODUCED if chatter else NOT_REPRODUCED, why, vals)]


# --- Figs. 11-12 -------------------------------------------------------------

Q_FIG11 = ("IVSC exhibits control voltage sudden change at 0.1 s when the command signal has a "
           "sudden jump ... At 0.1 s, the control voltage of ICSMC still exhibits a small "
           "discontinuity due to the reference jump. However, the magnitude is very small as "
           "compared to that of IVSC.")


def _eval_fig11(res: dict[str, Any]) -> list[ClaimResult]:
    vals: dict[str, float] = {}
    for key in ("ivsc", "icsmc"):
        log = res[key].log
        d, tv = du_metrics(log, 0.09, 0.2)
        vals[f"{key}_max_du_V"], vals[f"{key}_tv_V"] = d, tv
        vals[f"{key}_mean_err_after_m"] = _mean_err(log, 4.5, 5.0)
        vals[f"{key}_peak_u_V"] = res[key].metrics["peak_abs_u_V"]
    ratio = vals["ivsc_max_du_V"] / vals["icsmc_max_du_V"]
    vals["ratio_max_du"] = ratio
    measured = (f"in [0.09, 0.2) s: max |Δu| IVSC {vals['ivsc_max_du_V']:.3f} V vs ICSMC "
                f"{vals['icsmc_max_du_V']:.3f} V (ratio {ratio:.2f}); TV(u) IVSC "
                f"{vals['ivsc_tv_V']:.2f} V vs ICSMC {vals['icsmc_tv_V']:.2f} V; both reject "
                f"the disturbance (mean error after: {_nm(vals['ivsc_mean_err_after_m'])}, "
                f"{_nm(vals['icsmc_mean_err_after_m'])})")
    ok = ratio >= 2.0
    why = ("Table 4's ξ0 = 20 is huge against the actual |s| (≲ 1e-3), so the IVSC's M_ξ "
           "switching is linear and both laws jump by ≈ γ̄ c5 r = 3.0 V at the step; the "
           "traces are nearly identical. Criterion: IVSC's max |Δu| ≥ 2× the ICSMC's. "
           "docs/decisions/005.")
    return [ClaimResult("fig11_12_ivsc_vs_icsmc", "Figs. 11-12", Q_FIG11, measured,
                        REPRODUCED if ok else NOT_REPRODUCED, why, vals)]


# --- Figs. 13-14 -------------------------------------------------------------

Q_FIG13 = ("Close inspection of the beam tip displacement shows that ICSMC has better control "
           "robustness as compared to IVSC under the same random disturbance.")
Q_FIG14 = ("It is obvious from Fig. 14 that ICSMC has much improved disturbance attenuation "
           "capability than IVSC")


def _settled_rms(r) -> float:
    """RMS error over the second half of every half period of the square wave."""
    exp, log = r.experiment, r.log
    half = 0.5 / exp.reference.frequency
    ph = ((log["t"] - exp.reference.t0) % half) / half
    sel = (log["t"] >= exp.reference.t0) & (ph >= 0.5)
    return float(np.sqrt(np.mean((log["r"] - log["y"])[sel] ** 2)))


def _eval_fig13(res: dict[str, Any]) -> list[ClaimResult]:
    vals = {}
    for key in ("ivsc", "icsmc"):
        vals[f"{key}_rms_m"] = res[key].metrics["rms_error_m"]
        vals[f"{key}_settled_rms_m"] = _settled_rms(res[key])
        vals[f"{key}_max_du_V"] = res[key].metrics["max_abs_du_V"]
    rel = vals["icsmc_settled_rms_m"] / vals["ivsc_settled_rms_m"]
    measured = (f"RMS error whole run IVSC {_nm(vals['ivsc_rms_m'])} vs ICSMC "
                f"{_nm(vals['icsmc_rms_m'])}; settled halves IVSC "
                f"{_nm(vals['ivsc_settled_rms_m'])} vs ICSMC {_nm(vals['icsmc_settled_rms_m'])}"
                f" (ratio {rel:.3f}); max |Δu| IVSC {vals['ivsc_max_du_V']:.2f} V vs ICSMC "
                f"{vals['icsmc_max_du_V']:.2f} V")
    ok = rel < 0.95
    why = ("±5 µm, 0.5 Hz square, white F_m with std 1e-5 (the paper gives neither). "
           "Criterion: ICSMC's settled RMS error ≥ 5 % below the IVSC's. Same manifold, and "
           "the Table 4 IVSC acts linearly (see Figs. 11-12), so the two respond alike.")
    return [ClaimResult("fig13_square_gaussian", "Fig. 13", Q_FIG13, measured,
                        REPRODUCED if ok else NOT_REPRODUCED, why, vals)]


def _eval_fig14(res: dict[str, Any]) -> list[ClaimResult]:
    vals = {f"{k}_rms_m": res[k].metrics["rms_error_m"] for k in ("ivsc", "icsmc")}
    vals |= {f"{k}_peak_m": res[k].metrics["peak_abs_error_m"] for k in ("ivsc", "icsmc")}
    rel = vals["icsmc_rms_m"] / vals["ivsc_rms_m"]
    vals["ratio_rms"] = rel
    for k in ("ivsc", "icsmc"):
        log = res[k].log
        t_end = res[k].experiment.duration
        sel = window(log, t_end - 1.0, t_end + 1.0)
        vals[f"{k}_rms_last_1s_m"] = float(np.sqrt(np.mean((log["r"] - log["y"])[sel] ** 2)))
        vals[f"{k}_mean_u_first_0p1s_V"] = float(np.mean(log["u"][window(log, 0.0, 0.1)]))
    if "icsmc_no_offset" in res:
        vals["icsmc_no_offset_rms_m"] = res["icsmc_no_offset"].metrics["rms_error_m"]
    measured = (f"RMS tip error IVSC {_nm(vals['ivsc_rms_m'])} vs ICSMC "
                f"{_nm(vals['icsmc_rms_m'])} (ratio {rel:.3f}); peak {_nm(vals['ivsc_peak_m'])}"
                f" vs {_nm(vals['icsmc_peak_m'])}; last 1 s only: IVSC "
                f"{_nm(vals['ivsc_rms_last_1s_m'])} vs ICSMC {_nm(vals['icsmc_rms_last_1s_m'])};"
                f" mean u over the first 0.1 s: IVSC {vals['ivsc_mean_u_first_0p1s_V']:.3f} V, "
                f"ICSMC {vals['icsmc_mean_u_first_0p1s_V']:.3f} V"
                + (f"; ICSMC without the β̄ offset (diagnostic preset) "
                   f"{_nm(vals['icsmc_no_offset_rms_m'])}" if "icsmc_no_offset_rms_m" in vals
                   else ""))
    ok = rel <= 0.8
    why = ("Zero reference, white F_m with std 1e-5. Criterion for 'much improved': ICSMC "
           "whole-run RMS ≤ 0.8 × IVSC's. The ICSMC is worse, mostly through a larger start "
           "transient (see the peak); in the last second the two are within ~10 %, ICSMC "
           "still not better. The start transient is the constant β̄ = 1.21 V of u_d "
           "(docs/paper-notes.md §5): removing it alone (icsmc_paper_no_beta_offset, same gain on s) "
           "removes most of the gap, but the ICSMC is still not better than the IVSC. "
           "The cubic terms scale with "
           "s CᵀB̄ x_i/λ, tiny at "
           "nm-level states, so they add no attenuation here.")
    return [ClaimResult("fig14_zero_gaussian", "Fig. 14", Q_FIG14, measured,
                        REPRODUCED if ok else NOT_REPRODUCED, why, vals)]


# --- Fig. 15 -----------------------------------------------------------------

Q_FIG15 = "ICSMC has smaller over-shoot and requires less time to reach steady state."


def _eval_fig15(res: dict[str, Any]) -> list[ClaimResult]:
    band = 0.02 * float(np.max(np.abs(res["uncontrolled"].log["y"])))
    vals: dict[str, float] = {"band_m": band}
    for key in ("uncontrolled", "ivsc", "icsmc"):
        log = res[key].log
        first, over = overshoot(log["y"])
        vals[f"{key}_peak_m"], vals[f"{key}_overshoot_m"] = first, over
        vals[f"{key}_overshoot_pct"] = 100 * over / first
        vals[f"{key}_settling_s"] = settling(log["t"], log["y"], band)
        vals[f"{key}_rms_m"] = res[key].metrics["rms_error_m"]
    measured = ("band ±2 % of the uncontrolled peak = " + _nm(band) + "; " + "; ".join(
        f"{k}: peak {_um(vals[f'{k}_peak_m'])}, overshoot {_um(vals[f'{k}_overshoot_m'])} "
        f"({vals[f'{k}_overshoot_pct']:.1f} %), settling {vals[f'{k}_settling_s']:.3f} s"
        for k in ("uncontrolled", "ivsc", "icsmc")))
    ok = (vals["icsmc_overshoot_m"] < 0.95 * vals["ivsc_overshoot_m"]
          and vals["icsmc_settling_s"] < 0.95 * vals["ivsc_settling_s"])
    why = ("Initial tip velocity 2.25 mm/s (q' = 0.025 m/s), white F_m std 1e-5, zero "
           "reference. Overshoot = largest excursion opposite to the first peak. Criterion: "
           "ICSMC ≥ 5 % smaller in both overshoot and settling time than IVSC. Both controlled "
           "peaks exceed the uncontrolled one (reaching phase from s(0) = c2 q'(0) ≫ λ, plus "
           "the ICSMC's β̄ offset), and the passive shunt alone settles first.")
    return [ClaimResult("fig15_initial_velocity", "Fig. 15", Q_FIG15, measured,
                        REPRODUCED if ok else NOT_REPRODUCED, why, vals)]


# --- hysteresis compensation ---------------------------------------------------

Q_HYST = ("ICSMC ... leads to a very fast controlled response and much reduced delay, due to "
          "the hysteresis compensation explicitly incorporated into the control development")


def _eval_hyst(res: dict[str, Any]) -> list[ClaimResult]:
    vals: dict[str, float] = {}
    for pl in ("paper", "strong"):
        for c in ("icsmc", "icsmc_nofhat", "lqr"):
            e = sine_errors(res[f"{pl}_{c}"])
            vals[f"{pl}_{c}_rms_m"] = e["rms_err_m"]
            vals[f"{pl}_{c}_peak_pct"] = e["peak_err_pct"]
            vals[f"{pl}_{c}_peak_u_V"] = e["peak_u_V"]
    for pl in ("paper", "strong"):
        a, b = res[f"{pl}_icsmc"].log, res[f"{pl}_icsmc_nofhat"].log
        vals[f"{pl}_rms_y_fhat_minus_nofhat_m"] = float(np.sqrt(np.mean((a["y"] - b["y"]) ** 2)))
        vals[f"{pl}_max_abs_fhat_V"] = float(np.max(np.abs(a["fhat"])))
    gain = {pl: vals[f"{pl}_icsmc_nofhat_rms_m"] / vals[f"{pl}_icsmc_rms_m"]
            for pl in ("paper", "strong")}
    vals |= {f"{pl}_nofhat_over_fhat_rms": g for pl, g in gain.items()}
    measured = "; ".join(
        f"{pl}: RMS ICSMC {_nm(vals[f'{pl}_icsmc_rms_m'])}, no fhat "
        f"{_nm(vals[f'{pl}_icsmc_nofhat_rms_m'])} (×{gain[pl]:.3f}), LQR "
        f"{_nm(vals[f'{pl}_lqr_rms_m'])}; RMS(y_fhat − y_nofhat) "
        f"{_nm(vals[f'{pl}_rms_y_fhat_minus_nofhat_m'])}, max abs(fhat) "
        f"{vals[f'{pl}_max_abs_fhat_V']:.3f} V" for pl in ("paper", "strong"))
    helps = gain["strong"] > 1.05
    verdict = CONDITIONAL if (helps and gain["paper"] < 1.05) else (
        REPRODUCED if helps else NOT_REPRODUCED)
    why = ("5 µm, 1 Hz sine, last-period errors. On the Table 1 actuator f(Q) is linear at this "
           "charge, so fhat changes the RMS error by ~0.1 % only; on strong_pzt "
           + ("fhat reduces the error" if helps else "fhat does NOT reduce the error") +
           " by more than 5 % (criterion) — it lowers the RMS error by the factor shown "
           "only: without fhat the hysteresis voltage enters like a disturbance voltage, which "
           "the integral sliding loop already rejects, and at 1 Hz the error is dominated by "
           "the lag of the −4 rad/s sliding pole (≈ 90 % of the amplitude for every "
           "controller).")
    return [ClaimResult("hysteresis_fhat", "Sec. 4.1 / Fig. 8", Q_HYST, measured, verdict,
                        why, vals)]


# --- robustness -----------------------------------------------------------------

Q_ROBUST = ("We assume the system described by Eq. (8) has the following bounds of "
            "uncertainties due to modeling error: |Δm| ≤ m × 10%, ... |Δk3| ≤ k3 × 10%.")


def _special_robust() -> dict[str, Any]:
    from piezoctl.robust import analyse

    out = {}
    for c in ("icsmc_paper", "icsmc_robust"):
        out[c] = analyse(c, "paper", rel=0.10, nonlinear=False)
    return out


def _eval_robust(res: dict[str, Any]) -> list[ClaimResult]:
    rp, rr = res["icsmc_paper"], res["icsmc_robust"]
    worst = max(rp.corners, key=lambda c: c.spectral_radius)
    single = [c.label() for c in rp.corners if not c.stable][:3]
    vals = {"icsmc_paper_unstable": float(rp.n_unstable), "corners": float(len(rp.corners)),
            "icsmc_paper_worst_rho": worst.spectral_radius,
            "icsmc_robust_unstable": float(rr.n_unstable)}
    measured = (f"icsmc_paper (Table 5): {rp.n_unstable} of {len(rp.corners)} corners unstable "
                f"(linearized, 10 kHz; worst ρ = {worst.spectral_radius:.6f}); icsmc_robust: "
                f"{rr.n_unstable} unstable")
    why = ("Read as: the Table 5 design, made for this box, is stable at every corner. "
           "piezoctl.robust.analyse(..., nonlinear=False): eigenvalues of the linearized "
           "sampled loop with the C controller's own Jacobian at each corner of the ±10 % box "
           "(m, g, k, k1, L, R, k2, k3). Unstable corners of Table 5 include e.g. "
           + (", ".join(single) if single else "none") + ".")
    return [ClaimResult("robust_table5", "Sec. 4.2", Q_ROBUST, measured,
                        REPRODUCED if rp.n_unstable == 0 else NOT_REPRODUCED, why, vals)]


def _plot_robust(res: dict[str, Any], path: Path) -> Path:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(9, 4))
    for c, st in (("icsmc_paper", "C3o"), ("icsmc_robust", "C0."), ):
        rho = [k.spectral_radius for k in res[c].corners]
        ax.plot(range(len(rho)), rho, st, ms=3, label=c)
    ax.axhline(1.0, color="k", lw=1)
    ax.set_xlabel("corner #")
    ax.set_ylabel("spectral radius")
    ax.legend()
    ax.grid(True, alpha=0.3)
    ax.set_title("Robustness over the ±10 % box (linearized, 10 kHz)")
    return _save(fig, path)


# --- generic plots -----------------------------------------------------------------


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    _plt().close(fig)
    return Path(path)


def plot_runs(res: dict[str, Any], path: Path, title: str, xlim: tuple[float, float] | None = None
              ) -> Path:
    """Reference + tip, voltage and error of every run of a case, one colour per run."""
    from piezoctl.plots import voltage_axis

    plt = _plt()
    runs = {k: v for k, v in res.items() if hasattr(v, "log")}
    fig, ax = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
    first = next(iter(runs.values()))
    ax[0].plot(first.log["t"], first.log["r"] * 1e6, "k-", lw=1, label="reference")
    for i, (k, r) in enumerate(runs.items()):
        st = ["C0--", "C1-", "C2-.", "C3:", "C4-", "C5--"][i % 6]
        ax[0].plot(r.log["t"], r.log["y"] * 1e6, st, lw=1, label=k)
        ax[1].plot(r.log["t"], r.log["u"], st, lw=1, label=k)
        ax[2].plot(r.log["t"], (r.log["r"] - r.log["y"]) * 1e6, st, lw=1, label=k)
    ax[0].set_ylabel("tip y [µm]")
    voltage_axis(ax[1], [r.log["t"] for r in runs.values()], [r.log["u"] for r in runs.values()])
    ax[1].set_ylabel("u [V]")
    ax[2].set_ylabel("error r − y [µm]")
    ax[2].set_xlabel("t [s]")
    for a in ax:
        a.grid(True, alpha=0.3)
        a.legend(loc="best", fontsize=8)
        if xlim:
            a.set_xlim(*xlim)
    fig.suptitle(title)
    return _save(fig, path)


def _plot_fig11(res: dict[str, Any], path: Path) -> Path:
    plt = _plt()
    fig, ax = plt.subplots(2, 2, figsize=(11, 7))
    for key, st in (("ivsc", "C1-"), ("icsmc", "C0--")):
        log = res[key].log
        ax[0, 0].plot(log["t"], log["y"] * 1e6, st, lw=1, label=key)
        ax[0, 1].plot(log["t"], log["u"], st, lw=1, label=key)
        sel = window(log, 0.09, 0.13)
        ax[1, 0].plot(log["t"][sel], log["u"][sel], st, lw=1, label=key)
        sel = window(log, 2.49, 2.6)
        ax[1, 1].plot(log["t"][sel], log["u"][sel], st, lw=1, label=key)
    ax[0, 0].plot(log["t"], log["r"] * 1e6, "k-", lw=0.8, label="reference")
    ax[0, 0].set_ylabel("tip [µm]")
    ax[0, 1].set_ylabel("u [V]")
    ax[1, 0].set_title("u near the reference step (0.1 s)")
    ax[1, 1].set_title("u near the disturbance step (2.5 s)")
    for a in ax.ravel():
        a.grid(True, alpha=0.3)
        a.legend(fontsize=8)
        a.set_xlabel("t [s]")
    fig.suptitle("Figs. 11-12: IVSC (Table 4) vs ICSMC (Table 5)")
    return _save(fig, path)


def _plot_hyst(res: dict[str, Any], path: Path) -> Path:
    plt = _plt()
    fig, ax = plt.subplots(2, 1, figsize=(9, 7), sharex=True)
    for i, pl in enumerate(("paper", "strong")):
        for c, st in (("icsmc", "C0-"), ("icsmc_nofhat", "C1--"), ("lqr", "C2-.")):
            log = res[f"{pl}_{c}"].log
            ax[i].plot(log["t"], (log["r"] - log["y"]) * 1e6, st, lw=1, label=c)
        lab = "paper (table1)" if pl == "paper" else "paper_strong (strong_pzt)"
        ax[i].set_title(f"tracking error, plant {lab}")
        ax[i].set_ylabel("r − y [µm]")
        ax[i].grid(True, alpha=0.3)
        ax[i].legend(fontsize=8)
    ax[1].set_xlabel("t [s]")
    fig.suptitle("Hysteresis compensation: ICSMC with / without fhat, LQR; 5 µm 1 Hz sine")
    return _save(fig, path)


def _plot_generic(title: str, xlim: tuple[float, float] | None = None):
    return lambda res, path: plot_runs(res, path, title, xlim)


# --- the list ------------------------------------------------------------------------

CASES: tuple[CaseStudy, ...] = (
    CaseStudy("fig05_free_vibration", "Fig. 5", "Free vibration and the MRC loop f(Q)",
              (Run("table1", "fig05_free_vibration"),
               Run("strong", "fig05_free_vibration",
                   {"plant": "paper_strong", "name": "fig05_free_vibration_strong"}),
               Run("strong_large", "fig05_free_vibration",
                   {"plant": "paper_strong", "name": "fig05_free_vibration_strong_large",
                    "x0": (0.0, FIG05_LARGE_QDOT, 0.0, 0.0)})),
              _eval_fig05, _plot_fig05),
    CaseStudy("fig07_bode", "Fig. 7", "Bode diagram of the sliding dynamics (eq. 30)", (),
              _eval_fig07, _plot_fig07, _special_fig07),
    CaseStudy("fig08_sine_lqr_vs_icsmc", "Fig. 8", "Sinusoid tracking: LQR vs ICSMC",
              (Run("icsmc", "fig08_sine_lqr_vs_icsmc_icsmc"),
               Run("lqr", "fig08_sine_lqr_vs_icsmc_lqr")),
              _eval_fig08, _plot_generic("Fig. 8: ICSMC vs LQR (equal peak |u|), 5 µm 1 Hz")),
    CaseStudy("fig08_slow_sine", "Fig. 8",
              "Sinusoid tracking at the 10 % bandwidth of the Table 5 sliding dynamics",
              (Run("icsmc", "fig08_slow_sine_icsmc"), Run("lqr", "fig08_slow_sine_lqr")),
              _fig08_evaluator("fig08_slow_sine", CONDITIONAL),
              _plot_generic("Fig. 8 at 0.062 Hz: ICSMC vs LQR (equal peak |u|), 5 µm")),
    CaseStudy("fig09_csmc_step_disturbance", "Fig. 9", "CSMC: step reference, step disturbance",
              (Run("csmc", "fig09_csmc_step_disturbance"), Run("icsmc", "fig11_12_icsmc")),
              _eval_fig09, _plot_generic("Fig. 9: CSMC (Table 3) vs ICSMC, step + disturbance")),
    CaseStudy("fig10_csmc_saturated", "Fig. 10", "CSMC under ±80 V saturation",
              (Run("csmc_step", "fig10_csmc_saturated"),
               Run("csmc_rate", "fig09_csmc_step_disturbance")),
              _eval_fig10, _plot_generic("Fig. 10: CSMC, paper-literal step, ±80 V")),
    CaseStudy("fig11_12_ivsc_vs_icsmc", "Figs. 11-12", "IVSC vs ICSMC: control smoothness",
              (Run("ivsc", "fig11_12_ivsc"), Run("icsmc", "fig11_12_icsmc")),
              _eval_fig11, _plot_fig11),
    CaseStudy("fig13_square_gaussian", "Fig. 13", "Square wave + Gaussian disturbance",
              (Run("ivsc", "fig13_square_gaussian_ivsc"),
               Run("icsmc", "fig13_square_gaussian_icsmc")),
              _eval_fig13, _plot_generic("Fig. 13: square wave, Gaussian F_m")),
    CaseStudy("fig14_zero_gaussian", "Fig. 14", "Zero reference + Gaussian disturbance",
              (Run("ivsc", "fig14_zero_gaussian_ivsc"),
               Run("icsmc", "fig14_zero_gaussian_icsmc"),
               Run("icsmc_no_offset", "fig14_zero_gaussian_icsmc",
                   {"controller": "icsmc_paper_no_beta_offset"})),
              _eval_fig14, _plot_generic("Fig. 14: vibration suppression, Gaussian F_m")),
    CaseStudy("fig15_initial_velocity", "Fig. 15", "Initial tip velocity + Gaussian disturbance",
              (Run("uncontrolled", "fig15_initial_velocity_uncontrolled"),
               Run("ivsc", "fig15_initial_velocity_ivsc"),
               Run("icsmc", "fig15_initial_velocity_icsmc")),
              _eval_fig15, _plot_generic("Fig. 15: initial velocity, Gaussian F_m", (0, 1.5))),
    CaseStudy("hysteresis_fhat", "Sec. 4.1", "What fhat buys: table1 vs strong_pzt",
              tuple(Run(f"{pl}_{c}", f"hysteresis_{pl}_{c}")
                    for pl in ("paper", "strong") for c in ("icsmc", "icsmc_nofhat", "lqr")),
              _eval_hyst, _plot_hyst),
    CaseStudy("robust_table5", "Sec. 4.2", "Robust stability of Table 5 over the ±10 % box", (),
              _eval_robust, _plot_robust, _special_robust),
)


def case(name: str) -> CaseStudy:
    for c in CASES:
        if c.name == name:
            return c
    raise KeyError(f"no case study {name!r} (have: {', '.join(c.name for c in CASES)})")


# ------------------------------------------------------------------ Fig. 8 LQR fit


def fit_lqr_equal_peak(icsmc_experiment: str = "fig08_sine_lqr_vs_icsmc_icsmc",
                       base_preset: str = "lqr_paper", xtol: float = 1e-4
                       ) -> dict[str, Any]:
    """Input weight r of the LQR (state weights q of ``base_preset``) for which the LQR's
    peak |u| equals the ICSMC's on the same sinusoid with F_m = 0.

    Each evaluation designs K = lqr_design(nominal plant, q, r) (continuous Riccati) and
    simulates the ICSMC experiment with the LQR in its place; ``scipy.optimize.brentq``
    finds the root of peak|u|_LQR(log10 r) - peak|u|_ICSMC.
    """
    from piezoctl_core.experiment import Experiment
    from scipy.optimize import brentq

    from piezoctl.baselines import Lqr, LqrParams
    from piezoctl.design import lqr_design
    from piezoctl.sim import simulate

    exp = Experiment.load(icsmc_experiment)
    target = simulate(exp).metrics["peak_abs_u_V"]
    base = LqrParams.from_toml(base_preset, exp.Ts)
    plant = PlantParams.from_preset(exp.plant)
    q = list(base.q)
    evals: list[tuple[float, float]] = []

    def peak(log_r: float) -> float:
        K = lqr_design(plant, q, 10.0 ** log_r)
        params = base.with_(k=tuple(float(v) for v in K))
        res = simulate(replace(exp, controller=base_preset),
                       controller_factory=lambda e: Lqr(params.with_(Ts=e.Ts)))
        evals.append((10.0 ** log_r, res.metrics["peak_abs_u_V"]))
        return res.metrics["peak_abs_u_V"] - target

    lo, hi = -6.0, 2.0
    log_r = brentq(peak, lo, hi, xtol=xtol)
    r = 10.0 ** log_r
    K = lqr_design(plant, q, r)
    return {"r": r, "q": q, "k": [float(v) for v in K], "target_peak_u_V": target,
            "peak_u_V": target + peak(log_r), "evaluations": evals,
            "experiment": icsmc_experiment, "base": base_preset}


def write_lqr_fig8(path: str | Path, fit: Mapping[str, Any], name: str = "lqr_fig8") -> Path:
    q = ", ".join(repr(float(v)) for v in fit["q"])
    k = ", ".join(f"{v:.10g}" for v in fit["k"])
    text = f"""# LQR with integral action for Fig. 8 ("we adjust the weightings in the LQR design so that
# the peak control voltage requirements for both controllers are the same under zero external
# excitations"). Written by `python -m piezoctl.casestudies fit-lqr-fig8 --experiment
# {fit['experiment']} --name {name}`
# (piezoctl.casestudies.fit_lqr_equal_peak): the state weights q are those of lqr_paper.toml;
# the input weight r was searched with scipy.optimize.brentq over log10 r in [-6, 2] so that
# the LQR's peak |u| on {fit['experiment']} (F_m = 0, paper plant, 10 kHz)
# equals the ICSMC's: target {fit['target_peak_u_V']:.6f} V, reached {fit['peak_u_V']:.6f} V
# after {len(fit['evaluations'])} simulations. K = piezoctl.design.lqr_design(
# PlantParams.from_preset("paper"), q, r) (continuous Riccati), u = -K [x1, x2, x3, x4, z].
[controller]
kind = "lqr"
name = "{name}"
description = "LQR + integral, input weight set for equal peak |u| with ICSMC on {fit['experiment']}"
nominal_plant = "paper"

[design]
method = "continuous"
q = [{q}]   # diag weights on [x1, x2, x3, x4, z] (SI), as lqr_paper
r = {fit['r']:.10g}                          # 1/V^2, found by the search

[gains]
k = [{k}]

[hysteresis_estimate]
enabled = false                 # the paper's LQR treats the hysteresis as a disturbance
preset = "table1"

[output]
u_limit = 80.0
antiwindup = true
"""
    path = Path(path)
    path.write_text(text, encoding="utf-8")
    return path


def _main(argv: Sequence[str] | None = None) -> int:
    import argparse

    p = argparse.ArgumentParser(prog="python -m piezoctl.casestudies")
    p.add_argument("command", choices=["fit-lqr-fig8"])
    p.add_argument("--experiment", default="fig08_sine_lqr_vs_icsmc_icsmc",
                   help="the ICSMC experiment whose peak |u| the LQR must match")
    p.add_argument("--name", default="lqr_fig8", help="preset name (default lqr_fig8)")
    p.add_argument("--out", default=None, help="preset to write (default "
                   "config/controllers/NAME.toml)")
    a = p.parse_args(argv)
    from piezoctl_core.config import config_dir

    fit = fit_lqr_equal_peak(a.experiment)
    out = Path(a.out) if a.out else config_dir() / "controllers" / f"{a.name}.toml"
    write_lqr_fig8(out, fit, a.name)
    for r, pk in fit["evaluations"]:
        print(f"  r = {r:.6g}  peak |u| = {pk:.6f} V")
    print(f"r = {fit['r']:.6g}, K = {fit['k']}, peak {fit['peak_u_V']:.6f} V "
          f"(target {fit['target_peak_u_V']:.6f} V) -> {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(_main())
