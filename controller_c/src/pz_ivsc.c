/* Integral variable-structure controller (IVSC), Appendix C. See pz_ivsc.h. */
#include "pz/pz_ivsc.h"

#include "pz_numeric.h"
#include "pz_step_common.h"

/* All controller sources may be compiled as one translation unit (host_py/build_cffi.py):
 * every static name here carries the ivsc_ prefix. */
uint32_t pz_ivsc_check_params(const pz_ivsc_params_t *p)
{
    if (p == 0) return PZ_FAULT_PARAM;
    const pz_real scalars[] = {p->Ts, p->phi_l, p->cb_bar, p->eta, p->xi0, p->xi1, p->u_limit};
    if (!pz_all_finite(scalars, sizeof scalars / sizeof scalars[0]) ||
        !pz_all_finite(p->c, 5) || !pz_all_finite(p->alpha_eq, 4)) {
        return PZ_FAULT_PARAM;
    }
    if (!(p->Ts > 0) || p->cb_bar == 0 || !(p->eta > 0) || !(p->xi0 > 0) || !(p->xi1 >= 0)) {
        return PZ_FAULT_PARAM;
    }
    if (!pz_isfinite(p->c[4] / p->cb_bar)) return PZ_FAULT_PARAM;
    if (!(p->u_limit > 0) || p->u_limit > (pz_real)PZ_U_ABS_MAX) return PZ_FAULT_PARAM;
    if (p->use_fhat > 1 || p->antiwindup > 1) return PZ_FAULT_PARAM;
    if (p->use_fhat && pz_mrc_check_params(&p->mrc) != PZ_OK) return PZ_FAULT_PARAM;
    return PZ_OK;
}

uint32_t pz_ivsc_init(pz_ivsc_t *inst, const pz_ivsc_params_t *params)
{
    if (inst == 0) return PZ_FAULT_PARAM;
    inst->status = pz_ivsc_check_params(params);
    if (inst->status != PZ_OK) return inst->status; /* latched: step outputs 0 V */
    inst->p = *params;
    const pz_ivsc_params_t *p = &inst->p;
    if (p->use_fhat) {
        (void)pz_mrc_init(&inst->mrc, &p->mrc);
    } else {
        inst->mrc.p.n_elements = 0;
    }
    inst->k_ref = p->c[4] / p->cb_bar;
    inst->u_max = p->u_limit < (pz_real)PZ_U_ABS_MAX ? p->u_limit : (pz_real)PZ_U_ABS_MAX;
    pz_ivsc_reset(inst);
    return PZ_OK;
}

void pz_ivsc_reset(pz_ivsc_t *inst)
{
    inst->z_hi = 0;
    inst->z_lo = 0;
    pz_mrc_reset(&inst->mrc);
    inst->status &= ~(uint32_t)PZ_FAULT_STATE;
}

/* u = u_eq + u_s, (C.2)-(C.5), for a given integral z; s is returned through *s_out. */
static pz_real ivsc_law(const pz_ivsc_t *inst, const pz_real x[4], pz_real r, pz_real z,
                        pz_real fhat, pz_real *s_out)
{
    const pz_ivsc_params_t *p = &inst->p;
    const pz_real s = p->c[0] * x[0] + p->c[1] * x[1] + p->c[2] * x[2] + p->c[3] * x[3] +
                      p->c[4] * z;
    const pz_real ax = p->alpha_eq[0] * x[0] + p->alpha_eq[1] * x[1] + p->alpha_eq[2] * x[2] +
                       p->alpha_eq[3] * x[3];
    const pz_real u_eq = -ax - inst->k_ref * r + fhat;                     /* (C.3) */
    const pz_real den = pz_abs(s) + p->xi0 + p->xi1 * pz_abs(p->phi_l * x[0] - r);
    const pz_real u_s = -p->eta * (s / den);                               /* (C.4), (C.5) */
    *s_out = s;
    return u_eq + u_s;
}

uint32_t pz_ivsc_step(pz_ivsc_t *inst, const pz_ivsc_input_t *in, pz_ivsc_output_t *out)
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
    const pz_ivsc_params_t *p = &inst->p;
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

    pz_real s;
    pz_real u = ivsc_law(inst, in->x, in->r, z, fhat, &s);
    if (p->antiwindup && pz_isfinite(u) && pz_abs(u) > inst->u_max) {
        /* Conditional integration: keep the old z if integrating deepens saturation. */
        pz_real s_old;
        const pz_real u_old = ivsc_law(inst, in->x, in->r, z_old, fhat, &s_old);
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
