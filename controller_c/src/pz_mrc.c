/* Maxwell resistive capacitor hysteresis estimator (eq. 3). See pz_mrc.h. */
#include "pz/pz_mrc.h"

#include "pz_numeric.h"

uint32_t pz_mrc_check_params(const pz_mrc_params_t *params)
{
    if (params == 0 || params->n_elements > PZ_MRC_MAX_ELEMENTS) return PZ_FAULT_PARAM;
    if (!pz_isfinite(params->gamma) || !pz_isfinite(params->h_p) ||
        !pz_isfinite(params->area) || !(params->h_p > 0) || !(params->area > 0)) {
        return PZ_FAULT_PARAM;
    }
    for (uint32_t i = 0; i < params->n_elements; ++i) {
        if (!pz_isfinite(params->beta[i]) || !(params->beta[i] > 0)) return PZ_FAULT_PARAM;
        if (!(params->e_rc[i] > 0)) return PZ_FAULT_PARAM; /* also rejects NaN */
        /* The slip field must be reachable on both sides: beta^2 - 4 beta |gamma| e_rc >= 0. */
        if (!pz_isposinf(params->e_rc[i]) &&
            (pz_real)4 * pz_abs(params->gamma) * params->e_rc[i] > params->beta[i]) {
            return PZ_FAULT_PARAM;
        }
    }
    return PZ_OK;
}

uint32_t pz_mrc_init(pz_mrc_t *inst, const pz_mrc_params_t *params)
{
    if (inst == 0) return PZ_FAULT_PARAM;
    inst->p.n_elements = 0; /* a failed init leaves an estimator that outputs 0 */
    inst->status = pz_mrc_check_params(params);
    if (inst->status != PZ_OK) return inst->status;
    inst->p = *params;
    inst->inv_area = (pz_real)1 / params->area;
    pz_mrc_reset(inst);
    return PZ_OK;
}

void pz_mrc_reset(pz_mrc_t *inst)
{
    for (uint32_t i = 0; i < PZ_MRC_MAX_ELEMENTS; ++i) inst->d_b[i] = 0;
}

/* Element stress for the displacement d = D - D_b (before clipping). */
static inline pz_real element_stress(pz_real beta, pz_real gamma, pz_real d)
{
    return beta * ((pz_real)1 + gamma * d) * d;
}

/* The d at which the element sits on its slip limit c = +-e_rc: solves
 * beta gamma d^2 + beta d - c = 0 with the root that tends to c/beta as gamma -> 0. */
static inline pz_real slip_displacement(pz_real beta, pz_real gamma, pz_real c)
{
    pz_real disc = beta * beta + (pz_real)4 * beta * gamma * c;
    if (!(disc > 0)) disc = 0; /* no real root: take the vertex of the parabola */
    return (pz_real)2 * c / (beta + PZ_SQRT(disc));
}

/* Shared by peek and update: sliders are written to d_b_out when it is not null. */
static pz_real mrc_eval(const pz_mrc_t *inst, pz_real charge, pz_real *d_b_out)
{
    const pz_mrc_params_t *p = &inst->p;
    if (!pz_isfinite(charge)) return 0;
    const pz_real D = charge * inst->inv_area;
    pz_real sum = 0;
    for (uint32_t i = 0; i < p->n_elements; ++i) {
        const pz_real d = D - inst->d_b[i];
        const pz_real e = element_stress(p->beta[i], p->gamma, d);
        const pz_real lim = p->e_rc[i];
        if (pz_isposinf(lim) || pz_abs(e) < lim) {
            sum += e;
        } else {
            const pz_real c = e > 0 ? lim : -lim;
            if (d_b_out) d_b_out[i] = D - slip_displacement(p->beta[i], p->gamma, c);
            sum += c;
        }
    }
    return p->h_p * sum;
}

pz_real pz_mrc_update(pz_mrc_t *inst, pz_real charge)
{
    return mrc_eval(inst, charge, inst->d_b);
}

pz_real pz_mrc_peek(const pz_mrc_t *inst, pz_real charge) { return mrc_eval(inst, charge, 0); }
