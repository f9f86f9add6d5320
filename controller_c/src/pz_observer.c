/* Fixed-rate state observer (Kalman / Luenberger predictor-corrector). See pz_observer.h. */
#include "pz/pz_observer.h"

#include "pz_numeric.h"

/* Local names carry an obs_ prefix: build_cffi.py compiles all sources as one unit. */
#ifdef PZ_REAL_DOUBLE
#define PZ_OBS_NAN __builtin_nan("")
#else
#define PZ_OBS_NAN __builtin_nanf("")
#endif

uint32_t pz_observer_check_params(const pz_observer_params_t *p)
{
    if (p == 0) return PZ_FAULT_PARAM;
    if (!pz_all_finite(p->x_scale, PZ_OBS_NX) || !pz_all_finite(p->y_scale, PZ_OBS_NY) ||
        !pz_all_finite(&p->ad_delta[0][0], PZ_OBS_NX * PZ_OBS_NX) ||
        !pz_all_finite(p->bd, PZ_OBS_NX) ||
        !pz_all_finite(&p->c[0][0], PZ_OBS_NY * PZ_OBS_NX) ||
        !pz_all_finite(&p->l[0][0], PZ_OBS_NX * PZ_OBS_NY)) {
        return PZ_FAULT_PARAM;
    }
    for (uint32_t i = 0; i < PZ_OBS_NX; ++i) {
        if (!(p->x_scale[i] > 0)) return PZ_FAULT_PARAM;
    }
    for (uint32_t j = 0; j < PZ_OBS_NY; ++j) {
        if (!(p->y_scale[j] > 0)) return PZ_FAULT_PARAM;
    }
    if (p->channel_mask == 0 || (p->channel_mask & ~(uint32_t)PZ_OBS_CH_ALL) != 0) {
        return PZ_FAULT_PARAM;
    }
    if (p->use_mrc > 1) return PZ_FAULT_PARAM;
    if (p->use_mrc && pz_mrc_check_params(&p->mrc) != PZ_OK) return PZ_FAULT_PARAM;
    return PZ_OK;
}

uint32_t pz_observer_init(pz_observer_t *inst, const pz_observer_params_t *params)
{
    if (inst == 0) return PZ_FAULT_PARAM;
    inst->status = pz_observer_check_params(params);
    if (inst->status != PZ_OK) return inst->status; /* latched: correct outputs NaN */
    inst->p = *params;
    if (inst->p.use_mrc) {
        (void)pz_mrc_init(&inst->mrc, &inst->p.mrc);
    } else {
        inst->mrc.p.n_elements = 0;
    }
    for (uint32_t i = 0; i < PZ_OBS_NX; ++i) {
        inst->inv_x_scale[i] = (pz_real)1 / params->x_scale[i];
    }
    for (uint32_t j = 0; j < PZ_OBS_NY; ++j) {
        inst->inv_y_scale[j] = (pz_real)1 / params->y_scale[j];
    }
    (void)pz_observer_reset(inst, 0);
    return PZ_OK;
}

uint32_t pz_observer_reset(pz_observer_t *inst, const pz_real *x0)
{
    if (inst == 0) return PZ_FAULT_UNINIT;
    uint32_t status = PZ_OK;
    for (uint32_t i = 0; i < PZ_OBS_NX; ++i) inst->xs[i] = 0;
    inst->fhat = 0;
    if (inst->status & PZ_FAULT_PARAM) return inst->status; /* no valid parameters */
    if (x0 != 0) {
        if (pz_all_finite(x0, PZ_OBS_NX)) {
            for (uint32_t i = 0; i < PZ_OBS_NX; ++i) inst->xs[i] = x0[i] * inst->inv_x_scale[i];
        } else {
            status = PZ_FAULT_INPUT;
        }
    }
    if (inst->p.use_mrc) {
        pz_mrc_reset(&inst->mrc);
        /* As the emulator: the memory as if Q had been ramped from 0 to x0[2]. */
        inst->fhat = pz_mrc_update(&inst->mrc, inst->xs[2] * inst->p.x_scale[2]);
    }
    inst->status &= ~(uint32_t)PZ_FAULT_STATE;
    return status | inst->status;
}

static uint32_t obs_fault_output(pz_observer_output_t *out, uint32_t status)
{
    for (uint32_t i = 0; i < PZ_OBS_NX; ++i) out->x[i] = PZ_OBS_NAN; /* ICSMC -> 0 V */
    for (uint32_t j = 0; j < PZ_OBS_NY; ++j) out->innov[j] = 0;
    out->fhat = 0;
    out->status = status;
    return status;
}

/* Latch a state fault if the stored estimate is not finite; the latched bits. */
static uint32_t obs_latched(pz_observer_t *inst)
{
    if (!(inst->status & PZ_FAULT_MASK) && !pz_all_finite(inst->xs, PZ_OBS_NX)) {
        inst->status |= PZ_FAULT_STATE; /* until reset */
    }
    return inst->status & PZ_FAULT_MASK;
}

uint32_t pz_observer_correct(pz_observer_t *inst, const pz_observer_meas_t *meas,
                             pz_observer_output_t *out)
{
    if (inst == 0 || meas == 0 || out == 0) {
        if (out != 0) (void)obs_fault_output(out, PZ_FAULT_UNINIT);
        return PZ_FAULT_UNINIT;
    }
    if (obs_latched(inst)) return obs_fault_output(out, inst->status);
    const pz_observer_params_t *p = &inst->p;
    uint32_t status = PZ_OK;

    /* Innovation nu_j = ys_j - c_j xs (scaled), used channels with a finite value only. */
    pz_real nu[PZ_OBS_NY];
    for (uint32_t j = 0; j < PZ_OBS_NY; ++j) {
        nu[j] = 0;
        if (!(p->channel_mask & (1u << j))) continue;
        const pz_real ys = meas->y[j] * inst->inv_y_scale[j];
        if (!pz_isfinite(ys)) {
            status |= PZ_FAULT_INPUT; /* skip this channel's correction this step */
            continue;
        }
        pz_real cx = 0;
        for (uint32_t i = 0; i < PZ_OBS_NX; ++i) cx += p->c[j][i] * inst->xs[i];
        nu[j] = ys - cx;
    }
    /* x+ = x- + L nu; nothing is committed unless the result is finite. */
    pz_real xn[PZ_OBS_NX];
    for (uint32_t i = 0; i < PZ_OBS_NX; ++i) {
        pz_real dx = 0;
        for (uint32_t j = 0; j < PZ_OBS_NY; ++j) dx += p->l[i][j] * nu[j];
        xn[i] = inst->xs[i] + dx;
    }
    if (!pz_all_finite(nu, PZ_OBS_NY) || !pz_all_finite(xn, PZ_OBS_NX)) {
        status |= PZ_FAULT_NUMERIC; /* finite inputs overflowed: keep the prior */
        for (uint32_t i = 0; i < PZ_OBS_NX; ++i) xn[i] = inst->xs[i];
        for (uint32_t j = 0; j < PZ_OBS_NY; ++j) nu[j] = 0;
    }
    for (uint32_t i = 0; i < PZ_OBS_NX; ++i) {
        inst->xs[i] = xn[i];
        out->x[i] = xn[i] * p->x_scale[i];
    }
    for (uint32_t j = 0; j < PZ_OBS_NY; ++j) out->innov[j] = nu[j] * p->y_scale[j];
    if (p->use_mrc) inst->fhat = pz_mrc_update(&inst->mrc, out->x[2]);
    out->fhat = inst->fhat;
    out->status = status;
    return status;
}

uint32_t pz_observer_predict(pz_observer_t *inst, pz_real u)
{
    if (inst == 0) return PZ_FAULT_UNINIT;
    if (obs_latched(inst)) return inst->status;
    const pz_observer_params_t *p = &inst->p;
    uint32_t status = PZ_OK;
    if (!pz_isfinite(u)) {
        u = 0;
        status |= PZ_FAULT_INPUT;
    }
    const pz_real v = p->use_mrc ? u - inst->fhat : u;
    /* x- = x+ + (Ad - I) x+ + Bd v (delta form). */
    pz_real xn[PZ_OBS_NX];
    for (uint32_t i = 0; i < PZ_OBS_NX; ++i) {
        pz_real dx = p->bd[i] * v;
        for (uint32_t k = 0; k < PZ_OBS_NX; ++k) dx += p->ad_delta[i][k] * inst->xs[k];
        xn[i] = inst->xs[i] + dx;
    }
    if (!pz_all_finite(xn, PZ_OBS_NX)) return status | PZ_FAULT_NUMERIC; /* not committed */
    for (uint32_t i = 0; i < PZ_OBS_NX; ++i) inst->xs[i] = xn[i];
    return status;
}

void pz_observer_get_state(const pz_observer_t *inst, pz_real x[PZ_OBS_NX])
{
    if (x == 0) return;
    const int ok = inst != 0 && !(inst->status & PZ_FAULT_MASK);
    for (uint32_t i = 0; i < PZ_OBS_NX; ++i) {
        x[i] = ok ? inst->xs[i] * inst->p.x_scale[i] : PZ_OBS_NAN;
    }
}
