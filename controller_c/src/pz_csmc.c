/* Continuous sliding-mode controller (CSMC), Appendix B. See pz_csmc.h. */
#include "pz/pz_csmc.h"

#include "pz_numeric.h"
#include "pz_step_common.h"

/* All controller sources may be compiled as one translation unit (host_py/build_cffi.py):
 * every static name here carries the csmc_ prefix. */
pz_status_t pz_csmc_check_params(const pz_csmc_params_t *p)
{
    if (p == NULL) return PZ_FAULT_PARAM;
    const pz_real scalars[] = {p->Ts,        p->phi_l,     p->cb_bar,    p->beta_bar,
                               p->beta_sup,  p->gamma_bar, p->gamma_sup, p->gamma_inf,
                               p->tau_bar,   p->tau_sup,   p->tau_inf,   p->delta_d,
                               p->lambda,    p->r_rate_max, p->u_limit};
    if (!pz_all_finite(scalars, sizeof scalars / sizeof scalars[0]) ||
        !pz_all_finite(p->c, 4) || !pz_all_finite(p->alpha_bar, 4) ||
        !pz_all_finite(p->alpha_sup, 4) || !pz_all_finite(p->delta, 4)) {
        return PZ_FAULT_PARAM;
    }
    if (!(p->Ts > 0) || !(p->lambda > 0) || p->cb_bar == 0 || !(p->delta_d > 0) ||
        !(p->r_rate_max >= 0)) {
        return PZ_FAULT_PARAM;
    }
    for (int i = 0; i < 4; ++i) {
        if (!(p->delta[i] > 0)) return PZ_FAULT_PARAM;
    }
    /* the step precomputes CB/lambda, 1/Ts and rate*Ts: they must stay finite */
    if (!pz_isfinite(p->cb_bar / p->lambda) || !pz_isfinite((pz_real)1 / p->Ts) ||
        !pz_isfinite(p->r_rate_max * p->Ts)) {
        return PZ_FAULT_PARAM;
    }
    return pz_ctrl_check_common(p->u_limit, p->use_fhat, 0, &p->mrc); /* no anti-windup */
}

pz_status_t pz_csmc_init(pz_csmc_t *inst, const pz_csmc_params_t *params)
{
    if (inst == NULL) return PZ_FAULT_UNINIT;
    if (pz_ctrl_init_verdict(&inst->magic, &inst->status, pz_csmc_check_params(params))) {
        return inst->status;
    }
    inst->p = *params;
    const pz_csmc_params_t *p = &inst->p;
    inst->u_max = pz_ctrl_init_common(&inst->mrc, p->use_fhat, &p->mrc, p->u_limit);
    inst->gain_s = p->cb_bar / p->lambda;
    for (int i = 0; i < 4; ++i) {
        inst->k_cubic[i] = p->alpha_sup[i] - p->alpha_bar[i] + p->delta[i];
    }
    inst->k_beta = p->beta_sup - p->beta_bar + p->delta_d;
    inst->r_step_max = p->r_rate_max * p->Ts;
    inst->inv_Ts = (pz_real)1 / p->Ts;
    return pz_csmc_reset(inst); /* PZ_OK: nothing is latched */
}

pz_status_t pz_csmc_reset(pz_csmc_t *inst)
{
    if (inst == NULL || inst->magic != PZ_INIT_MAGIC) return PZ_FAULT_UNINIT;
    inst->r_d = 0;
    inst->rdot_d = 0;
    inst->r_started = 0;
    return pz_ctrl_reset_common(inst->p.use_fhat ? &inst->mrc : 0, &inst->status);
}

pz_status_t pz_csmc_step(pz_csmc_t *inst, const pz_csmc_input_t *in, pz_csmc_output_t *out)
{
    const uint32_t refused = pz_step_guard(PZ_STEP_LATCHED(inst), in, out);
    if (refused != PZ_OK) return refused;
    if (!pz_isfinite(inst->r_d) || inst->r_started > 1) {
        inst->status |= PZ_FAULT_STATE; /* latched until reset */
        return pz_step_safe_output(out, inst->status, 0);
    }
    if (!pz_all_finite(in->x, 4) || !pz_isfinite(in->r)) {
        return pz_step_safe_output(out, PZ_FAULT_INPUT, 0); /* memory untouched */
    }
    const pz_csmc_params_t *p = &inst->p;
    const pz_real *x = in->x;
    uint32_t status = PZ_OK;

    /* Rate-limited reference: r_d follows r at no more than r_rate_max. */
    pz_real r_d;
    pz_real rdot_d;
    if (inst->r_step_max > 0) {
        const pz_real r_prev = inst->r_started ? inst->r_d : p->phi_l * x[0];
        r_d = r_prev + pz_clip(in->r - r_prev, inst->r_step_max);
        rdot_d = (r_d - r_prev) * inst->inv_Ts;
    } else {
        r_d = in->r; /* limiter off: the paper-literal law, rdot_d = 0 */
        rdot_d = 0;
    }

    pz_real fhat = 0;
    pz_real d_b_new[PZ_MRC_MAX_ELEMENTS];
    if (p->use_fhat) {
        /* Sliders are committed only if the step succeeds. */
        fhat = pz_mrc_evaluate(&inst->mrc, x[2], d_b_new);
    }

    /* (B.6), (B.4): s = C^T zbar - c1 r_d = C^T ztilde */
    const pz_real zt[4] = {p->phi_l * x[0] - r_d, x[1], x[2], x[3]};
    const pz_real s = p->c[0] * zt[0] + p->c[1] * zt[1] + p->c[2] * zt[2] + p->c[3] * zt[3];
    const pz_real sg = s * inst->gain_s; /* s C^T Bbar / lambda */
    pz_real kz = 0;
    for (int i = 0; i < 4; ++i) {
        /* (B.16): K_i ztilde_i = abar_i zt_i + k_i (s CB / lambda) zt_i^2 */
        kz += (p->alpha_bar[i] + inst->k_cubic[i] * sg * zt[i]) * zt[i];
    }
    /* (B.18), (B.19); undefined at 0: use the bar values (the term vanishes anyway) */
    const pz_real g_t = r_d > 0 ? p->gamma_sup : (r_d < 0 ? p->gamma_inf : p->gamma_bar);
    const pz_real t_t = rdot_d > 0 ? p->tau_sup : (rdot_d < 0 ? p->tau_inf : p->tau_bar);
    /* (B.17) corrected: gbar r_d (no c5) and the tbar rdot_d term */
    const pz_real u_d = p->beta_bar + p->gamma_bar * r_d + p->tau_bar * rdot_d +
                        (inst->k_beta + (g_t - p->gamma_bar) * r_d +
                         (t_t - p->tau_bar) * rdot_d) * sg;
    const pz_real u = -kz + fhat - u_d; /* (B.5) */

    if (!pz_isfinite(u) || !pz_isfinite(r_d) || !pz_isfinite(rdot_d)) {
        return pz_step_safe_output(out, PZ_FAULT_NUMERIC, 0); /* nothing committed */
    }
    inst->r_d = r_d;
    inst->rdot_d = rdot_d;
    inst->r_started = 1;
    if (p->use_fhat) pz_mrc_commit(&inst->mrc, d_b_new);
    return pz_step_output(out, u, inst->u_max, s, 0, fhat, status);
}
