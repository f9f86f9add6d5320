/**
 * @file pz_icsmc.h
 * @brief Integral continuous sliding-mode controller (ICSMC), eqs. (11)-(13), (22)-(24).
 *
 *   z   = integral of (r - phi_l x1) dt                       (11)
 *   s   = c1 x1 + c2 x2 + c3 x3 + c4 x4 + c5 z                (12)
 *   K_i = abar_i + (asup_i - abar_i + delta_i) s CB x_i / lambda              (22)
 *   u_d = bbar + gbar c5 r + ((bsup - bbar) + (g~ - gbar) c5 r + delta_d) s CB / lambda (23)
 *   u   = -K x + fhat(x3) - u_d                                (13)
 * with CB = C^T Bbar = c4 / Lbar and g~ from (24). Output clipped to +-u_limit <= 80 V.
 * Discretisation (docs/decisions/003-discretisation.md): z is advanced by forward
 * rectangle z_k = z_{k-1} + Ts e_k before s_k is formed, and held in a compensated
 * (Kahan) sum so that float32 keeps nm-level increments.
 */
#ifndef PZ_ICSMC_H
#define PZ_ICSMC_H

#include "pz/pz_mrc.h"
#include "pz/pz_types.h"

#ifdef __cplusplus
extern "C" {
#endif

typedef struct {
    pz_real Ts;            /**< sample time [s], > 0 */
    pz_real phi_l;         /**< tip mode-shape value, y = phi_l x1 */
    pz_real c[5];          /**< sliding manifold c1..c5 */
    pz_real cb_bar;        /**< C^T Bbar = c4 / Lbar [1/H] */
    pz_real alpha_bar[4];
    pz_real alpha_sup[4];
    pz_real delta[4];      /**< > 0 */
    pz_real beta_bar;
    pz_real beta_sup;
    pz_real gamma_bar;
    pz_real gamma_sup;
    pz_real gamma_inf;
    pz_real delta_d;       /**< > 0 */
    pz_real lambda;        /**< boundary layer thickness, > 0 */
    pz_real u_limit;       /**< output limit [V], 0 < u_limit <= PZ_U_ABS_MAX */
    uint32_t use_fhat;     /**< 1: add the MRC estimate fhat(x3); 0: omit it */
    uint32_t antiwindup;   /**< 1: hold z while integrating deepens saturation */
    pz_mrc_params_t mrc;   /**< hysteresis estimator (used when use_fhat) */
} pz_icsmc_params_t;

typedef struct {
    pz_real x[4];          /**< [q, dq/dt, Q, dQ/dt] in SI units */
    pz_real r;             /**< tip reference [m] */
} pz_icsmc_input_t;

typedef struct {
    pz_real u;             /**< command [V], always finite, |u| <= u_limit */
    pz_real u_unsat;       /**< law before clipping (0 on a fault) */
    pz_real s;             /**< sliding variable */
    pz_real z;             /**< integral of the tracking error [m s] */
    pz_real fhat;          /**< hysteresis estimate [V] */
    uint32_t status;       /**< PZ_* bits */
} pz_icsmc_output_t;

typedef struct {
    pz_icsmc_params_t p;
    pz_mrc_t mrc;
    pz_real z_hi;          /**< compensated integral: z = z_hi + z_lo */
    pz_real z_lo;
    pz_real gain_s;        /**< CB / lambda */
    pz_real k_cubic[4];    /**< asup - abar + delta */
    pz_real k_beta;        /**< bsup - bbar + delta_d */
    pz_real u_max;         /**< min(u_limit, PZ_U_ABS_MAX) */
    uint32_t status;       /**< latched faults (PARAM, STATE, UNINIT) */
} pz_icsmc_t;

/** PZ_OK or PZ_FAULT_PARAM; on failure the instance stays safe (0 V out). */
uint32_t pz_icsmc_init(pz_icsmc_t *inst, const pz_icsmc_params_t *params);
/** Integral and hysteresis memory to zero; clears a latched state fault. */
void pz_icsmc_reset(pz_icsmc_t *inst);
/** One control period. Always writes a finite, saturated out->u; returns out->status. */
uint32_t pz_icsmc_step(pz_icsmc_t *inst, const pz_icsmc_input_t *in, pz_icsmc_output_t *out);
uint32_t pz_icsmc_check_params(const pz_icsmc_params_t *params);

#ifdef __cplusplus
}
#endif
#endif /* PZ_ICSMC_H */
