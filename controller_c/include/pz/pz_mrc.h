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

#include "pz/pz_control.h"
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
    uint32_t status;                     /**< latched PZ_FAULT_PARAM after a failed init */
    uint32_t magic;                      /**< PZ_INIT_MAGIC once init ran */
} pz_mrc_t;

/**
 * @brief Validate and copy the parameters; sliders at 0 (virgin state).
 * @param inst   instance (caller-owned)
 * @param params parameters; copied
 * @return PZ_OK, PZ_FAULT_PARAM (latched: the estimator then refuses to run) or
 *         PZ_FAULT_UNINIT for a NULL inst.
 */
pz_status_t pz_mrc_init(pz_mrc_t *inst, const pz_mrc_params_t *params);

/**
 * @brief Sliders back to 0 (virgin state).
 * @param inst initialised instance
 * @return PZ_OK, or PZ_FAULT_UNINIT (NULL or never initialised).
 */
pz_status_t pz_mrc_reset(pz_mrc_t *inst);

/**
 * @brief Estimate f(Q) for a charge and advance the slider memory.
 * @param inst   initialised instance
 * @param charge Q [C]
 * @param fhat   out: f(Q) [V]; 0 on any fault
 * @return PZ_OK; PZ_FAULT_INPUT (non-finite Q) or PZ_FAULT_NUMERIC (f overflowed), both
 *         with the memory untouched; PZ_FAULT_PARAM after a failed init; PZ_FAULT_UNINIT
 *         (NULL argument or never initialised).
 */
pz_status_t pz_mrc_update(pz_mrc_t *inst, pz_real charge, pz_real *fhat);

/**
 * @brief As pz_mrc_update, without changing the memory.
 * @param inst   initialised instance
 * @param charge Q [C]
 * @param fhat   out: f(Q) [V]; 0 on any fault
 * @return as pz_mrc_update.
 */
pz_status_t pz_mrc_peek(const pz_mrc_t *inst, pz_real charge, pz_real *fhat);

/**
 * @brief Low-level evaluation for the controllers' hot path: no checks at all.
 *
 * The caller guarantees an initialised instance with valid parameters. A non-finite
 * charge gives a non-finite result (NaN propagates), so the caller's single finiteness
 * test at the end of its step catches it; commit only after that test.
 * @param inst     initialised instance (unchanged)
 * @param charge   Q [C]
 * @param d_b_next out: the slider positions that would follow, n_elements values (may
 *                 be inst->d_b itself)
 * @return f(Q) [V]
 */
pz_real pz_mrc_evaluate(const pz_mrc_t *inst, pz_real charge, pz_real *d_b_next);

/**
 * @brief Adopt slider positions computed by pz_mrc_evaluate.
 * @param inst      instance
 * @param d_b_next  n_elements slider positions
 */
void pz_mrc_commit(pz_mrc_t *inst, const pz_real *d_b_next);

/**
 * @brief Check MRC parameters without an instance.
 * @param params parameters (NULL is invalid)
 * @return PZ_OK if valid (finite, h_p > 0, 0 < area with a finite 1/area, beta > 0,
 *         e_rc > 0 or +inf, slip fields reachable), else PZ_FAULT_PARAM.
 */
pz_status_t pz_mrc_check_params(const pz_mrc_params_t *params);

#ifdef __cplusplus
}
#endif
#endif /* PZ_MRC_H */
