/* LQR with integral action. See pz_lqr.h. */
#include "pz/pz_lqr.h"

#include "pz_numeric.h"
#include "pz_step_common.h"

/* All controller sources may be compiled as one translation unit (host_py/build_cffi.py):
 * every static name here carries the lqr_ prefix. */
pz_status_t pz_lqr_check_params(const pz_lqr_params_t *p)
{
    if (p == NULL) return PZ_FAULT_PARAM;
    const pz_real scalars[] = {p->Ts, p->phi_l, p->u_limit};
    if (!pz_all_finite(scalars, sizeof scalars / sizeof scalars[0]) ||
        !pz_all_finite(p->k, 5) || !(p->Ts > 0)) {
        return PZ_FAULT_PARAM;
    }
    return pz_ctrl_check_common(p->u_limit, p->use_fhat, p->antiwindup, &p->mrc);
}

pz_status_t pz_lqr_init(pz_lqr_t *inst, const pz_lqr_params_t *params)
{
    if (inst == NULL) return PZ_FAULT_UNINIT;
    if (pz_ctrl_init_verdict(&inst->magic, &inst->status, pz_lqr_check_params(params))) {
        return inst->status;
    }
    inst->p = *params;
    inst->u_max = pz_ctrl_init_common(&inst->mrc, params->use_fhat, &params->mrc, params->u_limit);
    return pz_lqr_reset(inst); /* PZ_OK: nothing is latched */
}

pz_status_t pz_lqr_reset(pz_lqr_t *inst)
{
    return PZ_ISTEP_RESET(inst);
}

pz_status_t pz_lqr_step(pz_lqr_t *inst, const pz_lqr_input_t *in, pz_lqr_output_t *out)
{
    const uint32_t refused = pz_step_guard(PZ_STEP_LATCHED(inst), in, out);
    if (refused != PZ_OK) return refused;
    pz_istep_t st;
    PZ_ISTEP_BEGIN(&st, inst, 0, in);
    /* u = -K [x; z] + fhat, affine in z */
    const pz_real *k = inst->p.k;
    const pz_real *x = in->x;
    const pz_real kx = k[0] * x[0] + k[1] * x[1] + k[2] * x[2] + k[3] * x[3];
    const pz_real u = -(kx + k[4] * st.z) + st.fhat;
    const pz_real u_old = -(kx + k[4] * st.z_old) + st.fhat;
    return PZ_ISTEP_FINISH(&st, inst, in, u, 0, u_old, 0, out);
}
