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
 *    (pz_status_t) of PZ_* bits (pz/pz_types.h); pz_status_str() names it. A fault bit means the output
 *    is the safe one (0 V, or NaN states from the observer, which a controller turns
 *    into 0 V).
 *  - NULL: a NULL instance gives PZ_FAULT_UNINIT from every function (nothing written);
 *    NULL parameters to init give PZ_FAULT_PARAM (latched in the instance); a NULL input
 *    or output to a step gives PZ_FAULT_UNINIT (the output, when not NULL, gets the safe
 *    output).
 *  - An instance that never went through init (static or zeroed memory) is refused:
 *    step and reset return PZ_FAULT_UNINIT. Init stamps PZ_INIT_MAGIC into the instance,
 *    also when it fails (then PZ_FAULT_PARAM is latched until a valid init).
 *  - Codec functions (pz/pz_frame.h, pz/pz_protocol.h) returning int (pz_err_t): >= 0 is
 *    success (PZ_ERR_OK, PZ_FRAME_NONE, PZ_FRAME_READY), < 0 is -PZ_ERR_<reason>;
 *    pz_err_str() names it. Functions returning a size: 0 is failure.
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

/* ---- what every law's header shares ---------------------------------------------------
 * The member groups below are spelled once and expanded in the laws' structs: the names and
 * the order stay those of the flat structs (host_py/cdef, the host's packing by member
 * name, the firmware's parameter ids: controller_c/firmware/tools/gen_param_ids.py expands
 * these macros when it reads pz_icsmc.h). */

/** First members of every law's parameters. */
#define PZ_CTRL_PARAMS_HEAD                                                                 \
    pz_real Ts;            /* sample time [s], > 0 */                                       \
    pz_real phi_l;         /* tip mode-shape value, y = phi_l x1 */

/** Last members of an integral law's parameters (a law without an integral has no
 *  antiwindup). */
#define PZ_CTRL_IPARAMS_TAIL                                                                \
    pz_real u_limit;       /* output limit [V], 0 < u_limit <= PZ_U_ABS_MAX */              \
    uint32_t use_fhat;     /* 1: add the MRC estimate fhat(x3); 0: omit it */               \
    uint32_t antiwindup;   /* 1: hold z while integrating deepens saturation */             \
    pz_mrc_params_t mrc;   /* hysteresis estimator (used when use_fhat) */

/** The uncertainty bounds of the sliding-mode laws: eqs. (16)-(21), (B.9)-(B.15). */
#define PZ_CTRL_SMC_BOUNDS                                                                  \
    pz_real alpha_bar[4];                                                                   \
    pz_real alpha_sup[4];                                                                   \
    pz_real delta[4];      /* > 0 */                                                        \
    pz_real beta_bar;                                                                       \
    pz_real beta_sup;                                                                       \
    pz_real gamma_bar;                                                                      \
    pz_real gamma_sup;                                                                      \
    pz_real gamma_inf;

/** An integral law's step state (the pz_istep_* helpers of src/pz_step_common.h). */
#define PZ_CTRL_ISTATE                                                                      \
    pz_mrc_t mrc;          /* the law's own estimator (used when use_fhat) */               \
    pz_real z_hi;          /* compensated integral: z = z_hi + z_lo */                      \
    pz_real z_lo;

/** Last members of every law's instance (pz_step_guard's latch, PZ_STEP_LATCHED). */
#define PZ_CTRL_INSTANCE_TAIL                                                               \
    pz_real u_max;         /* min(u_limit, PZ_U_ABS_MAX) */                                 \
    uint32_t status;       /* latched faults (PARAM, STATE) */                              \
    uint32_t magic;        /* PZ_INIT_MAGIC once init ran */

#ifdef __cplusplus
#define PZ_EXTERN_C_BEGIN extern "C" {
#define PZ_EXTERN_C_END }
#else
#define PZ_EXTERN_C_BEGIN
#define PZ_EXTERN_C_END
#endif

/**
 * @brief Declares the API of the law pz_<law>: the input and output types (the neutral
 *        ones above) and four functions with one contract.
 *
 * - `pz_status_t pz_<law>_init(pz_<law>_t *inst, const pz_<law>_params_t *params)`: validate
 *   and copy the parameters, precompute, reset. Returns PZ_OK; PZ_FAULT_PARAM (latched:
 *   every step outputs 0 V until a valid init); PZ_FAULT_UNINIT for a NULL inst.
 * - `pz_status_t pz_<law>_reset(pz_<law>_t *inst)`: the law's memory (integral or reference
 *   limiter, hysteresis memory) back to the start; clears a latched state fault. Returns
 *   the latched status (PZ_OK, or PZ_FAULT_PARAM after a failed init), or PZ_FAULT_UNINIT
 *   (NULL or never initialised).
 * - `pz_status_t pz_<law>_step(pz_<law>_t *inst, const pz_<law>_input_t *in,
 *   pz_<law>_output_t *out)`: one control period; out->u is always finite and
 *   |u| <= u_limit. Returns out->status: PZ_OK or informative bits, or a fault (0 V out):
 *   PZ_FAULT_INPUT (non-finite input), PZ_FAULT_NUMERIC (overflow for finite inputs), a
 *   latched PZ_FAULT_PARAM / PZ_FAULT_STATE, PZ_FAULT_UNINIT (NULL or never initialised).
 * - `pz_status_t pz_<law>_check_params(const pz_<law>_params_t *params)`: check the
 *   parameters without an instance (NULL is invalid). Returns PZ_OK or PZ_FAULT_PARAM.
 * @param law the law's name (an entry of PZ_LAWS, pz/pz_laws.h)
 */
#define PZ_CTRL_API(law)                                                                    \
    typedef pz_ctrl_input_t pz_##law##_input_t;                                             \
    typedef pz_ctrl_output_t pz_##law##_output_t;                                           \
    PZ_EXTERN_C_BEGIN                                                                       \
    pz_status_t pz_##law##_init(pz_##law##_t *inst, const pz_##law##_params_t *params);     \
    pz_status_t pz_##law##_reset(pz_##law##_t *inst);                                       \
    pz_status_t pz_##law##_step(pz_##law##_t *inst, const pz_##law##_input_t *in,           \
                                pz_##law##_output_t *out);                                  \
    pz_status_t pz_##law##_check_params(const pz_##law##_params_t *params);                 \
    PZ_EXTERN_C_END

#ifdef __cplusplus
}
#endif
#endif /* PZ_CONTROL_H */
