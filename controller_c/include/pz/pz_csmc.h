/**
 * @file pz_csmc.h
 * @brief Continuous sliding-mode controller (CSMC), Appendix B, eqs. (B.1)-(B.19).
 *
 *   zbar = [phi_l x1, x2, x3, x4]                                      (B.1)
 *   s    = C^T zbar - c1 r_d          (= C^T ztilde)                     (B.4)
 *   ztilde = [phi_l x1 - r_d, x2, x3, x4]                               (B.6)
 *   K_i  = abar_i + (asup_i - abar_i + delta_i) s CB ztilde_i / lambda   (B.16)
 *   u_d  = bbar + gbar r_d + tbar rdot_d
 *          + ((bsup - bbar) + (g~ - gbar) r_d + (t~ - tbar) rdot_d + delta_d) s CB / lambda
 *                                                                       (B.17, corrected)
 *   u    = -K ztilde + fhat(x3) - u_d                                    (B.5)
 * with CB = C^T Bbar = c4 / Lbar, g~ from (B.18), t~ from (B.19).
 *
 * Errata applied (docs/decisions/005-baselines.md): the printed "gbar c5 r_d" of (B.17) is
 * gbar r_d (there is no c5 in the CSMC manifold) and the tbar rdot_d term, which (B.8)
 * requires, is added. g~ at r_d = 0 and t~ at rdot_d = 0 are gbar and tbar.
 *
 * r_d and rdot_d come from an internal rate-limited copy of the reference:
 *   r_d,k = r_d,k-1 + clip(r_k - r_d,k-1, r_rate_max Ts),   rdot_d,k = (r_d,k - r_d,k-1)/Ts,
 * started at the measured tip phi_l x1 on the first step after a reset. For a step
 * reference rdot is an impulse; the rate limit turns it into a bounded ramp.
 * r_rate_max = 0 disables the limiter (r_d = r, rdot_d = 0: the paper-literal law).
 * No integral: this controller cannot reject a constant disturbance (the paper's point).
 * Input/output structs are the neutral ones of pz/pz_control.h, so every controller has one output shape
 * (out->z is always 0: there is no integral).
 */
#ifndef PZ_CSMC_H
#define PZ_CSMC_H

#include "pz/pz_control.h"
#include "pz/pz_mrc.h"
#include "pz/pz_types.h"

typedef struct {
    PZ_CTRL_PARAMS_HEAD    /* Ts, phi_l */
    pz_real c[4];          /**< sliding manifold c1..c4 of (B.4) */
    pz_real cb_bar;        /**< C^T Bbar = c4 / Lbar [1/H], != 0 */
    PZ_CTRL_SMC_BOUNDS     /* alpha_bar[4], alpha_sup[4], delta[4], beta_*, gamma_* */
    pz_real tau_bar;
    pz_real tau_sup;
    pz_real tau_inf;
    pz_real delta_d;       /**< > 0 */
    pz_real lambda;        /**< boundary layer thickness, > 0 */
    pz_real r_rate_max;    /**< reference rate limit [m/s], >= 0; 0 = no limiter */
    pz_real u_limit;       /**< output limit [V], 0 < u_limit <= PZ_U_ABS_MAX */
    uint32_t use_fhat;     /**< 1: add the MRC estimate fhat(x3); 0: omit it */
    pz_mrc_params_t mrc;   /**< hysteresis estimator (used when use_fhat) */
} pz_csmc_params_t;

typedef struct {
    pz_csmc_params_t p;
    pz_mrc_t mrc;
    pz_real r_d;           /**< rate-limited reference [m] */
    pz_real rdot_d;        /**< its rate in the last committed step [m/s] */
    uint32_t r_started;    /**< 0 after reset: r_d is taken from the tip on the next step */
    pz_real gain_s;        /**< CB / lambda */
    pz_real k_cubic[4];    /**< asup - abar + delta */
    pz_real k_beta;        /**< bsup - bbar + delta_d */
    pz_real r_step_max;    /**< r_rate_max Ts */
    pz_real inv_Ts;
    PZ_CTRL_INSTANCE_TAIL  /* u_max, status, magic */
} pz_csmc_t;

/** pz_csmc_init, pz_csmc_reset (reference limiter and hysteresis memory), pz_csmc_step,
 *  pz_csmc_check_params (the contract: PZ_CTRL_API in pz/pz_control.h). */
PZ_CTRL_API(csmc)

#endif /* PZ_CSMC_H */
