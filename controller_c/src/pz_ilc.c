/* Iterative learning control over one period, see pz/pz_ilc.h and docs/learning.md. */
#include "pz/pz_ilc.h"

#include "pz_numeric.h"

/* The sample path's helpers, inlined (the sample ISR's budget, docs/learning.md). */
#if defined(__GNUC__)
#define PZ_ILC_HOT static inline __attribute__((always_inline))
#else
#define PZ_ILC_HOT static inline
#endif

/* pz_clip, inlined: [-lim, lim], NaN -> 0 */
PZ_ILC_HOT pz_real pz_ilc_clip(pz_real v, pz_real lim)
{
    return v > lim ? lim : (v < -lim ? -lim : (v == v ? v : (pz_real)0));
}

static pz_status_t pz_ilc_guard(const pz_ilc_t *inst)
{
    if (inst == NULL) return PZ_FAULT_UNINIT;
    if (inst->magic != PZ_INIT_MAGIC) return PZ_FAULT_UNINIT;
    return inst->status;
}

pz_status_t pz_ilc_check_params(const pz_ilc_params_t *p)
{
    if (p == NULL) return PZ_FAULT_PARAM;
    if (p->harmonics > PZ_ILC_HARM_MAX || p->n < 2u * p->harmonics + 2u) return PZ_FAULT_PARAM;
    if (!pz_isfinite(p->limit) || !(p->limit > (pz_real)0)) return PZ_FAULT_PARAM;
    if (!pz_isfinite(p->grow) || !(p->grow == (pz_real)0 || p->grow >= (pz_real)1))
        return PZ_FAULT_PARAM;
    if (p->l_im[0] != (pz_real)0) return PZ_FAULT_PARAM;
    for (uint32_t h = 0; h <= p->harmonics; ++h) {
        if (!pz_isfinite(p->l_re[h]) || !pz_isfinite(p->l_im[h])) return PZ_FAULT_PARAM;
        if (!(p->q[h] >= (pz_real)0 && p->q[h] <= (pz_real)1)) return PZ_FAULT_PARAM;
    }
    return PZ_OK;
}

static void pz_ilc_clear_error(pz_ilc_t *inst)
{
    for (uint32_t h = 0; h <= inst->p.harmonics; ++h) {
        inst->ea[0][h] = inst->ea[1][h] = (pz_real)0;
        inst->eb[0][h] = inst->eb[1][h] = (pz_real)0;
    }
    inst->cur = 0u;
    inst->pend = 0u;
    inst->pend_learn = 0u;
    inst->sw = 0u;
    inst->blend = 0u;
    inst->jump = (pz_real)0;
    inst->c_sw = (pz_real)0;
    inst->k = 0u;
    inst->peak = (pz_real)0;
}

/* The table the output runs (act) and the other one (the update's). */
static inline const pz_real *pz_ilc_ta(const pz_ilc_t *inst) { return inst->act ? inst->na : inst->a; }
static inline const pz_real *pz_ilc_tb(const pz_ilc_t *inst) { return inst->act ? inst->nb : inst->b; }

/* Harmonic h of the last period's update, C_h <- Q_h (C_h + L_h E_h), into *a, *b. */
PZ_ILC_HOT void pz_ilc_updated(const pz_ilc_t *inst, uint32_t h, pz_real *a, pz_real *b)
{
    const pz_ilc_params_t *p = &inst->p;
    const uint32_t old = 1u - inst->cur;
    const pz_real lim = p->limit;
    const pz_real *ta = pz_ilc_ta(inst), *tb = pz_ilc_tb(inst);
    if (h == 0u) {
        *a = pz_ilc_clip(p->q[0] * (ta[0] + p->l_re[0] * (inst->ea[old][0] * inst->inv_n)),
                         lim);
        *b = (pz_real)0;
        return;
    }
    const pz_real sa = inst->ea[old][h] * inst->two_n, sb = inst->eb[old][h] * inst->two_n;
    const pz_real na = p->q[h] * (ta[h] + p->l_re[h] * sa + p->l_im[h] * sb);
    const pz_real nb = p->q[h] * (tb[h] - p->l_im[h] * sa + p->l_re[h] * sb);
    *a = pz_ilc_clip(na, lim);
    *b = pz_ilc_clip(nb, lim);
}

/* Compute one pending harmonic of the last period's update into the other table (and
 * clear its sums); after the last one the new table switches in at the next sample. */
static void pz_ilc_apply_one(pz_ilc_t *inst)
{
    const uint32_t h = inst->p.harmonics + 1u - inst->pend;
    const uint32_t old = 1u - inst->cur;
    if (inst->pend_learn) {
        pz_real *a = inst->act ? inst->a : inst->na, *b = inst->act ? inst->b : inst->nb;
        pz_ilc_updated(inst, h, &a[h], &b[h]);
    }
    inst->ea[old][h] = (pz_real)0;
    inst->eb[old][h] = (pz_real)0;
    inst->pend -= 1u;
    if (inst->pend == 0u) inst->sw = inst->pend_learn;
}

/* The table back into a, b (act 0), a pending update computed and switched in, no blend:
 * O(H), outside the sample ISR's steady path (restart, load). */
static void pz_ilc_settle(pz_ilc_t *inst)
{
    while (inst->pend != 0u) pz_ilc_apply_one(inst);
    if (inst->sw) inst->act ^= 1u;
    if (inst->act) {
        for (uint32_t h = 0; h <= PZ_ILC_HARM_MAX; ++h) {
            inst->a[h] = inst->na[h];
            inst->b[h] = inst->nb[h];
        }
        inst->act = 0u;
    }
    inst->sw = 0u;
    inst->blend = 0u;
}

static void pz_ilc_clear(pz_ilc_t *inst)
{
    for (uint32_t h = 0; h <= PZ_ILC_HARM_MAX; ++h) {
        inst->a[h] = inst->na[h] = (pz_real)0;
        inst->b[h] = inst->nb[h] = (pz_real)0;
    }
    inst->act = 0u;
    pz_ilc_clear_error(inst);
    inst->updates = 0u;
    inst->periods_done = 0u;
    inst->frozen = 0u;
    inst->last_peak = (pz_real)0;
    inst->best = (pz_real)0;
}

pz_status_t pz_ilc_init(pz_ilc_t *inst, const pz_ilc_params_t *p, const pz_real *cs)
{
    if (inst == NULL) return PZ_FAULT_UNINIT;
    inst->magic = PZ_INIT_MAGIC;
    pz_status_t st = pz_ilc_check_params(p);
    if (st == PZ_OK && cs == NULL) st = PZ_FAULT_PARAM;
    if (st != PZ_OK) {
        inst->status = st;
        inst->cs = NULL;
        return st;
    }
    inst->p = *p;
    for (uint32_t h = p->harmonics + 1u; h <= PZ_ILC_HARM_MAX; ++h) {
        inst->p.l_re[h] = inst->p.l_im[h] = inst->p.q[h] = (pz_real)0;
    }
    inst->cs = cs;
    inst->inv_n = (pz_real)1 / (pz_real)p->n;
    inst->two_n = (pz_real)2 / (pz_real)p->n;
    inst->blend_n = p->n / 8u ? p->n / 8u : 1u;
    inst->inv_blend = (pz_real)1 / (pz_real)inst->blend_n;
    inst->status = PZ_OK;
    for (uint32_t h = 0; h <= PZ_ILC_HARM_MAX; ++h) {
        inst->ea[0][h] = inst->eb[0][h] = inst->ea[1][h] = inst->eb[1][h] = (pz_real)0;
    }
    pz_ilc_clear(inst);
    return PZ_OK;
}

pz_status_t pz_ilc_reset(pz_ilc_t *inst)
{
    const pz_status_t st = pz_ilc_guard(inst);
    if (st != PZ_OK) return st;
    pz_ilc_clear(inst);
    return PZ_OK;
}

pz_status_t pz_ilc_restart(pz_ilc_t *inst)
{
    const pz_status_t st = pz_ilc_guard(inst);
    if (st != PZ_OK) return st;
    pz_ilc_settle(inst);
    pz_ilc_clear_error(inst);
    return PZ_OK;
}

pz_status_t pz_ilc_freeze(pz_ilc_t *inst, uint32_t reasons)
{
    const pz_status_t st = pz_ilc_guard(inst);
    if (st != PZ_OK) return st;
    if (reasons != 0u) {
        inst->frozen |= reasons;
    } else {
        inst->frozen = 0u;
        inst->updates = 0u;
        inst->best = (pz_real)0;
    }
    return PZ_OK;
}

/* c(k) from the harmonics a, b, clipped. */
static pz_real pz_ilc_eval(const pz_ilc_t *inst, const pz_real *ca, const pz_real *cb,
                           uint32_t k)
{
    const uint32_t n = inst->p.n, nh = inst->p.harmonics;
    const pz_real *cs = inst->cs;
    pz_real acc = ca[0];
    uint32_t idx = 0u; /* h k mod n */
    for (uint32_t h = 1u; h <= nh; ++h) {
        idx += k;
        if (idx >= n) idx -= n;
        acc += ca[h] * cs[idx] + cb[h] * cs[n + idx];
    }
    return pz_clip(acc, inst->p.limit);
}

pz_status_t pz_ilc_load(pz_ilc_t *inst, const pz_real *table, uint32_t n)
{
    const pz_status_t st = pz_ilc_guard(inst);
    if (st != PZ_OK) return st;
    if (table == NULL || n != inst->p.n) return PZ_FAULT_INPUT;
    for (uint32_t i = 0; i < n; ++i) {
        if (!pz_isfinite(table[i]) || pz_abs(table[i]) > inst->p.limit) return PZ_FAULT_INPUT;
    }
    inst->pend = 0u;
    inst->sw = 0u;
    inst->act = 0u;
    const pz_real *cs = inst->cs;
    const pz_real two_n = (pz_real)2 / (pz_real)n;
    for (uint32_t h = 0; h <= inst->p.harmonics; ++h) {
        pz_real sa = (pz_real)0, sb = (pz_real)0;
        uint32_t idx = 0u;
        for (uint32_t k = 0; k < n; ++k) {
            sa += table[k] * cs[idx];
            sb += table[k] * cs[n + idx];
            idx += h;
            if (idx >= n) idx -= n;
        }
        inst->a[h] = h == 0u ? sa / (pz_real)n : sa * two_n;
        inst->b[h] = h == 0u ? (pz_real)0 : sb * two_n;
    }
    pz_ilc_clear_error(inst);
    return PZ_OK;
}

/* The end of a period: the freeze rules, then the update is scheduled (applied one
 * harmonic per sample at the start of the next period). O(1). */
static void pz_ilc_period_end(pz_ilc_t *inst)
{
    const pz_ilc_params_t *p = &inst->p;
    const pz_real peak = inst->peak;
    /* the growth rule: the period that ran the last learned table, against the best;
     * a grown error is not learned from */
    if (p->grow > (pz_real)0 && inst->best > (pz_real)0 && inst->updates > 0u &&
        peak > p->grow * inst->best)
        inst->frozen |= PZ_ILC_FROZEN_GROWTH;
    const uint32_t learn = inst->frozen == 0u;
    if (learn) {
        inst->updates += 1u;
        if (p->periods != 0u && inst->updates >= p->periods) inst->frozen |= PZ_ILC_FROZEN_DONE;
    }
    if (inst->best == (pz_real)0 || peak < inst->best) inst->best = peak;
    inst->last_peak = peak;
    inst->periods_done += 1u;
    inst->cur = 1u - inst->cur; /* this period's sums become the last period's */
    inst->pend = p->harmonics + 1u;
    inst->pend_learn = learn;
    inst->sw = 0u;
    inst->k = 0u;
    inst->peak = (pz_real)0;
}

pz_status_t pz_ilc_step(pz_ilc_t *inst, pz_real e, uint32_t hold, pz_real *c)
{
    if (c == NULL) return PZ_FAULT_UNINIT;
    *c = (pz_real)0;
    if (inst == NULL || inst->magic != PZ_INIT_MAGIC) return PZ_FAULT_UNINIT;
    if (inst->status != PZ_OK) return inst->status;
    pz_status_t res = PZ_OK;
    pz_real ek = e;
    const pz_real m = pz_abs(e);
    if (!(m <= PZ_REAL_MAX)) { /* NaN, inf */
        res = PZ_FAULT_INPUT;
        ek = (pz_real)0;
    } else {
        if (m > inst->peak) inst->peak = m;
        if (hold) ek = (pz_real)0;
    }
    uint32_t switched = 0u;
    if (inst->pend != 0u) {
        pz_ilc_apply_one(inst);
    } else if (inst->sw) { /* sample H + 1: the new table, whole */
        inst->act ^= 1u;
        inst->sw = 0u;
        switched = 1u;
    }
    /* the output and the error's Fourier sums in one pass over the harmonics */
    const uint32_t n = inst->p.n, nh = inst->p.harmonics, k = inst->k;
    const pz_real *co = inst->cs, *si = inst->cs + n;
    const pz_real *ta = pz_ilc_ta(inst), *tb = pz_ilc_tb(inst);
    pz_real *ea = inst->ea[inst->cur], *eb = inst->eb[inst->cur];
    pz_real acc = ta[0];
    ea[0] += ek;
    uint32_t idx = 0u;
    for (uint32_t h = 1u; h <= nh; ++h) {
        idx += k;
        if (idx >= n) idx -= n;
        const pz_real cv = co[idx], sv = si[idx];
        acc += ta[h] * cv + tb[h] * sv;
        ea[h] += ek * cv;
        eb[h] += ek * sv;
    }
    if (k == nh + 1u) { /* the switch's step against the old table here, a period ago */
        if (switched) {
            inst->jump = acc - inst->c_sw;
            inst->blend = inst->blend_n;
        }
        inst->c_sw = acc;
    }
    if (inst->blend != 0u) { /* bumpless: the step blended out over m samples */
        acc -= inst->jump * ((pz_real)inst->blend * inst->inv_blend);
        inst->blend -= 1u;
    }
    *c = pz_ilc_clip(acc, inst->p.limit);
    if (k + 1u < n) {
        inst->k = k + 1u;
    } else {
        pz_ilc_period_end(inst);
    }
    return res;
}

/* The harmonics the next whole period applies (a pending update included). */
static void pz_ilc_next(const pz_ilc_t *inst, pz_real *ca, pz_real *cb)
{
    const uint32_t first = inst->p.harmonics + 1u - inst->pend; /* first pending harmonic */
    const int upd = inst->pend_learn && (inst->pend != 0u || inst->sw);
    /* the table the next period runs: the update's (computed, then pending) or the active */
    const int other = upd ? !inst->act : (int)inst->act;
    const pz_real *ta = other ? inst->na : inst->a, *tb = other ? inst->nb : inst->b;
    for (uint32_t h = 0; h <= inst->p.harmonics; ++h) {
        ca[h] = ta[h];
        cb[h] = tb[h];
        if (upd && h >= first && inst->pend != 0u) pz_ilc_updated(inst, h, &ca[h], &cb[h]);
    }
}

pz_real pz_ilc_value(const pz_ilc_t *inst, uint32_t k)
{
    if (pz_ilc_guard(inst) != PZ_OK || k >= inst->p.n) return (pz_real)0;
    /* as pz_ilc_table's value k (pz_ilc_next, pz_ilc_eval), the same operations in the
     * same order, without the 2 (H + 1) reals of coefficients on the stack: the firmware
     * reads the table back one value at a time from its main loop (1 KB stack) */
    const uint32_t n = inst->p.n, nh = inst->p.harmonics;
    const uint32_t first = nh + 1u - inst->pend;
    const int upd = inst->pend_learn && (inst->pend != 0u || inst->sw);
    const int other = upd ? !inst->act : (int)inst->act;
    const pz_real *ta = other ? inst->na : inst->a, *tb = other ? inst->nb : inst->b;
    const pz_real *cs = inst->cs;
    pz_real acc = (pz_real)0;
    uint32_t idx = 0u;
    for (uint32_t h = 0; h <= nh; ++h) {
        pz_real a = ta[h], b = tb[h];
        if (upd && h >= first && inst->pend != 0u) pz_ilc_updated(inst, h, &a, &b);
        if (h == 0u) {
            acc = a;
            continue;
        }
        idx += k;
        if (idx >= n) idx -= n;
        acc += a * cs[idx] + b * cs[n + idx];
    }
    return pz_clip(acc, inst->p.limit);
}

pz_status_t pz_ilc_table(const pz_ilc_t *inst, pz_real *out, uint32_t n)
{
    const pz_status_t st = pz_ilc_guard(inst);
    if (st != PZ_OK) return st;
    if (out == NULL || n < inst->p.n) return PZ_FAULT_INPUT;
    pz_real ca[PZ_ILC_HARM_MAX + 1u], cb[PZ_ILC_HARM_MAX + 1u];
    pz_ilc_next(inst, ca, cb);
    for (uint32_t k = 0; k < inst->p.n; ++k) out[k] = pz_ilc_eval(inst, ca, cb, k);
    return PZ_OK;
}
