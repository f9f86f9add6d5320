/* LQR with integral action. See pz_lqr.h. */
#include "pz/pz_lqr.h"

#include "pz_numeric.h"
#include "pz_step_common.h"

/* All controller sources may be compiled as one translation unit (host_py/build_cffi.py):
 * every static name here carries the lqr_ prefix. */
uint32_t pz_lqr_check_params(const pz_lqr_params_t *p)
{
    if (p == 0) return PZ_FAULT_PARAM;
    const pz_real scalars[] = {p->Ts, p->phi_l, p->u_limit};
    if (!pz_all_finite(scalars, sizeof scalars / sizeof scalars[0]) ||
        !pz_all_finite(p->k, 5)) {
        return PZ_FAULT_PARAM;
    }
    if (!(p->Ts > 0)) return PZ_FAULT_PARAM;
    if (!(p->u_limit > 0) || p->u_limit > (pz_real)PZ_U_ABS_MAX) return PZ_FAULT_PARAM;
    if (p->use_fhat > 1 || p->antiwindup > 1) return PZ_FAULT_PARAM;
    if (p->use_fhat && pz_mrc_check_params(&p->mrc) != PZ_OK) return PZ_FAULT_PARAM;
    return PZ_OK;
}

uint32_t pz_lqr_init(pz_lqr_t *inst, const pz_lqr_params_t *params)
{
    if (inst == 0) return PZ_FAULT_PARAM;
    inst->status = pz_lqr_check_params(params);
    if (inst->status != PZ_OK) return inst->status; /* latched: step outputs 0 V */
    inst->p = *params;
    const pz_lqr_params_t *p = &inst->p;
    if (p->use_fhat) {
        (void)pz_mrc_init(&inst->mrc, &p->mrc);
    } else {
        inst->mrc.p.n_elements = 0;
    }
    inst->u_max = p->u_limit < (pz_real)PZ_U_ABS_MAX ? p->u_limit : (pz_real)PZ_U_ABS_MAX;
    pz_lqr_reset(inst);
    return PZ_OK;
}

void pz_lqr_reset(pz_lqr_t *inst)
{
    inst->z_hi = 0;
    inst->z_lo = 0;
    pz_mrc_reset(&inst->mrc);
    inst->status &= ~(uint32_t)PZ_FAULT_STATE;
}

/* u = -K [x; z] + fhat for a given integral z. */
static pz_real lqr_law(const pz_lqr_t *inst, const pz_real x[4], pz_real z, pz_real fhat)
{
    const pz_real *k = inst->p.k;
    return -(k[0] * x[0] + k[1] * x[1] + k[2] * x[2] + k[3] * x[3] + k[4] * z) + fhat;
}

uint32_t pz_lqr_step(pz_lqr_t *inst, const pz_lqr_input_t *in, pz_lqr_output_t *out)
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
    const pz_lqr_params_t *p = &inst->p;
    uint32_t status = PZ_OK;

    /* Candidate integral: forward rectangle, compensated sum (as the ICSMC). */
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

    pz_real u = lqr_law(inst, in->x, z, fhat);
    if (p->antiwindup && pz_isfinite(u) && pz_abs(u) > inst->u_max) {
        /* Conditional integration: keep the old z if integrating deepens saturation. */
        const pz_real u_old = lqr_law(inst, in->x, z_old, fhat);
        if (pz_isfinite(u_old) && pz_abs(u_old) <= pz_abs(u)) {
            z_hi = inst->z_hi;
            z_lo = inst->z_lo;
            z = z_old;
            u = u_old;
            status |= PZ_STATUS_INT_HELD;
        }
    }
    if (!pz_isfinite(u) || !pz_isfinite(z_hi) || !pz_isfinite(z_lo)) {
        return pz_step_safe_output(out, PZ_FAULT_NUMERIC, z_old); /* nothing committed */
    }
    inst->z_hi = z_hi;
    inst->z_lo = z_lo;
    if (p->use_fhat) pz_mrc_commit(&inst->mrc, d_b_new);
    return pz_step_output(out, u, inst->u_max, 0, z, fhat, status);
}
