/**
 * @file pz_ivsc.h
 * @brief Integral variable-structure controller (IVSC), Appendix C, eqs. (C.1)-(C.5).
 *
 *   z    = integral of (r - phi_l x1) dt                                (11)
 *   s    = c1 x1 + c2 x2 + c3 x3 + c4 x4 + c5 z                         (12)
 *   u_eq = -(C^T Bbar)^-1 [(C^T Abar - A_phi) x + c5 r] + fhat(x3)
 *        = -alpha_eq . x - (c5 / CB) r + fhat(x3)                       (C.3, C.1 corrected)
 *   u_s  = -eta M_xi(s),  M_xi(s) = s / (|s| + xi0 + xi1 |phi_l x1 - r|)  (C.4), (C.5)
 *   u    = u_eq + u_s                                                   (C.2)
 * alpha_eq = (C^T Bbar)^-1 (C^T Abar - A_phi) is computed on the host from the nominal
 * plant (it is the nominal alpha of eq. 16a); CB = C^T Bbar = c4 / Lbar.
 * Erratum: (C.1) prints "c5 r_d z"; the term is c5 r_d.
 * Discretisation, anti-windup and faults as for the ICSMC (docs/decisions/003-discretisation-and-safety.md): the
 * integral is advanced by forward rectangle before s is formed, held in a compensated sum,
 * and kept at its old value when integrating would deepen saturation.
 * Input/output structs are the neutral ones of pz/pz_control.h (one output shape for every controller).
 */
#ifndef PZ_IVSC_H
#define PZ_IVSC_H

#include "pz/pz_control.h"
#include "pz/pz_mrc.h"
#include "pz/pz_types.h"

#ifdef __cplusplus
extern "C" {
#endif

typedef struct {
    pz_real Ts;            /**< sample time [s], > 0 */
    pz_real phi_l;         /**< tip mode-shape value, y = phi_l x1 */
    pz_real c[5];          /**< sliding manifold c1..c5 of (12) */
    pz_real cb_bar;        /**< C^T Bbar = c4 / Lbar [1/H], != 0 */
    pz_real alpha_eq[4];   /**< (C^T Bbar)^-1 (C^T Abar - A_phi), nominal plant */
    pz_real eta;           /**< switching gain [V], > 0 */
    pz_real xi0;           /**< > 0 */
    pz_real xi1;           /**< >= 0 [1/m] */
    pz_real u_limit;       /**< output limit [V], 0 < u_limit <= PZ_U_ABS_MAX */
    uint32_t use_fhat;     /**< 1: add the MRC estimate fhat(x3); 0: omit it */
    uint32_t antiwindup;   /**< 1: hold z while integrating deepens saturation */
    pz_mrc_params_t mrc;   /**< hysteresis estimator (used when use_fhat) */
} pz_ivsc_params_t;

typedef pz_ctrl_input_t pz_ivsc_input_t;   /**< the neutral input (pz_control.h) */
typedef pz_ctrl_output_t pz_ivsc_output_t; /**< the neutral output (pz_control.h) */

typedef struct {
    pz_ivsc_params_t p;
    pz_mrc_t mrc;
    pz_real z_hi;          /**< compensated integral: z = z_hi + z_lo */
    pz_real z_lo;
    pz_real k_ref;         /**< c5 / CB */
    pz_real u_max;         /**< min(u_limit, PZ_U_ABS_MAX) */
    uint32_t status;       /**< latched faults (PARAM, STATE) */
    uint32_t magic;        /**< PZ_INIT_MAGIC once init ran */
} pz_ivsc_t;

/**
 * @brief Validate and copy the parameters, precompute, reset.
 * @param inst   instance (caller-owned)
 * @param params parameters; copied
 * @return PZ_OK; PZ_FAULT_PARAM (latched: every step outputs 0 V until a valid init);
 *         PZ_FAULT_UNINIT for a NULL inst.
 */
uint32_t pz_ivsc_init(pz_ivsc_t *inst, const pz_ivsc_params_t *params);

/**
 * @brief Integral and hysteresis memory to zero; clears a latched state fault.
 * @param inst initialised instance
 * @return the latched status (PZ_OK, or PZ_FAULT_PARAM after a failed init), or
 *         PZ_FAULT_UNINIT (NULL or never initialised).
 */
uint32_t pz_ivsc_reset(pz_ivsc_t *inst);

/**
 * @brief One control period.
 * @param inst initialised instance
 * @param in   state estimate and reference
 * @param out  command and diagnostics; out->u is always finite and |u| <= u_limit
 * @return out->status: PZ_OK or informative bits, or a fault (0 V out): PZ_FAULT_INPUT,
 *         PZ_FAULT_NUMERIC, a latched PZ_FAULT_PARAM / PZ_FAULT_STATE, PZ_FAULT_UNINIT
 *         (NULL or never initialised).
 */
uint32_t pz_ivsc_step(pz_ivsc_t *inst, const pz_ivsc_input_t *in, pz_ivsc_output_t *out);

/**
 * @brief Check IVSC parameters without an instance.
 * @param params parameters (NULL is invalid)
 * @return PZ_OK or PZ_FAULT_PARAM.
 */
uint32_t pz_ivsc_check_params(const pz_ivsc_params_t *params);

#ifdef __cplusplus
}
#endif
#endif /* PZ_IVSC_H */
