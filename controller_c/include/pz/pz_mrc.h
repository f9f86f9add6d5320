/**
 * @file pz_mrc.h
 * @brief Maxwell resistive capacitor (MRC) hysteresis estimator, eq. (3) of the paper.
 *
 * f(Q) = h_p * sum_i E_i, with D = Q / area and, per elasto-slide element,
 * E_i = beta_i (1 + gamma d_i) d_i, d_i = D - D_b,i, clipped at +-e_rc,i (the slider
 * D_b,i then follows so that |E_i| = e_rc,i). e_rc = +inf is a linear element.
 * Fixed cost: O(n_elements) <= 8, no heap, no recursion.
 */
#ifndef PZ_MRC_H
#define PZ_MRC_H

#include "pz/pz_types.h"

#ifdef __cplusplus
extern "C" {
#endif

typedef struct {
    uint32_t n_elements;                 /**< 0..PZ_MRC_MAX_ELEMENTS */
    pz_real beta[PZ_MRC_MAX_ELEMENTS];   /**< element stiffness [V m / C], > 0 */
    pz_real e_rc[PZ_MRC_MAX_ELEMENTS];   /**< slip field [V / m], > 0 or +inf */
    pz_real gamma;                       /**< reversible nonlinearity [m^2 / C] */
    pz_real h_p;                         /**< patch thickness [m], > 0 */
    pz_real area;                        /**< electrode area w_p l_p [m^2], > 0 */
} pz_mrc_params_t;

typedef struct {
    pz_mrc_params_t p;                   /**< copy taken at init */
    pz_real d_b[PZ_MRC_MAX_ELEMENTS];    /**< slider positions D_b,i [C / m^2] */
    pz_real d_slip_pos[PZ_MRC_MAX_ELEMENTS]; /**< D - D_b on the +e_rc limit (precomputed) */
    pz_real d_slip_neg[PZ_MRC_MAX_ELEMENTS]; /**< D - D_b on the -e_rc limit (precomputed) */
    pz_real inv_area;
    uint32_t status;
} pz_mrc_t;

/** Validate and copy the parameters; sliders at 0. Returns PZ_OK or PZ_FAULT_PARAM. */
uint32_t pz_mrc_init(pz_mrc_t *inst, const pz_mrc_params_t *params);
/** Sliders back to 0 (virgin state). */
void pz_mrc_reset(pz_mrc_t *inst);
/** Estimate f(Q) [V] for charge Q [C] and advance the slider memory. Non-finite Q
 *  leaves the memory untouched and returns 0. */
pz_real pz_mrc_update(pz_mrc_t *inst, pz_real charge);
/** Evaluate f(Q) with the current memory and write the slider positions that would
 *  follow into d_b_next[0..n_elements-1] (may be inst->d_b itself); inst is unchanged. */
pz_real pz_mrc_evaluate(const pz_mrc_t *inst, pz_real charge, pz_real *d_b_next);
/** Adopt slider positions computed by pz_mrc_evaluate. */
void pz_mrc_commit(pz_mrc_t *inst, const pz_real *d_b_next);
/** Evaluate f(Q) with the current memory, without changing it. */
pz_real pz_mrc_peek(const pz_mrc_t *inst, pz_real charge);
/** PZ_OK if the parameters are valid, else PZ_FAULT_PARAM. */
uint32_t pz_mrc_check_params(const pz_mrc_params_t *params);

#ifdef __cplusplus
}
#endif
#endif /* PZ_MRC_H */
