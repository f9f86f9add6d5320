/**
 * @file pz_filter.c
 * @brief Biquad chain in transposed direct form II (see pz/pz_filter.h).
 */
#include "pz/pz_filter.h"

#include "pz_numeric.h"

pz_status_t pz_filter_check_params(const pz_filter_params_t *p)
{
    if (p == NULL) return PZ_FAULT_PARAM;
    if (p->n_sections > PZ_FILTER_MAX_SECTIONS) return PZ_FAULT_PARAM;
    for (uint32_t i = 0; i < p->n_sections; ++i) {
        const pz_biquad_t *s = &p->s[i];
        if (!pz_isfinite(s->b0) || !pz_isfinite(s->b1) || !pz_isfinite(s->b2) ||
            !pz_isfinite(s->a1) || !pz_isfinite(s->a2)) {
            return PZ_FAULT_PARAM;
        }
        /* stability triangle of 1 + a1 z^-1 + a2 z^-2 */
        if (!(pz_abs(s->a2) < (pz_real)1) || !(pz_abs(s->a1) < (pz_real)1 + s->a2)) {
            return PZ_FAULT_PARAM;
        }
    }
    return PZ_OK;
}

pz_status_t pz_filter_reset(pz_filter_t *f)
{
    if (f == NULL || !f->ready) return PZ_FAULT_UNINIT;
    for (uint32_t i = 0; i < PZ_FILTER_MAX_SECTIONS; ++i) {
        f->z1[i] = (pz_real)0;
        f->z2[i] = (pz_real)0;
    }
    return PZ_OK;
}

pz_status_t pz_filter_init(pz_filter_t *f, const pz_filter_params_t *p)
{
    if (f == NULL) return PZ_FAULT_UNINIT;
    f->ready = 0u;
    if (pz_filter_check_params(p) != PZ_OK) return PZ_FAULT_PARAM;
    f->p = *p;
    f->ready = 1u;
    return pz_filter_reset(f);
}

pz_status_t pz_filter_step(pz_filter_t *f, pz_real x, pz_real *y)
{
    if (y == NULL) return PZ_FAULT_UNINIT;
    *y = (pz_real)0;
    if (f == NULL || !f->ready) return PZ_FAULT_UNINIT;
    if (!pz_isfinite(x)) return PZ_FAULT_INPUT;
    pz_real v = x;
    for (uint32_t i = 0; i < f->p.n_sections; ++i) {
        const pz_biquad_t *s = &f->p.s[i];
        const pz_real out = s->b0 * v + f->z1[i];
        f->z1[i] = s->b1 * v - s->a1 * out + f->z2[i];
        f->z2[i] = s->b2 * v - s->a2 * out;
        v = out;
    }
    if (!pz_isfinite(v)) {
        (void)pz_filter_reset(f);
        return PZ_FAULT_NUMERIC;
    }
    *y = v;
    return PZ_OK;
}
