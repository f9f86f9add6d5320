"""Per-figure claims (quoted from the paper) and their evaluation from the runs' logs.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from . import signals as sig
from .bode import bode_data, bode_metrics
from .claims import CONDITIONAL, NOT_REPRODUCED, REPRODUCED, ClaimResult, _nm, _um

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
        f = sig.hysteresis_voltage(plant, Q)
        osc = sig.oscillation(log["t"], log["y"])
        w = sig.loop_width_at_zero(Q, f)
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


Q_FIG9 = ("Once the external step disturbance is imposed onto the system, however, CSMC fails "
          "to eliminate the tracking error.")


Q_FIG10 = ("Under the assumption that the saturation voltage is ±80 V ... Obviously the "
           "chattering phenomenon is present due to the saturation of control input voltage, "
           "and the system performs very badly.")


def _mean_err(log, t0, t1) -> float:
    sel = sig.window(log, t0, t1)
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
    return ClaimResult.checked("fig09_csmc_step_disturbance", "Fig. 9", Q_FIG9, measured, ok, why, vals)


def _eval_fig10(res: dict[str, Any]) -> list[ClaimResult]:
    log, m = res["csmc_step"].log, res["csmc_step"].metrics
    lim = res["csmc_step"].experiment.controller_overrides.get("u_limit", 80.0)
    late = sig.window(log, 0.2, 5.0)
    vals = {"time_at_limit_s": m["time_at_limit_s"],
            "rail_switches": float(sig.rail_switches(log["u"], lim)),
            "du_sign_changes_after_0p2s": float(sig.du_sign_changes(log["u"][late])),
            "max_abs_du_after_0p2s_V": float(np.max(np.abs(np.diff(log["u"][late])))),
            "max_abs_du_V": m["max_abs_du_V"],
            "mean_err_before_m": _mean_err(log, 2.3, 2.5),
            "mean_err_after_m": _mean_err(log, 4.5, 5.0),
            "peak_abs_error_after_0p2s_m": float(np.max(np.abs((log["r"] - log["y"])[late])))}
    rl = res["csmc_rate"].log
    vals["rate_limited_time_at_limit_s"] = res["csmc_rate"].metrics["time_at_limit_s"]
    vals["rate_limited_max_abs_du_after_0p2s_V"] = float(
        np.max(np.abs(np.diff(rl["u"][sig.window(rl, 0.2, 5.0)]))))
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
    return ClaimResult.checked("fig10_csmc_saturated", "Fig. 10", Q_FIG10, measured, chatter, why, vals)


Q_FIG11 = ("IVSC exhibits control voltage sudden change at 0.1 s when the command signal has a "
           "sudden jump ... At 0.1 s, the control voltage of ICSMC still exhibits a small "
           "discontinuity due to the reference jump. However, the magnitude is very small as "
           "compared to that of IVSC.")


def _eval_fig11(res: dict[str, Any]) -> list[ClaimResult]:
    vals: dict[str, float] = {}
    for key in ("ivsc", "icsmc"):
        log = res[key].log
        d, tv = sig.du_metrics(log, 0.09, 0.2)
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
    return ClaimResult.checked("fig11_12_ivsc_vs_icsmc", "Figs. 11-12", Q_FIG11, measured, ok, why, vals)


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
    return ClaimResult.checked("fig13_square_gaussian", "Fig. 13", Q_FIG13, measured, ok, why, vals)


def _eval_fig14(res: dict[str, Any]) -> list[ClaimResult]:
    vals = {f"{k}_rms_m": res[k].metrics["rms_error_m"] for k in ("ivsc", "icsmc")}
    vals |= {f"{k}_peak_m": res[k].metrics["peak_abs_error_m"] for k in ("ivsc", "icsmc")}
    rel = vals["icsmc_rms_m"] / vals["ivsc_rms_m"]
    vals["ratio_rms"] = rel
    for k in ("ivsc", "icsmc"):
        log = res[k].log
        t_end = res[k].experiment.duration
        sel = sig.window(log, t_end - 1.0, t_end + 1.0)
        vals[f"{k}_rms_last_1s_m"] = float(np.sqrt(np.mean((log["r"] - log["y"])[sel] ** 2)))
        vals[f"{k}_mean_u_first_0p1s_V"] = float(np.mean(log["u"][sig.window(log, 0.0, 0.1)]))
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
    return ClaimResult.checked("fig14_zero_gaussian", "Fig. 14", Q_FIG14, measured, ok, why, vals)


Q_FIG15 = "ICSMC has smaller over-shoot and requires less time to reach steady state."


def _eval_fig15(res: dict[str, Any]) -> list[ClaimResult]:
    band = 0.02 * float(np.max(np.abs(res["uncontrolled"].log["y"])))
    vals: dict[str, float] = {"band_m": band}
    for key in ("uncontrolled", "ivsc", "icsmc"):
        log = res[key].log
        first, over = sig.overshoot(log["y"])
        vals[f"{key}_peak_m"], vals[f"{key}_overshoot_m"] = first, over
        vals[f"{key}_overshoot_pct"] = 100 * over / first
        vals[f"{key}_settling_s"] = sig.settling(log["t"], log["y"], band)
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
    return ClaimResult.checked("fig15_initial_velocity", "Fig. 15", Q_FIG15, measured, ok, why, vals)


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


Q_ROBUST = ("We assume the system described by Eq. (8) has the following bounds of "
            "uncertainties due to modeling error: |Δm| ≤ m × 10%, ... |Δk3| ≤ k3 × 10%.")


def _special_robust() -> dict[str, Any]:
    from piezoctl.analysis.robust import analyse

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
           "piezoctl.analysis.robust.analyse(..., nonlinear=False): eigenvalues of the linearized "
           "sampled loop with the C controller's own Jacobian at each corner of the ±10 % box "
           "(m, g, k, k1, L, R, k2, k3). Unstable corners of Table 5 include e.g. "
           + (", ".join(single) if single else "none") + ".")
    return ClaimResult.checked("robust_table5", "Sec. 4.2", Q_ROBUST, measured, rp.n_unstable == 0, why, vals)
