/* Internal: what every controller step shares (all use the ICSMC output struct). */
#ifndef PZ_STEP_COMMON_H
#define PZ_STEP_COMMON_H

#include "pz/pz_icsmc.h"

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

#endif /* PZ_STEP_COMMON_H */
