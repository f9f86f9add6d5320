/* Integral continuous sliding-mode controller (ICSMC). See pz_icsmc.h. */
#include "pz/pz_icsmc.h"

#include "pz_numeric.h"
#include "pz_step_common.h"

pz_status_t pz_icsmc_check_params(const pz_icsmc_params_t *p)
{
    if (p == NULL) return PZ_FAULT_PARAM;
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
    for (int i = 0; i < 4; ++i) {
        if (!(p->delta[i] > 0)) return PZ_FAULT_PARAM;
    }
    /* The precomputed coefficients (pz_icsmc_t) must be finite. */
    const pz_real g = p->cb_bar / p->lambda;
    pz_real pre[8] = {g,
                      (p->beta_sup - p->beta_bar + p->delta_d) * g,
                      (p->gamma_sup - p->gamma_bar) * p->c[4] * g,
                      (p->gamma_inf - p->gamma_bar) * p->c[4] * g,
                      p->gamma_bar * p->c[4], 0, 0, 0};
    for (int i = 0; i < 3; ++i) pre[5 + i] = (p->alpha_sup[i] - p->alpha_bar[i] + p->delta[i]) * g;
    if (!pz_all_finite(pre, 8) ||
        !pz_isfinite((p->alpha_sup[3] - p->alpha_bar[3] + p->delta[3]) * g)) {
        return PZ_FAULT_PARAM;
    }
    return pz_ctrl_check_common(p->u_limit, p->use_fhat, p->antiwindup, &p->mrc);
}

/* No feedforward: zero coefficients and diagnostics. */
static void icsmc_clear_ff(pz_icsmc_t *inst)
{
    inst->has_ff = 0u;
    for (int i = 0; i < 4; ++i) {
        for (int j = 0; j < 5; ++j) inst->ff_x[i][j] = 0;
        inst->xd[i] = 0;
    }
    for (int j = 0; j < 5; ++j) inst->ff_u[j] = 0;
    inst->u_ff = 0;
}

pz_status_t pz_icsmc_init(pz_icsmc_t *inst, const pz_icsmc_params_t *params)
{
    if (inst == NULL) return PZ_FAULT_UNINIT;
    icsmc_clear_ff(inst);
    if (pz_ctrl_init_verdict(&inst->magic, &inst->status, pz_icsmc_check_params(params))) {
        return inst->status;
    }
    inst->p = *params;
    const pz_icsmc_params_t *p = &inst->p;
    inst->u_max = pz_ctrl_init_common(&inst->mrc, p->use_fhat, &p->mrc, p->u_limit);
    /* Everything the step can precompute, so the step is a fixed short sequence. */
    const pz_real g = p->cb_bar / p->lambda;
    for (int i = 0; i < 4; ++i) {
        inst->kg[i] = (p->alpha_sup[i] - p->alpha_bar[i] + p->delta[i]) * g; /* (22) */
    }
    inst->kbg = (p->beta_sup - p->beta_bar + p->delta_d) * g; /* (23) */
    /* (24): g~ = gamma_sup for c5 r > 0, gamma_inf for c5 r < 0; at c5 r = 0 the term
     * vanishes. By the sign of r: */
    const pz_real g_sup = (p->gamma_sup - p->gamma_bar) * p->c[4] * g;
    const pz_real g_inf = (p->gamma_inf - p->gamma_bar) * p->c[4] * g;
    const int c5_pos = p->c[4] > 0;
    inst->g_rpos = c5_pos ? g_sup : g_inf;
    inst->g_rneg = c5_pos ? g_inf : g_sup;
    if (p->c[4] == 0) inst->g_rpos = inst->g_rneg = 0;
    inst->gbar_c5 = p->gamma_bar * p->c[4];
    return pz_icsmc_reset(inst); /* PZ_OK: nothing is latched */
}

/* The inverse of (8) along v = [r, r', r'', r''', r''''] (pz_icsmc.h): with ip = 1/phi_l and
 * a = -ip / k1, q_d^(j) = ip v_j and Q_d^(j) = a (k v_j + g v_{j+1} + m v_{j+2}). */
static void icsmc_ff_coefficients(pz_real fx[4][5], pz_real fu[5], pz_real phi_l,
                                  const pz_ff_model_t *md)
{
    const pz_real ip = (pz_real)1 / phi_l;
    const pz_real a = -ip / md->k1;
    const pz_real ka = md->k * a, ga = md->g * a, ma = md->m * a;
    for (int i = 0; i < 4; ++i) {
        for (int j = 0; j < 5; ++j) fx[i][j] = 0;
    }
    fx[0][0] = ip;
    fx[1][1] = ip;
    fx[2][0] = ka; fx[2][1] = ga; fx[2][2] = ma;
    fx[3][1] = ka; fx[3][2] = ga; fx[3][3] = ma;
    /* u_lin = L Q_d'' + R Q_d' + k2 Q_d + k3 q_d */
    fu[0] = md->k2 * ka + md->k3 * ip;
    fu[1] = md->k2 * ga + md->R * ka;
    fu[2] = md->k2 * ma + md->R * ga + md->L * ka;
    fu[3] = md->R * ma + md->L * ga;
    fu[4] = md->L * ma;
}

pz_status_t pz_icsmc_ff_check_params(const pz_icsmc_ff_params_t *params)
{
    if (params == NULL || pz_icsmc_check_params(&params->icsmc) != PZ_OK) return PZ_FAULT_PARAM;
    const pz_ff_model_t *md = &params->model;
    const pz_real m[] = {md->m, md->g, md->k, md->k1, md->k2, md->k3, md->L, md->R};
    if (!(pz_all_finite(m, 8) && md->m > 0 && md->L > 0 && md->k1 != 0)) return PZ_FAULT_PARAM;
    pz_real fx[4][5], fu[5];
    icsmc_ff_coefficients(fx, fu, params->icsmc.phi_l, md);
    return pz_all_finite(&fx[0][0], 20) && pz_all_finite(fu, 5) ? PZ_OK : PZ_FAULT_PARAM;
}

pz_status_t pz_icsmc_ff_init(pz_icsmc_ff_t *inst, const pz_icsmc_ff_params_t *params)
{
    if (inst == NULL) return PZ_FAULT_UNINIT;
    if (params == NULL) {
        inst->magic = PZ_INIT_MAGIC;
        inst->status = PZ_FAULT_PARAM;
        return inst->status;
    }
    const uint32_t st = pz_icsmc_init(inst, &params->icsmc);
    if (st != PZ_OK) return st;
    const pz_ff_model_t *md = &params->model;
    const pz_real m[] = {md->m, md->g, md->k, md->k1, md->k2, md->k3, md->L, md->R};
    pz_real fx[4][5], fu[5];
    int ok = pz_all_finite(m, 8) && md->m > 0 && md->L > 0 && md->k1 != 0;
    if (ok) {
        icsmc_ff_coefficients(fx, fu, inst->p.phi_l, md);
        ok = pz_all_finite(&fx[0][0], 20) && pz_all_finite(fu, 5);
    }
    if (!ok) {
        inst->status = PZ_FAULT_PARAM; /* latched: step outputs 0 V */
        return inst->status;
    }
    for (int i = 0; i < 4; ++i) {
        for (int j = 0; j < 5; ++j) inst->ff_x[i][j] = fx[i][j];
    }
    for (int j = 0; j < 5; ++j) inst->ff_u[j] = fu[j];
    inst->has_ff = 1u;
    return PZ_OK;
}

pz_status_t pz_icsmc_ff_reset(pz_icsmc_ff_t *inst)
{
    return pz_icsmc_reset(inst);
}

pz_status_t pz_icsmc_reset(pz_icsmc_t *inst)
{
    return PZ_ISTEP_RESET(inst);
}

/* The law (13), affine in the integral once x, r and fhat are fixed (see pz_icsmc_t):
 *   u(z) = u0 - w_gain (s_x + c5 z).
 * With the feedforward (has_ff; rd = the reference's derivatives, NULL = zeros) the same
 * on e = x - x_d, with u_lin in place of -gbar c5 r (pz_icsmc.h). The entry points refuse
 * NULL and uninitialised instances; a latched fault is refused here (pz_step_guard's
 * order, once for the four of them). */
static inline uint32_t icsmc_run(pz_icsmc_t *inst, const pz_icsmc_input_t *in,
                                 const pz_real *rd, const pz_real *fhat_ext,
                                 pz_icsmc_output_t *out)
{
    if (inst->status & PZ_FAULT_MASK) return pz_step_safe_output(out, inst->status, 0);
    const pz_icsmc_params_t *p = &inst->p;
    const int ff = inst->has_ff != 0u;
    if (ff && rd != NULL && !pz_all_finite(rd, 4)) {
        /* the precedence of pz_istep_fault: a corrupted integral first */
        if (!pz_isfinite(inst->z_hi) || !pz_isfinite(inst->z_lo)) {
            inst->status |= PZ_FAULT_STATE;
            return pz_step_safe_output(out, inst->status, 0);
        }
        return pz_step_safe_output(out, PZ_FAULT_INPUT, inst->z_hi + inst->z_lo);
    }
    pz_istep_t st;
    PZ_ISTEP_BEGIN(&st, inst, fhat_ext, in);
    const pz_real zero = 0;

    const pz_real *x = in->x;
    const pz_real r = in->r;
    pz_real x0 = x[0], x1 = x[1], x2 = x[2], x3 = x[3];
    pz_real u_ref = 0;
    if (ff) {
        const pz_real v[5] = {r, rd ? rd[0] : zero, rd ? rd[1] : zero, rd ? rd[2] : zero,
                              rd ? rd[3] : zero};
        /* x_d = ff_x . v over the inverse's nonzero entries only (icsmc_ff_coefficients
         * zeroes the rest): the same sums as the whole rows (a zero product adds nothing
         * to a finite sum; at most the sign of an exact zero differs), 12 multiply-adds
         * fewer a sample */
        const pz_real(*f)[5] = inst->ff_x;
        pz_real xd[4];
        xd[0] = f[0][0] * v[0];
        xd[1] = f[1][1] * v[1];
        xd[2] = f[2][0] * v[0] + f[2][1] * v[1] + f[2][2] * v[2];
        xd[3] = f[3][1] * v[1] + f[3][2] * v[2] + f[3][3] * v[3];
        for (int i = 0; i < 4; ++i) inst->xd[i] = xd[i];
        const pz_real *fu = inst->ff_u;
        u_ref = fu[0] * v[0] + fu[1] * v[1] + fu[2] * v[2] + fu[3] * v[3] + fu[4] * v[4];
        inst->u_ff = u_ref;
        x0 -= xd[0];
        x1 -= xd[1];
        x2 -= xd[2];
        x3 -= xd[3];
    }
    const pz_real lin = p->alpha_bar[0] * x0 + p->alpha_bar[1] * x1 + p->alpha_bar[2] * x2 +
                        p->alpha_bar[3] * x3;
    const pz_real s_x = p->c[0] * x0 + p->c[1] * x1 + p->c[2] * x2 + p->c[3] * x3;
    const pz_real g_r = r > 0 ? inst->g_rpos : (r < 0 ? inst->g_rneg : (pz_real)0);
    const pz_real w_gain = inst->kg[0] * x0 * x0 + inst->kg[1] * x1 * x1 +
                           inst->kg[2] * x2 * x2 + inst->kg[3] * x3 * x3 + inst->kbg +
                           g_r * r; /* (22), (23) times CB / lambda */
    const pz_real u0 = ff ? st.fhat - lin - p->beta_bar + u_ref
                          : st.fhat - lin - p->beta_bar - inst->gbar_c5 * r;
    const pz_real c5 = p->c[4];
    const pz_real s = s_x + c5 * st.z;
    const pz_real s_old = s_x + c5 * st.z_old;
    return PZ_ISTEP_FINISH(&st, inst, in, u0 - w_gain * s, s, u0 - w_gain * s_old, s_old, out);
}

pz_status_t pz_icsmc_step(pz_icsmc_t *inst, const pz_icsmc_input_t *in, pz_icsmc_output_t *out)
{
    if (PZ_STEP_LATCHED(inst) == NULL || in == NULL || out == NULL) return pz_step_uninit(out);
    return icsmc_run(inst, in, 0, 0, out);
}

pz_status_t pz_icsmc_step_fhat(pz_icsmc_t *inst, const pz_icsmc_input_t *in, pz_real fhat,
                               pz_icsmc_output_t *out)
{
    if (PZ_STEP_LATCHED(inst) == NULL || in == NULL || out == NULL) return pz_step_uninit(out);
    return icsmc_run(inst, in, 0, &fhat, out);
}

/* The feedforward input starts with the neutral input's fields (x, r). */
static inline void icsmc_ff_in(const pz_icsmc_ff_input_t *in, pz_icsmc_input_t *base)
{
    for (int i = 0; i < 4; ++i) base->x[i] = in->x[i];
    base->r = in->r;
}

pz_status_t pz_icsmc_ff_step(pz_icsmc_ff_t *inst, const pz_icsmc_ff_input_t *in,
                             pz_icsmc_ff_output_t *out)
{
    if (PZ_STEP_LATCHED(inst) == NULL || in == NULL || out == NULL) return pz_step_uninit(out);
    pz_icsmc_input_t base;
    icsmc_ff_in(in, &base);
    return icsmc_run(inst, &base, in->rd, 0, out);
}

pz_status_t pz_icsmc_ff_step_fhat(pz_icsmc_ff_t *inst, const pz_icsmc_ff_input_t *in,
                                  pz_real fhat, pz_icsmc_ff_output_t *out)
{
    if (PZ_STEP_LATCHED(inst) == NULL || in == NULL || out == NULL) return pz_step_uninit(out);
    pz_icsmc_input_t base;
    icsmc_ff_in(in, &base);
    return icsmc_run(inst, &base, in->rd, &fhat, out);
}
