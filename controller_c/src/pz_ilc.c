/* Iterative learning control over one period, see pz/pz_ilc.h and docs/learning.md. */
#include "pz/pz_ilc.h"

#include "pz_numeric.h"

static int pz_ilc_ready(const pz_ilc_t *inst)
{
    return inst->magic == PZ_INIT_MAGIC && inst->status == PZ_OK;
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
    if (!pz_isfinite(p->gain) || !(p->gain > (pz_real)0) || !(p->gain <= (pz_real)2))
        return PZ_FAULT_PARAM;
    if (!pz_isfinite(p->limit) || !(p->limit > (pz_real)0)) return PZ_FAULT_PARAM;
    if (!pz_isfinite(p->grow) || !(p->grow == (pz_real)0 || p->grow >= (pz_real)1))
        return PZ_FAULT_PARAM;
    if (p->n < 2u || p->lead >= p->n || p->half > PZ_ILC_HALF_MAX || 2u * p->half + 1u > p->n)
        return PZ_FAULT_PARAM;
    return PZ_OK;
}

static void pz_ilc_clear(pz_ilc_t *inst)
{
    const uint32_t n = inst->p.n;
    for (uint32_t b = 0; b < 2u; ++b) {
        for (uint32_t i = 0; i < n; ++i) {
            inst->c[b][i] = (pz_real)0;
            inst->e[b][i] = (pz_real)0;
        }
    }
    inst->cur = 0u;
    inst->k = 0u;
    inst->has_e = 0u;
    inst->learning = 0u;
    inst->updates = 0u;
    inst->periods_done = 0u;
    inst->frozen = 0u;
    inst->peak = (pz_real)0;
    inst->last_peak = (pz_real)0;
    inst->best = (pz_real)0;
}

pz_status_t pz_ilc_init(pz_ilc_t *inst, const pz_ilc_params_t *p, pz_real *storage,
                        uint32_t cap)
{
    if (inst == NULL) return PZ_FAULT_UNINIT;
    inst->magic = PZ_INIT_MAGIC;
    pz_status_t st = pz_ilc_check_params(p);
    if (st == PZ_OK && (storage == NULL || cap < p->n)) st = PZ_FAULT_PARAM;
    if (st != PZ_OK) {
        inst->status = st;
        inst->c[0] = inst->c[1] = inst->e[0] = inst->e[1] = NULL;
        return st;
    }
    inst->p = *p;
    const uint32_t m = p->half;
    const pz_real w = (pz_real)(m + 1u) * (pz_real)(m + 1u);
    for (uint32_t i = 0; i <= PZ_ILC_HALF_MAX; ++i)
        inst->q[i] = i <= m ? (pz_real)(m + 1u - i) / w : (pz_real)0;
    inst->c[0] = storage;
    inst->c[1] = storage + cap;
    inst->e[0] = storage + 2u * cap;
    inst->e[1] = storage + 3u * cap;
    inst->status = PZ_OK;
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
    /* c[1 - cur] is the last whole period's table: the next period replays it */
    inst->k = 0u;
    inst->has_e = 0u;
    inst->learning = 0u;
    inst->peak = (pz_real)0;
    return PZ_OK;
}

pz_status_t pz_ilc_freeze(pz_ilc_t *inst, uint32_t reasons)
{
    const pz_status_t st = pz_ilc_guard(inst);
    if (st != PZ_OK) return st;
    if (reasons != 0u) {
        inst->frozen |= reasons;
        inst->learning = 0u; /* the rest of this period replays */
    } else {
        inst->frozen = 0u;
        inst->updates = 0u;
        inst->best = (pz_real)0;
    }
    return PZ_OK;
}

pz_status_t pz_ilc_load(pz_ilc_t *inst, const pz_real *table, uint32_t n)
{
    const pz_status_t st = pz_ilc_guard(inst);
    if (st != PZ_OK) return st;
    if (table == NULL || n != inst->p.n) return PZ_FAULT_INPUT;
    for (uint32_t i = 0; i < n; ++i) {
        if (!pz_isfinite(table[i]) || pz_abs(table[i]) > inst->p.limit) return PZ_FAULT_INPUT;
    }
    pz_real *old = inst->c[1u - inst->cur];
    for (uint32_t i = 0; i < n; ++i) old[i] = table[i];
    inst->k = 0u;
    inst->has_e = 0u;
    inst->learning = 0u;
    inst->peak = (pz_real)0;
    return PZ_OK;
}

/* c of sample i of this period: the update of the last period's table and error, or the
 * last period's value replayed. 2 m + 1 taps, indices wrapped without a division. */
static pz_real pz_ilc_value(const pz_ilc_t *inst, uint32_t i)
{
    const pz_real *old = inst->c[1u - inst->cur];
    if (!inst->learning) return old[i];
    const pz_real *eo = inst->e[1u - inst->cur];
    const uint32_t n = inst->p.n, m = inst->p.half;
    const pz_real g = inst->p.gain;
    uint32_t j = i + n - m; /* (i - m) mod n */
    if (j >= n) j -= n;
    uint32_t je = j + inst->p.lead; /* (i - m + lead) mod n */
    if (je >= n) je -= n;
    pz_real acc = (pz_real)0;
    for (uint32_t t = 0; t <= 2u * m; ++t) {
        const uint32_t a = t < m ? m - t : t - m; /* |t - m| */
        acc += inst->q[a] * (old[j] + g * eo[je]);
        if (++j == n) j = 0u;
        if (++je == n) je = 0u;
    }
    return pz_clip(acc, inst->p.limit);
}

pz_status_t pz_ilc_step(pz_ilc_t *inst, pz_real e, uint32_t hold, pz_real *c)
{
    if (c == NULL) return PZ_FAULT_UNINIT;
    *c = (pz_real)0;
    const pz_status_t st = pz_ilc_guard(inst);
    if (st != PZ_OK) return st;
    const uint32_t k = inst->k;
    const pz_real v = pz_ilc_value(inst, k);
    inst->c[inst->cur][k] = v;
    pz_status_t res = PZ_OK;
    pz_real ek = e;
    if (!pz_isfinite(e)) {
        res = PZ_FAULT_INPUT;
        ek = (pz_real)0;
    } else {
        const pz_real a = pz_abs(e);
        if (a > inst->peak) inst->peak = a;
        if (hold) ek = (pz_real)0;
    }
    inst->e[inst->cur][k] = ek;
    *c = v;
    if (k + 1u < inst->p.n) {
        inst->k = k + 1u;
        return res;
    }
    /* end of the period: the freeze rules, then the tables swap */
    const pz_real peak = inst->peak;
    if (inst->learning) {
        inst->updates += 1u;
        if (inst->p.periods != 0u && inst->updates >= inst->p.periods)
            inst->frozen |= PZ_ILC_FROZEN_DONE;
    }
    if (inst->p.grow > (pz_real)0 && inst->best > (pz_real)0 && inst->learning &&
        peak > inst->p.grow * inst->best)
        inst->frozen |= PZ_ILC_FROZEN_GROWTH;
    if (inst->best == (pz_real)0 || peak < inst->best) inst->best = peak;
    inst->last_peak = peak;
    inst->periods_done += 1u;
    inst->peak = (pz_real)0;
    inst->k = 0u;
    inst->cur = 1u - inst->cur;
    inst->has_e = 1u;
    inst->learning = inst->frozen == 0u;
    return res;
}

pz_status_t pz_ilc_table(const pz_ilc_t *inst, pz_real *out, uint32_t n)
{
    if (inst == NULL || !pz_ilc_ready(inst)) return pz_ilc_guard(inst);
    if (out == NULL || n < inst->p.n) return PZ_FAULT_INPUT;
    for (uint32_t i = 0; i < inst->p.n; ++i)
        out[i] = i < inst->k ? inst->c[inst->cur][i] : pz_ilc_value(inst, i);
    return PZ_OK;
}
