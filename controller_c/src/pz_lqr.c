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
    if (inst == 0) return PZ_FAULT_UNINIT;
    inst->magic = PZ_INIT_MAGIC;
    inst->status = pz_lqr_check_params(params);
    if (inst->status != PZ_OK) return inst->status; /* latched: step outputs 0 V */
    inst->p = *params;
    const pz_lqr_params_t *p = &inst->p;
    if (p->use_fhat) {
        (void)pz_mrc_init(&inst->mrc, &p->mrc);
    } else {
        inst->mrc.p.n_elements = 0;
        inst->mrc.magic = 0;
    }
    inst->u_max = p->u_limit < (pz_real)PZ_U_ABS_MAX ? p->u_limit : (pz_real)PZ_U_ABS_MAX;
    (void)pz_lqr_reset(inst);
    return PZ_OK;
}

uint32_t pz_lqr_reset(pz_lqr_t *inst)
{
    if (inst == 0 || inst->magic != PZ_INIT_MAGIC) return PZ_FAULT_UNINIT;
    inst->z_hi = 0;
    inst->z_lo = 0;
    if (inst->p.use_fhat) (void)pz_mrc_reset(&inst->mrc);
    inst->status &= ~(uint32_t)PZ_FAULT_STATE;
    return inst->status;
}

uint32_t pz_lqr_step(pz_lqr_t *inst, const pz_lqr_input_t *in, pz_lqr_output_t *out)
{
    if (inst == 0 || in == 0 || out == 0 || inst->magic != PZ_INIT_MAGIC) {
        return pz_step_uninit(out);
    }
    if (inst->status & PZ_FAULT_MASK) return pz_step_safe_output(out, inst->status, 0);
    const pz_lqr_params_t *p = &inst->p;
    pz_mrc_t *mrc = p->use_fhat ? &inst->mrc : 0;
    pz_istep_t st;
    pz_istep_begin(&st, inst->z_hi, inst->z_lo, p->Ts, p->phi_l, mrc, 0, in);
    /* u = -K [x; z] + fhat, affine in z */
    const pz_real *k = p->k;
    const pz_real *x = in->x;
    const pz_real kx = k[0] * x[0] + k[1] * x[1] + k[2] * x[2] + k[3] * x[3];
    const pz_real u = -(kx + k[4] * st.z) + st.fhat;
    const pz_real u_old = -(kx + k[4] * st.z_old) + st.fhat;
    return pz_istep_finish(&st, &inst->status, &inst->z_hi, &inst->z_lo, mrc, p->antiwindup,
                           inst->u_max, in, u, 0, u_old, 0, out);
}
