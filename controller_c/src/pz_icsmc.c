/* Integral continuous sliding-mode controller (ICSMC). See pz_icsmc.h. */
#include "pz/pz_icsmc.h"

#include "pz_numeric.h"
#include "pz_step_common.h"

uint32_t pz_icsmc_check_params(const pz_icsmc_params_t *p)
{
    if (p == 0) return PZ_FAULT_PARAM;
    const pz_real scalars[] = {p->Ts,        p->phi_l,     p->cb_bar,    p->beta_bar,
                               p->beta_sup,  p->gamma_bar, p->gamma_sup, p->gamma_inf,
                               p->delta_d,   p->lambda,    p->u_limit};
    if (!pz_all_finite(scalars, sizeof scalars / sizeof scalars[0]) || !pz_all_finite(p->c, 5) ||
        !pz_all_finite(p->alpha_bar, 4) || !pz_all_finite(p->alpha_sup, 4) ||
        !pz_all_finite(p->delta, 4)) {
        return PZ_FAULT_PARAM;
    }
    if (!(p->Ts > 0) || !(p->lambda > 0) || p->cb_bar == 0 || !(p->delta_d > 0)) {
        return PZ_FAULT_PARAM;
    }
    if (!(p->u_limit > 0) || p->u_limit > (pz_real)PZ_U_ABS_MAX) return PZ_FAULT_PARAM;
    for (int i = 0; i < 4; ++i) {
        if (!(p->delta[i] > 0)) return PZ_FAULT_PARAM;
    }
    if (p->use_fhat > 1 || p->antiwindup > 1) return PZ_FAULT_PARAM;
    if (p->use_fhat && pz_mrc_check_params(&p->mrc) != PZ_OK) return PZ_FAULT_PARAM;
    return PZ_OK;
}

uint32_t pz_icsmc_init(pz_icsmc_t *inst, const pz_icsmc_params_t *params)
{
    if (inst == 0) return PZ_FAULT_PARAM;
    inst->status = pz_icsmc_check_params(params);
    if (inst->status != PZ_OK) return inst->status; /* latched: step outputs 0 V */
    inst->p = *params;
    const pz_icsmc_params_t *p = &inst->p;
    if (p->use_fhat) {
        (void)pz_mrc_init(&inst->mrc, &p->mrc);
    } else {
        inst->mrc.p.n_elements = 0;
    }
    /* Everything the step can precompute, so the step is a fixed short sequence. */
    inst->gain_s = p->cb_bar / p->lambda;
    for (int i = 0; i < 4; ++i) {
        inst->k_cubic[i] = p->alpha_sup[i] - p->alpha_bar[i] + p->delta[i];
    }
    inst->k_beta = p->beta_sup - p->beta_bar + p->delta_d;
    inst->u_max = p->u_limit < (pz_real)PZ_U_ABS_MAX ? p->u_limit : (pz_real)PZ_U_ABS_MAX;
    pz_icsmc_reset(inst);
    return PZ_OK;
}

void pz_icsmc_reset(pz_icsmc_t *inst)
{
    inst->z_hi = 0;
    inst->z_lo = 0;
    pz_mrc_reset(&inst->mrc);
    inst->status &= ~(uint32_t)PZ_FAULT_STATE;
}

/* The law (13) is affine in the integral z once x, r and fhat are fixed:
 *   u(z) = u0 - w (s_x + c5 z) CB / lambda,   s = s_x + c5 z,
 *   u0 = -sum abar_i x_i + fhat - bbar - gbar c5 r,
 *   w  = sum k_i x_i^2 + k_beta + (g~ - gbar) c5 r.
 * Splitting it this way makes the anti-windup's second evaluation one multiply-add. */
typedef struct {
    pz_real u0;
    pz_real w_gain; /* w CB / lambda */
    pz_real s_x;
} icsmc_terms_t;

static icsmc_terms_t icsmc_terms(const pz_icsmc_t *inst, const pz_real x[4], pz_real r,
                                 pz_real fhat)
{
    const pz_icsmc_params_t *p = &inst->p;
    pz_real lin = 0;
    pz_real w = inst->k_beta;
    pz_real s_x = 0;
    for (int i = 0; i < 4; ++i) {
        lin += p->alpha_bar[i] * x[i];
        w += inst->k_cubic[i] * x[i] * x[i]; /* (22): the cubic feedback */
        s_x += p->c[i] * x[i];               /* (12) without the integral */
    }
    const pz_real c5r = p->c[4] * r;
    /* (24); at c5 r = 0 gamma~ is undefined and the term vanishes: use gamma_bar. */
    const pz_real g_t = c5r > 0 ? p->gamma_sup : (c5r < 0 ? p->gamma_inf : p->gamma_bar);
    w += (g_t - p->gamma_bar) * c5r; /* (23) */
    icsmc_terms_t t;
    t.u0 = -lin + fhat - p->beta_bar - p->gamma_bar * c5r;
    t.w_gain = w * inst->gain_s;
    t.s_x = s_x;
    return t;
}

static inline pz_real icsmc_u(const icsmc_terms_t *t, pz_real s) { return t->u0 - t->w_gain * s; }

uint32_t pz_icsmc_step(pz_icsmc_t *inst, const pz_icsmc_input_t *in, pz_icsmc_output_t *out)
{
    if (inst == 0 || in == 0 || out == 0) {
        if (out != 0) (void)pz_step_safe_output(out, PZ_FAULT_UNINIT, 0);
        return PZ_FAULT_UNINIT;
    }
    uint32_t blocked;
    if (pz_step_blocked(&inst->status, inst->z_hi, inst->z_lo, in, out, &blocked)) {
        return blocked;
    }
    const pz_real z_old = inst->z_hi + inst->z_lo;
    const pz_icsmc_params_t *p = &inst->p;
    uint32_t status = PZ_OK;

    /* Candidate integral (11): forward rectangle, compensated sum. */
    pz_real z_hi = inst->z_hi;
    pz_real z_lo = inst->z_lo;
    pz_kahan_add(&z_hi, &z_lo, p->Ts * (in->r - p->phi_l * in->x[0]));
    pz_real z = z_hi + z_lo;

    pz_real fhat = 0;
    pz_real d_b_new[PZ_MRC_MAX_ELEMENTS];
    if (p->use_fhat) {
        /* Sliders are committed only if the step succeeds. */
        fhat = pz_mrc_evaluate(&inst->mrc, in->x[2], d_b_new);
    }

    const icsmc_terms_t terms = icsmc_terms(inst, in->x, in->r, fhat);
    pz_real s = terms.s_x + p->c[4] * z;
    pz_real u = icsmc_u(&terms, s);
    if (p->antiwindup && pz_isfinite(u) && pz_abs(u) > inst->u_max) {
        /* Conditional integration: keep the old z if integrating deepens saturation. */
        const pz_real s_old = terms.s_x + p->c[4] * z_old;
        const pz_real u_old = icsmc_u(&terms, s_old);
        if (pz_isfinite(u_old) && pz_abs(u_old) <= pz_abs(u)) {
            z_hi = inst->z_hi;
            z_lo = inst->z_lo;
            z = z_old;
            u = u_old;
            s = s_old;
            status |= PZ_STATUS_INT_HELD;
        }
    }
    if (!pz_isfinite(u) || !pz_isfinite(z_hi) || !pz_isfinite(z_lo)) {
        return pz_step_safe_output(out, PZ_FAULT_NUMERIC, z_old); /* nothing committed */
    }
    inst->z_hi = z_hi;
    inst->z_lo = z_lo;
    if (p->use_fhat) pz_mrc_commit(&inst->mrc, d_b_new);
    return pz_step_output(out, u, inst->u_max, s, z, fhat, status);
}
