/* Internal numeric helpers: no libm, no errno, usable freestanding. */
#ifndef PZ_NUMERIC_H
#define PZ_NUMERIC_H

#include "pz/pz_types.h"

#ifdef PZ_REAL_DOUBLE
#define PZ_SQRT(v) __builtin_sqrt(v)
#define PZ_INF __builtin_inf()
#define PZ_REAL_MAX __DBL_MAX__
#else
#define PZ_SQRT(v) __builtin_sqrtf(v)
#define PZ_INF __builtin_inff()
#define PZ_REAL_MAX __FLT_MAX__
#endif

static inline int pz_isfinite(pz_real v) { return __builtin_isfinite(v); }
static inline int pz_isposinf(pz_real v) { return __builtin_isinf(v) && v > (pz_real)0; }
static inline pz_real pz_abs(pz_real v) { return v < (pz_real)0 ? -v : v; }

/* 1 if all n values are finite. */
static inline int pz_all_finite(const pz_real *v, uint32_t n)
{
    for (uint32_t i = 0; i < n; ++i) {
        if (!pz_isfinite(v[i])) return 0;
    }
    return 1;
}

/* Clip to [-lim, lim]; a NaN argument maps to 0 (the comparisons are false for NaN). */
static inline pz_real pz_clip(pz_real v, pz_real lim)
{
    if (v > lim) return lim;
    if (v < -lim) return -lim;
    if (v >= -lim && v <= lim) return v;
    return (pz_real)0;
}

/* Kahan-Babuska (Neumaier) compensated accumulation: *hi + *lo += v. */
static inline void pz_kahan_add(pz_real *hi, pz_real *lo, pz_real v)
{
    pz_real t = *hi + v;
    if (pz_abs(*hi) >= pz_abs(v)) {
        *lo += (*hi - t) + v;
    } else {
        *lo += (v - t) + *hi;
    }
    *hi = t;
}

#endif /* PZ_NUMERIC_H */
