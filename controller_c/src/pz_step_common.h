/* Internal: what every controller step shares (one input and one output shape,
 * pz/pz_control.h), and the step skeleton of the laws with an integral. */
#ifndef PZ_STEP_COMMON_H
#define PZ_STEP_COMMON_H

#include "pz/pz_control.h"
#include "pz/pz_mrc.h"
#include "pz_numeric.h"

/* The safe output: 0 V, the given status, and the (unchanged) integral for diagnostics. */
static inline uint32_t pz_step_safe_output(pz_ctrl_output_t *out, uint32_t status, pz_real z)
{
    out->u = 0;
    out->u_unsat = 0;
    out->s = 0;
    out->z = z;
    out->fhat = 0;
    out->status = status;
    return status;
}

/* A step refused before it started: NULL argument or an instance init never ran on. */
static inline uint32_t pz_step_uninit(pz_ctrl_output_t *out)
{
    if (out != NULL) (void)pz_step_safe_output(out, PZ_FAULT_UNINIT, 0);
    return PZ_FAULT_UNINIT;
}

/* The normal output: u clipped to +-u_max (PZ_STATUS_SATURATED when it was), diagnostics. */
static inline uint32_t pz_step_output(pz_ctrl_output_t *out, pz_real u, pz_real u_max,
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

static inline int pz_input_finite(const pz_ctrl_input_t *in)
{
    return pz_all_finite(in->x, 4) && pz_isfinite(in->r);
}

/* ---- what every law's check, init and reset share ------------------------------------ */

/* The checks every law ends with: the output limit, the 0/1 flags (a law without
 * anti-windup passes 0), the estimator's parameters when the law adds fhat. */
static inline uint32_t pz_ctrl_check_common(pz_real u_limit, uint32_t use_fhat,
                                            uint32_t antiwindup, const pz_mrc_params_t *mrc)
{
    if (!(u_limit > 0) || u_limit > (pz_real)PZ_U_ABS_MAX) return PZ_FAULT_PARAM;
    if (use_fhat > 1 || antiwindup > 1) return PZ_FAULT_PARAM;
    if (use_fhat && pz_mrc_check_params(mrc) != PZ_OK) return PZ_FAULT_PARAM;
    return PZ_OK;
}

/* Init's verdict: stamps the magic (also on failure, pz/pz_control.h) and latches the
 * check's result; the caller copies the parameters only when this returns PZ_OK. */
static inline uint32_t pz_ctrl_init_verdict(uint32_t *magic, uint32_t *latched,
                                            uint32_t check)
{
    *magic = PZ_INIT_MAGIC;
    *latched = check; /* a fault here is latched: every step outputs 0 V */
    return check;
}

/* The law's own estimator, initialised when it adds fhat, else marked unused. Returns
 * min(u_limit, PZ_U_ABS_MAX), the clip of the output. */
static inline pz_real pz_ctrl_init_common(pz_mrc_t *mrc, uint32_t use_fhat,
                                          const pz_mrc_params_t *mrc_params, pz_real u_limit)
{
    if (use_fhat) {
        (void)pz_mrc_init(mrc, mrc_params);
    } else {
        mrc->p.n_elements = 0;
        mrc->magic = 0;
    }
    return u_limit < (pz_real)PZ_U_ABS_MAX ? u_limit : (pz_real)PZ_U_ABS_MAX;
}

/* Reset's common tail: the estimator's memory (when used) and a latched state fault
 * cleared; returns the latched status that remains (e.g. PZ_FAULT_PARAM). */
static inline uint32_t pz_ctrl_reset_common(pz_mrc_t *mrc_or_null, uint32_t *latched)
{
    if (mrc_or_null != NULL) (void)pz_mrc_reset(mrc_or_null);
    *latched &= ~(uint32_t)PZ_FAULT_STATE;
    return *latched;
}

/* The guard every step starts with. latched: the instance's latched status, NULL when
 * there is no initialised instance (NULL, or init never ran). PZ_OK when the step may run,
 * else the refusal's status with the safe output written (out may be NULL): PZ_FAULT_UNINIT
 * for a NULL argument or no instance, or the latched fault. in is only tested for NULL (the
 * neutral input, or a law's own input such as pz_icsmc_ff_input_t). */
static inline uint32_t pz_step_guard(const uint32_t *latched, const void *in,
                                     pz_ctrl_output_t *out)
{
    if (latched == NULL || in == NULL || out == NULL) return pz_step_uninit(out);
    if (*latched & PZ_FAULT_MASK) return pz_step_safe_output(out, *latched, 0);
    return PZ_OK;
}

/* The instance's latched status for pz_step_guard: NULL unless init ran on it. */
#define PZ_STEP_LATCHED(inst) \
    ((inst) != NULL && (inst)->magic == PZ_INIT_MAGIC ? &(inst)->status : NULL)

/* ---- the integral controllers' step ----------------------------------------------------
 *
 *   guard  (in the .c): NULL / never initialised -> PZ_FAULT_UNINIT; latched fault -> 0 V
 *   pz_istep_begin:  candidate integral z_k = z_k-1 + Ts (r - phi_l x1) (forward
 *                    rectangle, compensated sum) and fhat (the MRC evaluated once, not
 *                    committed; or the caller's estimate)
 *   the law (in the .c): u and s at the candidate z and at the old z
 *   pz_istep_finish: anti-windup (keep the old z when integrating deepens saturation),
 *                    then ONE finiteness test, then commit or the safe output.
 *
 * One test is enough: every input (x, r, fhat) and the stored integral enter u or the
 * candidate integral through + - * only, and an inf or NaN operand of + - * gives an inf or
 * NaN result (0 * inf is NaN). So "u + z_hi + z_lo is finite" implies every input was
 * finite; the converse can fail only by the sum overflowing, which the slow path sorts out
 * (it then finds everything finite and commits). The slow path also names the fault with
 * the old precedence: corrupted integral (latched STATE) > non-finite input > NUMERIC. */
typedef struct {
    pz_real z_hi, z_lo;     /* candidate compensated integral */
    pz_real z, z_old;
    pz_real fhat;
    pz_mrc_t *mrc;          /* the estimator to commit (evaluated here), or NULL */
    pz_real d_b[PZ_MRC_MAX_ELEMENTS]; /* its sliders to commit */
} pz_istep_t;

/* mrc: the law's own estimator (NULL when the law has no fhat); fhat_ext: the caller's
 * estimate instead (NULL: evaluate mrc). */
static inline void pz_istep_begin(pz_istep_t *st, pz_real z_hi, pz_real z_lo, pz_real Ts,
                                  pz_real phi_l, pz_mrc_t *mrc, const pz_real *fhat_ext,
                                  const pz_ctrl_input_t *in)
{
    st->z_old = z_hi + z_lo;
    pz_kahan_add(&z_hi, &z_lo, Ts * (in->r - phi_l * in->x[0]));
    st->z_hi = z_hi;
    st->z_lo = z_lo;
    st->z = z_hi + z_lo;
    st->mrc = 0;
    if (mrc == NULL) {
        st->fhat = 0;
    } else if (fhat_ext != NULL) {
        st->fhat = *fhat_ext;
    } else {
        st->mrc = mrc;
        st->fhat = pz_mrc_evaluate(mrc, in->x[2], st->d_b);
    }
}

/* pz_istep_begin on an integral law's instance (the PZ_CTRL_ISTATE members, pz_control.h):
 * its own estimator when use_fhat, the caller's estimate fhat_ext (or NULL) instead. */
#define PZ_ISTEP_BEGIN(st, inst, fhat_ext, in)                                              \
    pz_istep_begin(st, (inst)->z_hi, (inst)->z_lo, (inst)->p.Ts, (inst)->p.phi_l,           \
                   (inst)->p.use_fhat ? &(inst)->mrc : 0, fhat_ext, in)

/* The fault found on the slow path (nothing committed). */
static inline uint32_t pz_istep_fault(uint32_t *latched, pz_real z_hi, pz_real z_lo,
                                      const pz_ctrl_input_t *in, const pz_istep_t *st,
                                      pz_ctrl_output_t *out)
{
    if (!pz_isfinite(z_hi) || !pz_isfinite(z_lo)) {
        *latched |= PZ_FAULT_STATE; /* until reset */
        return pz_step_safe_output(out, *latched, 0);
    }
    if (!pz_input_finite(in) || !pz_isfinite(st->fhat)) {
        return pz_step_safe_output(out, PZ_FAULT_INPUT, st->z_old);
    }
    return pz_step_safe_output(out, PZ_FAULT_NUMERIC, st->z_old);
}

/* u, s at the candidate integral; u_old, s_old at the old one. Commits z (and the MRC
 * sliders when st->mrc != NULL) only for a finite result. */
static inline uint32_t pz_istep_finish(pz_istep_t *st, uint32_t *latched, pz_real *z_hi,
                                       pz_real *z_lo, uint32_t antiwindup,
                                       pz_real u_max, const pz_ctrl_input_t *in, pz_real u,
                                       pz_real s, pz_real u_old, pz_real s_old,
                                       pz_ctrl_output_t *out)
{
    uint32_t status = PZ_OK;
    pz_real hi = st->z_hi, lo = st->z_lo, z = st->z;
    const pz_real au = pz_abs(u);
    /* Conditional integration: keep the old z if integrating deepens saturation (only for
     * a finite u; a NaN u_old compares false). */
    if (antiwindup && au > u_max && au < PZ_INF && pz_abs(u_old) <= au) {
        hi = *z_hi;
        lo = *z_lo;
        z = st->z_old;
        u = u_old;
        s = s_old;
        status |= PZ_STATUS_INT_HELD;
    }
    if (!pz_isfinite(u + hi + lo)) {
        if (!pz_isfinite(u) || !pz_isfinite(hi) || !pz_isfinite(lo)) {
            return pz_istep_fault(latched, *z_hi, *z_lo, in, st, out);
        }
        /* only the test's sum overflowed: everything is finite */
    }
    *z_hi = hi;
    *z_lo = lo;
    if (st->mrc != NULL) pz_mrc_commit(st->mrc, st->d_b);
    return pz_step_output(out, u, u_max, s, z, st->fhat, status);
}

/* pz_istep_finish on an integral law's instance. */
#define PZ_ISTEP_FINISH(st, inst, in, u, s, u_old, s_old, out)                              \
    pz_istep_finish(st, &(inst)->status, &(inst)->z_hi, &(inst)->z_lo, (inst)->p.antiwindup, \
                    (inst)->u_max, in, u, s, u_old, s_old, out)

/* An integral law's reset: integral and estimator memory (when use_fhat) to zero, a
 * latched state fault cleared; returns the latched status that remains. */
static inline uint32_t pz_istep_reset(uint32_t *latched, pz_real *z_hi, pz_real *z_lo,
                                      uint32_t use_fhat, pz_mrc_t *mrc)
{
    *z_hi = 0;
    *z_lo = 0;
    return pz_ctrl_reset_common(use_fhat ? mrc : NULL, latched);
}

/* The reset of an integral law's instance: PZ_FAULT_UNINIT unless init ran on it. */
#define PZ_ISTEP_RESET(inst)                                                                \
    ((inst) == NULL || (inst)->magic != PZ_INIT_MAGIC                                      \
         ? (uint32_t)PZ_FAULT_UNINIT                                                        \
         : pz_istep_reset(&(inst)->status, &(inst)->z_hi, &(inst)->z_lo, (inst)->p.use_fhat, \
                          &(inst)->mrc))

#endif /* PZ_STEP_COMMON_H */
