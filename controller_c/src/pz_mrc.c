/* Maxwell resistive capacitor hysteresis estimator (eq. 3). See pz_mrc.h. */
#include "pz/pz_mrc.h"

#include "pz_numeric.h"

pz_status_t pz_mrc_check_params(const pz_mrc_params_t *params)
{
    if (params == NULL || params->n_elements > PZ_MRC_MAX_ELEMENTS) return PZ_FAULT_PARAM;
    if (!pz_isfinite(params->gamma) || !pz_isfinite(params->h_p) ||
        !pz_isfinite(params->area) || !(params->h_p > 0) || !(params->area > 0)) {
        return PZ_FAULT_PARAM;
    }
    /* The step multiplies by 1/area: a subnormal area (float32 1e-45) would make it inf
     * and every step fault. */
    if (!pz_isfinite((pz_real)1 / params->area)) return PZ_FAULT_PARAM;
    for (uint32_t i = 0; i < params->n_elements; ++i) {
        if (!pz_isfinite(params->beta[i]) || !(params->beta[i] > 0)) return PZ_FAULT_PARAM;
        if (!(params->e_rc[i] > 0)) return PZ_FAULT_PARAM; /* also rejects NaN */
        /* The slip field must be reachable on both sides: beta^2 - 4 beta |gamma| e_rc >= 0. */
        if (!pz_isposinf(params->e_rc[i]) &&
            !((pz_real)4 * pz_abs(params->gamma) * params->e_rc[i] <= params->beta[i])) {
            return PZ_FAULT_PARAM;
        }
    }
    return PZ_OK;
}

/* The d at which an element sits on its slip limit c = +-e_rc: solves
 * beta gamma d^2 + beta d - c = 0 with the root that tends to c/beta as gamma -> 0.
 * Computed once at init, so the step needs neither a square root nor a division. */
static pz_real mrc_slip_displacement(pz_real beta, pz_real gamma, pz_real c)
{
    pz_real disc = beta * beta + (pz_real)4 * beta * gamma * c;
    if (!(disc > 0)) disc = 0; /* excluded by check_params; kept for safety */
    return (pz_real)2 * c / (beta + PZ_SQRT(disc));
}

pz_status_t pz_mrc_init(pz_mrc_t *inst, const pz_mrc_params_t *params)
{
    if (inst == NULL) return PZ_FAULT_UNINIT;
    inst->magic = PZ_INIT_MAGIC;
    inst->p.n_elements = 0; /* a failed init leaves an estimator with no elements */
    inst->status = pz_mrc_check_params(params);
    if (inst->status != PZ_OK) return inst->status;
    inst->p = *params;
    inst->inv_area = (pz_real)1 / params->area;
    for (uint32_t i = 0; i < params->n_elements; ++i) {
        const pz_real e = params->e_rc[i];
        const int linear = pz_isposinf(e);
        inst->d_slip_pos[i] = linear ? PZ_INF : mrc_slip_displacement(params->beta[i], params->gamma, e);
        inst->d_slip_neg[i] = linear ? -PZ_INF : mrc_slip_displacement(params->beta[i], params->gamma, -e);
    }
    (void)pz_mrc_reset(inst);
    return PZ_OK;
}

pz_status_t pz_mrc_reset(pz_mrc_t *inst)
{
    if (inst == NULL || inst->magic != PZ_INIT_MAGIC) return PZ_FAULT_UNINIT;
    for (uint32_t i = 0; i < PZ_MRC_MAX_ELEMENTS; ++i) inst->d_b[i] = 0;
    return inst->status;
}

/* The estimator itself, for D = charge / area (inlined into the checked paths). */
static inline pz_real mrc_eval_d(const pz_mrc_t *inst, pz_real D, pz_real *d_b_next)
{
    const pz_mrc_params_t *p = &inst->p;
    const uint32_t n = p->n_elements;
    const pz_real gamma = p->gamma;
    pz_real sum = 0;
    for (uint32_t i = 0; i < n; ++i) {
        const pz_real d_b = inst->d_b[i];
        const pz_real d = D - d_b;
        /* E(d) = beta (1 + gamma d) d is monotone between the two slip displacements
         * (4 |gamma| e_rc <= beta), so comparing d is the same as comparing |E| with
         * e_rc, also past the parabola's turning point. Linear elements: +-inf.
         * A NaN d takes the last branch and makes the sum NaN. */
        if (d >= inst->d_slip_pos[i]) {
            d_b_next[i] = D - inst->d_slip_pos[i];
            sum += p->e_rc[i];
        } else if (d <= inst->d_slip_neg[i]) {
            d_b_next[i] = D - inst->d_slip_neg[i];
            sum -= p->e_rc[i];
        } else {
            d_b_next[i] = d_b;
            sum += p->beta[i] * ((pz_real)1 + gamma * d) * d; /* eq. (3b) */
        }
    }
    return p->h_p * sum;
}

pz_real pz_mrc_evaluate(const pz_mrc_t *inst, pz_real charge, pz_real *d_b_next)
{
    return mrc_eval_d(inst, charge * inst->inv_area, d_b_next);
}

void pz_mrc_commit(pz_mrc_t *inst, const pz_real *d_b_next)
{
    for (uint32_t i = 0; i < inst->p.n_elements; ++i) inst->d_b[i] = d_b_next[i];
}

/* The checked evaluation behind update and peek: the status, f in *fhat, the sliders
 * that follow in next[] (valid only when PZ_OK). A finite D keeps every slider finite
 * (D - d_slip or the old slider), so D and f are the only values to test. */
static inline uint32_t mrc_checked(const pz_mrc_t *inst, pz_real charge, pz_real *fhat,
                                   pz_real *next)
{
    if (fhat == NULL) return PZ_FAULT_UNINIT;
    *fhat = 0;
    if (inst == NULL || inst->magic != PZ_INIT_MAGIC) return PZ_FAULT_UNINIT;
    if (inst->status & PZ_FAULT_MASK) return inst->status;
    if (!pz_isfinite(charge)) return PZ_FAULT_INPUT;
    const pz_real D = charge * inst->inv_area;
    const pz_real f = mrc_eval_d(inst, D, next);
    if (!pz_isfinite(f + D)) { /* overflow (or the test's own sum: check apart) */
        if (!pz_isfinite(f) || !pz_isfinite(D)) return PZ_FAULT_NUMERIC;
    }
    *fhat = f;
    return PZ_OK;
}

pz_status_t pz_mrc_update(pz_mrc_t *inst, pz_real charge, pz_real *fhat)
{
    pz_real next[PZ_MRC_MAX_ELEMENTS];
    const uint32_t st = mrc_checked(inst, charge, fhat, next);
    if (st == PZ_OK) {
        for (uint32_t i = 0; i < inst->p.n_elements; ++i) inst->d_b[i] = next[i];
    }
    return st;
}

pz_status_t pz_mrc_peek(const pz_mrc_t *inst, pz_real charge, pz_real *fhat)
{
    pz_real next[PZ_MRC_MAX_ELEMENTS];
    return mrc_checked(inst, charge, fhat, next);
}
