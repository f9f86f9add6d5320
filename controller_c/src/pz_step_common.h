/* Internal: what every controller step shares (all use the ICSMC output struct). */
#ifndef PZ_STEP_COMMON_H
#define PZ_STEP_COMMON_H

#include "pz/pz_icsmc.h"
#include "pz_numeric.h"

/* The safe output: 0 V, the given status, and the (unchanged) integral for diagnostics. */
static inline uint32_t pz_step_safe_output(pz_icsmc_output_t *out, uint32_t status, pz_real z)
{
    out->u = 0;
    out->u_unsat = 0;
    out->s = 0;
    out->z = z;
    out->fhat = 0;
    out->status = status;
    return status;
}

/* The normal output: u clipped to +-u_max (PZ_STATUS_SATURATED when it was), diagnostics. */
static inline uint32_t pz_step_output(pz_icsmc_output_t *out, pz_real u, pz_real u_max,
                                      pz_real s, pz_real z, pz_real fhat, uint32_t status)
{
    out->u_unsat = u;
    out->u = pz_clip(u, u_max);
    if (out->u != u) status |= PZ_STATUS_SATURATED;
    out->s = s;
    out->z = z;
    out->fhat = fhat;
    out->status = status;
    return status;
}

/* Entry checks of the controllers with an integral (ICSMC, IVSC, LQR), after the null
 * checks: a latched fault, a corrupted integral (latched as PZ_FAULT_STATE) or a non-finite
 * input stop the step with 0 V. Returns 1 and the status in *ret when the step must not
 * run; the integral and every other memory stay untouched. */
static inline int pz_step_blocked(uint32_t *latched, pz_real z_hi, pz_real z_lo,
                                  const pz_icsmc_input_t *in, pz_icsmc_output_t *out,
                                  uint32_t *ret)
{
    if (*latched & PZ_FAULT_MASK) {
        *ret = pz_step_safe_output(out, *latched, 0);
    } else if (!pz_isfinite(z_hi) || !pz_isfinite(z_lo)) {
        *latched |= PZ_FAULT_STATE; /* until reset */
        *ret = pz_step_safe_output(out, *latched, 0);
    } else if (!pz_all_finite(in->x, 4) || !pz_isfinite(in->r)) {
        *ret = pz_step_safe_output(out, PZ_FAULT_INPUT, z_hi + z_lo);
    } else {
        return 0;
    }
    return 1;
}

#endif /* PZ_STEP_COMMON_H */
