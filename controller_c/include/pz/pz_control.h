/**
 * @file pz_control.h
 * @brief What every piezoctl controller shares: the input and the output of one control
 *        period, and the conventions of the C API.
 *
 * Conventions (every pz_* module):
 *  - Instance pattern (as CMSIS-DSP): caller-owned parameter and instance structs;
 *    `pz_X_init(&inst, &params)` validates and copies, `pz_X_reset(&inst)` clears the
 *    memory, `pz_X_step(&inst, &in, &out)` runs one period in bounded time.
 *  - Control functions (init, reset, step, correct, predict, update) return a status word
 *    of PZ_* bits (pz/pz_types.h); pz_status_str() names it. A fault bit means the output
 *    is the safe one (0 V, or NaN states from the observer, which a controller turns
 *    into 0 V).
 *  - NULL: a NULL instance gives PZ_FAULT_UNINIT from every function (nothing written);
 *    NULL parameters to init give PZ_FAULT_PARAM (latched in the instance); a NULL input
 *    or output to a step gives PZ_FAULT_UNINIT (the output, when not NULL, gets the safe
 *    output).
 *  - An instance that never went through init (static or zeroed memory) is refused:
 *    step and reset return PZ_FAULT_UNINIT. Init stamps PZ_INIT_MAGIC into the instance,
 *    also when it fails (then PZ_FAULT_PARAM is latched until a valid init).
 *  - Codec functions (pz/pz_frame.h, pz/pz_protocol.h) returning int: >= 0 is success
 *    (PZ_ERR_OK, PZ_FRAME_NONE, PZ_FRAME_READY), < 0 is -PZ_ERR_<reason>. Functions
 *    returning a size: 0 is failure.
 */
#ifndef PZ_CONTROL_H
#define PZ_CONTROL_H

#include "pz/pz_types.h"

#ifdef __cplusplus
extern "C" {
#endif

/** Stamped into an instance by its init: "PZin". A zeroed instance never has it. */
#define PZ_INIT_MAGIC 0x6E695A50u

/** Input of one control period, the same for every controller. */
typedef struct {
    pz_real x[4];          /**< [q, dq/dt, Q, dQ/dt] in SI units */
    pz_real r;             /**< tip reference [m] */
} pz_ctrl_input_t;

/** Output of one control period, the same for every controller. */
typedef struct {
    pz_real u;             /**< command [V], always finite, |u| <= u_limit */
    pz_real u_unsat;       /**< law before clipping (0 on a fault) */
    pz_real s;             /**< sliding variable (0 for controllers without one) */
    pz_real z;             /**< integral of the tracking error [m s] (0 without one) */
    pz_real fhat;          /**< hysteresis estimate [V] */
    uint32_t status;       /**< PZ_* bits */
} pz_ctrl_output_t;

#ifdef __cplusplus
}
#endif
#endif /* PZ_CONTROL_H */
