/* Fixed-rate state observer (Kalman / Luenberger predictor-corrector). See pz_observer.h. */
#include "pz/pz_observer.h"

#include "pz_numeric.h"

/* Local names carry an obs_ prefix: build_cffi.py compiles all sources as one unit. */
#ifdef PZ_REAL_DOUBLE
#define PZ_OBS_NAN __builtin_nan("")
#else
#define PZ_OBS_NAN __builtin_nanf("")
#endif

/* Scales within 2^-100 .. 2^100: their reciprocals are finite in float32 and double. */
#define PZ_OBS_SCALE_MIN ((pz_real)7.888609052210118e-31)
#define PZ_OBS_SCALE_MAX ((pz_real)1.2676506002282294e30)

static int obs_scale_ok(const pz_real *v, uint32_t n)
{
    for (uint32_t i = 0; i < n; ++i) {
        if (!(v[i] >= PZ_OBS_SCALE_MIN && v[i] <= PZ_OBS_SCALE_MAX)) return 0; /* NaN too */
    }
    return 1;
}

pz_status_t pz_observer_check_params(const pz_observer_params_t *p)
{
    if (p == NULL) return PZ_FAULT_PARAM;
    if (!pz_all_finite(&p->ad_delta[0][0], PZ_OBS_NX * PZ_OBS_NX) ||
        !pz_all_finite(p->bd, PZ_OBS_NX) ||
        !pz_all_finite(&p->c[0][0], PZ_OBS_NY * PZ_OBS_NX) ||
        !pz_all_finite(&p->l[0][0], PZ_OBS_NX * PZ_OBS_NY)) {
        return PZ_FAULT_PARAM;
    }
    if (!obs_scale_ok(p->x_scale, PZ_OBS_NX) || !obs_scale_ok(p->y_scale, PZ_OBS_NY)) {
        return PZ_FAULT_PARAM;
    }
    if (p->channel_mask == 0 || (p->channel_mask & ~(uint32_t)PZ_OBS_CH_ALL) != 0) {
        return PZ_FAULT_PARAM;
    }
    if (p->use_mrc > 1) return PZ_FAULT_PARAM;
    if (p->use_mrc && pz_mrc_check_params(&p->mrc) != PZ_OK) return PZ_FAULT_PARAM;
    return PZ_OK;
}

/* The predicted measurement C xs for the next correct; c_used has the rows of unused
 * channels zeroed at init, so this is 12 straight multiply-adds. */
static void obs_form_yhat(pz_observer_t *inst)
{
    const pz_real *x = inst->xs;
    for (uint32_t j = 0; j < PZ_OBS_NY; ++j) {
        const pz_real *c = inst->c_used[j];
        inst->yhat[j] = c[0] * x[0] + c[1] * x[1] + c[2] * x[2] + c[3] * x[3];
    }
    inst->yhat_valid = 1;
}

pz_status_t pz_observer_init(pz_observer_t *inst, const pz_observer_params_t *params)
{
    if (inst == NULL) return PZ_FAULT_UNINIT;
    inst->magic = PZ_INIT_MAGIC;
    inst->status = pz_observer_check_params(params);
    if (inst->status != PZ_OK) return inst->status; /* latched: correct outputs NaN */
    inst->p = *params;
    if (inst->p.use_mrc) {
        (void)pz_mrc_init(&inst->mrc, &inst->p.mrc);
    } else {
        inst->mrc.p.n_elements = 0;
        inst->mrc.magic = 0;
    }
    for (uint32_t i = 0; i < PZ_OBS_NX; ++i) {
        inst->inv_x_scale[i] = (pz_real)1 / params->x_scale[i];
        /* a little under REAL_MAX / scale, so that xs * scale cannot round up to inf */
        const pz_real lim = PZ_REAL_MAX / params->x_scale[i]; /* inf for a scale < 1 */
        inst->xs_lim[i] = (lim < PZ_REAL_MAX ? lim : PZ_REAL_MAX) * (pz_real)0.999;
    }
    for (uint32_t j = 0; j < PZ_OBS_NY; ++j) {
        inst->inv_y_scale[j] = (pz_real)1 / params->y_scale[j];
        const int used = (params->channel_mask & (1u << j)) != 0;
        for (uint32_t i = 0; i < PZ_OBS_NX; ++i) inst->c_used[j][i] = used ? params->c[j][i] : 0;
    }
    (void)pz_observer_reset(inst, 0);
    return PZ_OK;
}

/* 1 if every scaled state is within its bound (finite in SI); 0 for NaN too. */
static int obs_in_range(const pz_observer_t *inst, const pz_real xs[PZ_OBS_NX])
{
    for (uint32_t i = 0; i < PZ_OBS_NX; ++i) {
        if (!(pz_abs(xs[i]) <= inst->xs_lim[i])) return 0;
    }
    return 1;
}

pz_status_t pz_observer_reset(pz_observer_t *inst, const pz_real *x0)
{
    if (inst == NULL || inst->magic != PZ_INIT_MAGIC) return PZ_FAULT_UNINIT;
    uint32_t status = PZ_OK;
    for (uint32_t i = 0; i < PZ_OBS_NX; ++i) inst->xs[i] = 0;
    inst->fhat = 0;
    inst->yhat_valid = 0;
    if (inst->status & PZ_FAULT_PARAM) return inst->status; /* no valid parameters */
    if (x0 != NULL) {
        pz_real xs[PZ_OBS_NX];
        for (uint32_t i = 0; i < PZ_OBS_NX; ++i) xs[i] = x0[i] * inst->inv_x_scale[i];
        if (pz_all_finite(x0, PZ_OBS_NX) && obs_in_range(inst, xs)) {
            for (uint32_t i = 0; i < PZ_OBS_NX; ++i) inst->xs[i] = xs[i];
        } else {
            status = PZ_FAULT_INPUT;
        }
    }
    if (inst->p.use_mrc) {
        (void)pz_mrc_reset(&inst->mrc);
        /* As the emulator: the memory as if Q had been ramped from 0 to x0[2]. */
        if (pz_mrc_update(&inst->mrc, inst->xs[2] * inst->p.x_scale[2], &inst->fhat) != PZ_OK) {
            status |= PZ_FAULT_INPUT;
        }
    }
    obs_form_yhat(inst);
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

/* The careful correction, channel by channel, when the fast path's one test failed (or
 * yhat is stale): names the fault and keeps the prior on an overflow. */
static uint32_t obs_correct_slow(pz_observer_t *inst, const pz_observer_meas_t *meas,
                                 pz_observer_output_t *out)
{
    const pz_observer_params_t *p = &inst->p;
    if (!obs_in_range(inst, inst->xs)) {
        inst->status |= PZ_FAULT_STATE; /* a stored estimate out of range: until reset */
        return obs_fault_output(out, inst->status);
    }
    if (!inst->yhat_valid) obs_form_yhat(inst);
    uint32_t status = PZ_OK;
    pz_real nu[PZ_OBS_NY];
    for (uint32_t j = 0; j < PZ_OBS_NY; ++j) {
        nu[j] = 0;
        if (!(p->channel_mask & (1u << j))) continue;
        const pz_real ys = meas->y[j] * inst->inv_y_scale[j];
        if (!pz_isfinite(ys)) {
            status |= PZ_FAULT_INPUT; /* skip this channel's correction this step */
            continue;
        }
        nu[j] = ys - inst->yhat[j];
    }
    pz_real xn[PZ_OBS_NX], xo[PZ_OBS_NX], inn[PZ_OBS_NY];
    for (uint32_t i = 0; i < PZ_OBS_NX; ++i) {
        pz_real dx = 0;
        for (uint32_t j = 0; j < PZ_OBS_NY; ++j) dx += p->l[i][j] * nu[j];
        xn[i] = inst->xs[i] + dx;
        xo[i] = xn[i] * p->x_scale[i];
    }
    for (uint32_t j = 0; j < PZ_OBS_NY; ++j) inn[j] = nu[j] * p->y_scale[j];
    if (!pz_all_finite(nu, PZ_OBS_NY) || !obs_in_range(inst, xn) ||
        !pz_all_finite(xo, PZ_OBS_NX) || !pz_all_finite(inn, PZ_OBS_NY)) {
        status |= PZ_FAULT_NUMERIC; /* finite inputs overflowed: keep the prior */
        for (uint32_t i = 0; i < PZ_OBS_NX; ++i) {
            xn[i] = inst->xs[i];
            xo[i] = xn[i] * p->x_scale[i];
        }
        for (uint32_t j = 0; j < PZ_OBS_NY; ++j) inn[j] = 0;
    }
    for (uint32_t i = 0; i < PZ_OBS_NX; ++i) {
        inst->xs[i] = xn[i];
        out->x[i] = xo[i];
    }
    for (uint32_t j = 0; j < PZ_OBS_NY; ++j) out->innov[j] = inn[j];
    return status;
}

pz_status_t pz_observer_correct(pz_observer_t *inst, const pz_observer_meas_t *meas,
                                pz_observer_output_t *out)
{
    if (inst == NULL || meas == NULL || out == NULL || inst->magic != PZ_INIT_MAGIC) {
        if (out != NULL) (void)obs_fault_output(out, PZ_FAULT_UNINIT);
        return PZ_FAULT_UNINIT;
    }
    if (inst->status & PZ_FAULT_MASK) return obs_fault_output(out, inst->status);
    const pz_observer_params_t *p = &inst->p;
    uint32_t status = PZ_OK;
    pz_real nu[PZ_OBS_NY], xn[PZ_OBS_NX];
    /* Fast path: nu = ys - C x- with C x- formed by predict; unused channels 0. */
    const uint32_t mask = p->channel_mask;
    for (uint32_t j = 0; j < PZ_OBS_NY; ++j) {
        nu[j] = (mask & (1u << j)) ? meas->y[j] * inst->inv_y_scale[j] - inst->yhat[j] : 0;
    }
    pz_real chk = 0;
    for (uint32_t i = 0; i < PZ_OBS_NX; ++i) {
        xn[i] = inst->xs[i] + (p->l[i][0] * nu[0] + p->l[i][1] * nu[1] + p->l[i][2] * nu[2]);
        out->x[i] = xn[i] * p->x_scale[i];
        chk += out->x[i];
    }
    for (uint32_t j = 0; j < PZ_OBS_NY; ++j) {
        out->innov[j] = nu[j] * p->y_scale[j];
        chk += out->innov[j];
    }
    /* One test: any NaN / inf above (a missing channel, an overflow, a corrupted xs)
     * makes chk non-finite. Also a stale yhat goes the careful way. */
    if (pz_isfinite(chk) && inst->yhat_valid) {
        for (uint32_t i = 0; i < PZ_OBS_NX; ++i) inst->xs[i] = xn[i];
    } else {
        status = obs_correct_slow(inst, meas, out);
        if (inst->status & PZ_FAULT_MASK) return status;
    }
    inst->yhat_valid = 0; /* yhat is C x-, not C x+ */
    if (p->use_mrc) {
        /* The observer's MRC is valid (checked at init) and x[2] is finite here: evaluate
         * directly, commit when f and D = Q / area are finite (then so is every slider). */
        pz_real next[PZ_MRC_MAX_ELEMENTS];
        const pz_real q = out->x[2];
        const pz_real f = pz_mrc_evaluate(&inst->mrc, q, next);
        if (pz_isfinite(f) && pz_isfinite(q * inst->mrc.inv_area)) {
            pz_mrc_commit(&inst->mrc, next);
            inst->fhat = f;
        } else {
            status |= PZ_FAULT_NUMERIC; /* the estimate overflowed: keep the last one */
        }
    }
    out->fhat = inst->fhat;
    out->status = status;
    return status;
}

pz_status_t pz_observer_predict(pz_observer_t *inst, pz_real u)
{
    if (inst == NULL || inst->magic != PZ_INIT_MAGIC) return PZ_FAULT_UNINIT;
    if (inst->status & PZ_FAULT_MASK) return inst->status;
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
        const pz_real *a = p->ad_delta[i];
        const pz_real *x = inst->xs;
        xn[i] = x[i] + (p->bd[i] * v + a[0] * x[0] + a[1] * x[1] + a[2] * x[2] + a[3] * x[3]);
    }
    /* One test: the estimate in SI units summed is finite (NaN, inf and an SI overflow all
     * make it non-finite); only then the careful per-state check. */
    const pz_real si = xn[0] * p->x_scale[0] + xn[1] * p->x_scale[1] + xn[2] * p->x_scale[2] +
                       xn[3] * p->x_scale[3];
    if (!pz_isfinite(si) && !obs_in_range(inst, xn)) {
        /* not committed; a stored estimate already out of range is a state fault */
        if (!obs_in_range(inst, inst->xs)) inst->status |= PZ_FAULT_STATE;
        return status | PZ_FAULT_NUMERIC | (inst->status & PZ_FAULT_MASK);
    }
    for (uint32_t i = 0; i < PZ_OBS_NX; ++i) inst->xs[i] = xn[i];
    obs_form_yhat(inst);
    return status;
}

void pz_observer_get_state(const pz_observer_t *inst, pz_real x[PZ_OBS_NX])
{
    if (x == NULL) return;
    const int ok = inst != NULL && inst->magic == PZ_INIT_MAGIC && !(inst->status & PZ_FAULT_MASK);
    for (uint32_t i = 0; i < PZ_OBS_NX; ++i) {
        x[i] = ok ? inst->xs[i] * inst->p.x_scale[i] : PZ_OBS_NAN;
    }
}
