/**
 * @file pz_lqr.h
 * @brief Linear-quadratic regulator with integral action (the paper's Section 4.1 baseline).
 *
 *   z = integral of (r - phi_l x1) dt                                   (as eq. 11)
 *   u = -(k1 x1 + k2 x2 + k3 x3 + k4 x4 + k5 z) [+ fhat(x3)]
 * The gains come from an LQR design on the nominal linear plant augmented with z (done on
 * the host, piezoctl.baselines.lqr_design); the C side only gets numbers. The hysteresis
 * feedforward fhat is off by default: the paper's LQR treats f(Q) as a disturbance.
 * Discretisation, anti-windup and faults as for the ICSMC (docs/decisions/003-discretisation-and-safety.md).
 * Input/output structs are the neutral ones of pz/pz_control.h; out->s is 0 (no sliding variable).
 */
#ifndef PZ_LQR_H
#define PZ_LQR_H

#include "pz/pz_control.h"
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

typedef pz_ctrl_input_t pz_lqr_input_t;   /**< the neutral input (pz_control.h) */
typedef pz_ctrl_output_t pz_lqr_output_t; /**< the neutral output (pz_control.h) */

typedef struct {
    pz_lqr_params_t p;
    pz_mrc_t mrc;
    pz_real z_hi;          /**< compensated integral: z = z_hi + z_lo */
    pz_real z_lo;
    pz_real u_max;         /**< min(u_limit, PZ_U_ABS_MAX) */
    uint32_t status;       /**< latched faults (PARAM, STATE) */
    uint32_t magic;        /**< PZ_INIT_MAGIC once init ran */
} pz_lqr_t;

/**
 * @brief Validate and copy the parameters, precompute, reset.
 * @param inst   instance (caller-owned)
 * @param params parameters; copied
 * @return PZ_OK; PZ_FAULT_PARAM (latched: every step outputs 0 V until a valid init);
 *         PZ_FAULT_UNINIT for a NULL inst.
 */
uint32_t pz_lqr_init(pz_lqr_t *inst, const pz_lqr_params_t *params);

/**
 * @brief Integral and hysteresis memory to zero; clears a latched state fault.
 * @param inst initialised instance
 * @return the latched status (PZ_OK, or PZ_FAULT_PARAM after a failed init), or
 *         PZ_FAULT_UNINIT (NULL or never initialised).
 */
uint32_t pz_lqr_reset(pz_lqr_t *inst);

/**
 * @brief One control period.
 * @param inst initialised instance
 * @param in   state estimate and reference
 * @param out  command and diagnostics; out->u is always finite and |u| <= u_limit
 * @return out->status: PZ_OK or informative bits, or a fault (0 V out): PZ_FAULT_INPUT,
 *         PZ_FAULT_NUMERIC, a latched PZ_FAULT_PARAM / PZ_FAULT_STATE, PZ_FAULT_UNINIT
 *         (NULL or never initialised).
 */
uint32_t pz_lqr_step(pz_lqr_t *inst, const pz_lqr_input_t *in, pz_lqr_output_t *out);

/**
 * @brief Check LQR parameters without an instance.
 * @param params parameters (NULL is invalid)
 * @return PZ_OK or PZ_FAULT_PARAM.
 */
uint32_t pz_lqr_check_params(const pz_lqr_params_t *params);

#ifdef __cplusplus
}
#endif
#endif /* PZ_LQR_H */
