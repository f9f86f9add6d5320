/* Integral variable-structure controller (IVSC), Appendix C. See pz_ivsc.h. */
#include "pz/pz_ivsc.h"

#include "pz_numeric.h"
#include "pz_step_common.h"

/* All controller sources may be compiled as one translation unit (host_py/build_cffi.py):
 * every static name here carries the ivsc_ prefix. */
pz_status_t pz_ivsc_check_params(const pz_ivsc_params_t *p)
{
    if (p == NULL) return PZ_FAULT_PARAM;
    const pz_real scalars[] = {p->Ts, p->phi_l, p->cb_bar, p->eta, p->xi0, p->xi1, p->u_limit};
    if (!pz_all_finite(scalars, sizeof scalars / sizeof scalars[0]) ||
        !pz_all_finite(p->c, 5) || !pz_all_finite(p->alpha_eq, 4)) {
        return PZ_FAULT_PARAM;
    }
    if (!(p->Ts > 0) || p->cb_bar == 0 || !(p->eta > 0) || !(p->xi0 > 0) || !(p->xi1 >= 0)) {
        return PZ_FAULT_PARAM;
    }
    if (pz_ctrl_check_common(p->u_limit, p->use_fhat, p->antiwindup, &p->mrc) != PZ_OK) {
        return PZ_FAULT_PARAM;
    }
    return pz_isfinite(p->c[4] / p->cb_bar) ? PZ_OK : PZ_FAULT_PARAM; /* k_ref of init */
}

pz_status_t pz_ivsc_init(pz_ivsc_t *inst, const pz_ivsc_params_t *params)
{
    if (inst == NULL) return PZ_FAULT_UNINIT;
    if (pz_ctrl_init_verdict(&inst->magic, &inst->status, pz_ivsc_check_params(params))) {
        return inst->status;
    }
    inst->p = *params;
    inst->k_ref = params->c[4] / params->cb_bar;
    inst->u_max = pz_ctrl_init_common(&inst->mrc, params->use_fhat, &params->mrc, params->u_limit);
    return pz_ivsc_reset(inst); /* PZ_OK: nothing is latched */
}

pz_status_t pz_ivsc_reset(pz_ivsc_t *inst)
{
    return PZ_ISTEP_RESET(inst);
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

pz_status_t pz_ivsc_step(pz_ivsc_t *inst, const pz_ivsc_input_t *in, pz_ivsc_output_t *out)
{
    const uint32_t refused = pz_step_guard(PZ_STEP_LATCHED(inst), in, out);
    if (refused != PZ_OK) return refused;
    pz_istep_t st;
    PZ_ISTEP_BEGIN(&st, inst, 0, in);
    pz_real s, s_old; /* the law at the candidate and at the old integral */
    const pz_real u = ivsc_law(inst, in->x, in->r, st.z, st.fhat, &s);
    const pz_real u_old = ivsc_law(inst, in->x, in->r, st.z_old, st.fhat, &s_old);
    return PZ_ISTEP_FINISH(&st, inst, in, u, s, u_old, s_old, out);
}
