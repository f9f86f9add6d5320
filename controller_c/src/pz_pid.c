/* PI/PID baseline on the tip error. See pz_pid.h. */
#include "pz/pz_pid.h"

#include "pz_numeric.h"
#include "pz_step_common.h"

/* All controller sources may be compiled as one translation unit (host_py/build_cffi.py):
 * every static name here carries the pid_ prefix. */
pz_status_t pz_pid_check_params(const pz_pid_params_t *p)
{
    if (p == NULL) return PZ_FAULT_PARAM;
    const pz_real v[] = {p->Ts, p->phi_l, p->kp, p->ki, p->kd, p->tau_d, p->u_limit};
    if (!pz_all_finite(v, sizeof v / sizeof v[0]) || !(p->Ts > 0) || !(p->tau_d >= 0) ||
        !pz_isfinite(p->kd / (p->tau_d + p->Ts))) {
        return PZ_FAULT_PARAM;
    }
    return pz_ctrl_check_common(p->u_limit, p->use_fhat, p->antiwindup, &p->mrc);
}

pz_status_t pz_pid_init(pz_pid_t *inst, const pz_pid_params_t *params)
{
    if (inst == NULL) return PZ_FAULT_UNINIT;
    if (pz_ctrl_init_verdict(&inst->magic, &inst->status, pz_pid_check_params(params))) {
        return inst->status;
    }
    inst->p = *params;
    inst->u_max = pz_ctrl_init_common(&inst->mrc, params->use_fhat, &params->mrc, params->u_limit);
    inst->d_a = params->tau_d / (params->tau_d + params->Ts);
    inst->d_b = params->kd / (params->tau_d + params->Ts);
    return pz_pid_reset(inst); /* PZ_OK: nothing is latched */
}

pz_status_t pz_pid_reset(pz_pid_t *inst)
{
    if (inst == NULL || inst->magic != PZ_INIT_MAGIC) return PZ_FAULT_UNINIT;
    inst->d = 0;
    inst->e_prev = 0;
    inst->started = 0u;
    return PZ_ISTEP_RESET(inst);
}

pz_status_t pz_pid_step(pz_pid_t *inst, const pz_pid_input_t *in, pz_pid_output_t *out)
{
    const uint32_t refused = pz_step_guard(PZ_STEP_LATCHED(inst), in, out);
    if (refused != PZ_OK) return refused;
    if (!pz_isfinite(inst->d) || !pz_isfinite(inst->e_prev)) {
        inst->status |= PZ_FAULT_STATE; /* until reset */
        return pz_step_safe_output(out, inst->status, 0);
    }
    pz_istep_t st;
    PZ_ISTEP_BEGIN(&st, inst, 0, in);
    const pz_real e = in->r - inst->p.phi_l * in->x[0];
    const pz_real e_prev = inst->started ? inst->e_prev : e;
    const pz_real d = inst->d_a * inst->d + inst->d_b * (e - e_prev);
    const pz_real pd = inst->p.kp * e + d;
    const pz_real u = pd + inst->p.ki * st.z + st.fhat;
    const pz_real u_old = pd + inst->p.ki * st.z_old + st.fhat;
    const uint32_t status = PZ_ISTEP_FINISH(&st, inst, in, u, d, u_old, d, out);
    if ((status & PZ_FAULT_MASK) == 0u) { /* committed: the derivative's memory too */
        inst->d = d;
        inst->e_prev = e;
        inst->started = 1u;
    }
    return status;
}
