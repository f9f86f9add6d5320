/**
 * @file pz_lqr.h
 * @brief Linear-quadratic regulator with integral action (the paper's Section 4.1 baseline).
 *
 *   z = integral of (r - phi_l x1) dt                                   (as eq. 11)
 *   u = -(k1 x1 + k2 x2 + k3 x3 + k4 x4 + k5 z) [+ fhat(x3)]
 * The gains come from an LQR design on the nominal linear plant augmented with z (done on
 * the host, piezoctl.baselines.lqr_design); the C side only gets numbers. The hysteresis
 * feedforward fhat is off by default: the paper's LQR treats f(Q) as a disturbance.
 * Discretisation, anti-windup and faults as for the ICSMC (docs/decisions/003).
 * Input/output structs are the ICSMC ones; out->s is 0 (no sliding variable).
 */
#ifndef PZ_LQR_H
#define PZ_LQR_H

#include "pz/pz_icsmc.h"
#include "pz/pz_mrc.h"
#include "pz/pz_types.h"

#ifdef __cplusplus
extern "C" {
#endif

typedef struct {
    pz_real Ts;            /**< sample time [s], > 0 */
    pz_real phi_l;         /**< tip mode-shape value, y = phi_l x1 */
    pz_real k[5];          /**< state gains on [x1, x2, x3, x4, z] */
    pz_real u_limit;       /**< output limit [V], 0 < u_limit <= PZ_U_ABS_MAX */
    uint32_t use_fhat;     /**< 1: add the MRC estimate fhat(x3); 0: omit it (default) */
    uint32_t antiwindup;   /**< 1: hold z while integrating deepens saturation */
    pz_mrc_params_t mrc;   /**< hysteresis estimator (used when use_fhat) */
} pz_lqr_params_t;

typedef pz_icsmc_input_t pz_lqr_input_t;
typedef pz_icsmc_output_t pz_lqr_output_t;

typedef struct {
    pz_lqr_params_t p;
    pz_mrc_t mrc;
    pz_real z_hi;          /**< compensated integral: z = z_hi + z_lo */
    pz_real z_lo;
    pz_real u_max;         /**< min(u_limit, PZ_U_ABS_MAX) */
    uint32_t status;       /**< latched faults (PARAM, STATE, UNINIT) */
} pz_lqr_t;

/** PZ_OK or PZ_FAULT_PARAM; on failure the instance stays safe (0 V out). */
uint32_t pz_lqr_init(pz_lqr_t *inst, const pz_lqr_params_t *params);
/** Integral and hysteresis memory to zero; clears a latched state fault. */
void pz_lqr_reset(pz_lqr_t *inst);
/** One control period. Always writes a finite, saturated out->u; returns out->status. */
uint32_t pz_lqr_step(pz_lqr_t *inst, const pz_lqr_input_t *in, pz_lqr_output_t *out);
uint32_t pz_lqr_check_params(const pz_lqr_params_t *params);

#ifdef __cplusplus
}
#endif
#endif /* PZ_LQR_H */
