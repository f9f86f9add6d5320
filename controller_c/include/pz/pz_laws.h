/**
 * @file pz_laws.h
 * @brief The one table of control laws: every law kind is declared once, in PZ_LAWS, and
 *        the engines (host_py/csrc/pz_batch.c, host_py/csrc/pz_rtloop.c, the firmware's
 *        servo) step, reset and initialise a law only through the dispatchers below, which
 *        expand that list. No heap; every dispatcher is a switch on the kind id.
 *
 * One entry: X(name, NAME, id, feed, fhat)
 *   name  the law's C prefix and its `[controller] kind`: the instance pz_<name>_t, the
 *         parameters pz_<name>_params_t, and pz_<name>_init / _reset / _step /
 *         _check_params with the contract of PZ_CTRL_API (pz/pz_control.h)
 *   NAME  the kind id's constant, PZ_LAW_<NAME>
 *   id    the kind id (unique, > 0; 0 is PZ_LAW_NONE, no law: the open loop)
 *   feed  STATE: the step takes the neutral input pz_ctrl_input_t; FF: its input is
 *         pz_<name>_input_t {x[4], r, rd[4]}, built from the feedforward row of the engine
 *         (r_f, r_f', .., r_f''''; without a row: r and derivatives 0)
 *   fhat  OWN: the law evaluates its own hysteresis estimate; SHARED: it also has
 *         pz_<name>_step_fhat(inst, in, fhat, out), the estimate of the observer's MRC
 *
 * Adding a law: its header (pz/pz_<name>.h) and source (src/pz_<name>.c) with the
 * PZ_CTRL_API contract, its #include and one X line here; host_py/cdef/ declares its
 * structs for cffi; the host's registry is piezoctl.laws (see /work/notes/laws-ready.md).
 */
#ifndef PZ_LAWS_H
#define PZ_LAWS_H

#include <stddef.h>

#include "pz/pz_control.h"
#include "pz/pz_csmc.h"
#include "pz/pz_icsmc.h"
#include "pz/pz_ivsc.h"
#include "pz/pz_lqr.h"
#include "pz/pz_pid.h"

/* X(name, NAME, id, feed, fhat) */
#define PZ_LAWS(X)                                                                          \
    X(icsmc, ICSMC, 1, STATE, SHARED)                                                       \
    X(csmc, CSMC, 2, STATE, OWN)                                                            \
    X(ivsc, IVSC, 3, STATE, OWN)                                                            \
    X(lqr, LQR, 4, STATE, OWN)                                                              \
    X(icsmc_ff, ICSMC_FF, 5, FF, SHARED)                                                    \
    X(pid, PID, 6, STATE, OWN)

#define PZ_LAW_NONE 0 /**< no law: the open loop (0 V, or the engine's drive) */

/** PZ_LAW_<NAME> = id (a duplicate id is a compile error: two equal case labels). */
#define PZ_LAW_ENUM_(name, NAME, id, feed, fhat) PZ_LAW_##NAME = id,
enum { PZ_LAWS(PZ_LAW_ENUM_) PZ_LAW_ENUM_END_ };
#undef PZ_LAW_ENUM_

/** An instance of any law (caller-owned, e.g. a static of the firmware: no heap). */
typedef union {
#define PZ_LAW_MEMBER_(name, NAME, id, feed, fhat) pz_##name##_t name;
    PZ_LAWS(PZ_LAW_MEMBER_)
#undef PZ_LAW_MEMBER_
} pz_law_inst_t;

/** The parameters of any law. */
typedef union {
#define PZ_LAW_PMEMBER_(name, NAME, id, feed, fhat) pz_##name##_params_t name;
    PZ_LAWS(PZ_LAW_PMEMBER_)
#undef PZ_LAW_PMEMBER_
} pz_law_params_t;

/* ---- the feeds: the law's input from the neutral input and the feedforward row ---------- */

/* FF: x from in; r and rd from the row ff = {r_f, r_f', .., r_f''''}, or in->r and 0. */
static inline void pz_law_feed_ff(const pz_ctrl_input_t *in, const pz_real *ff, pz_real x[4],
                                  pz_real *r, pz_real rd[4])
{
    for (int i = 0; i < 4; ++i) x[i] = in->x[i];
    *r = ff != NULL ? ff[0] : in->r;
    for (int i = 0; i < 4; ++i) rd[i] = ff != NULL ? ff[1 + i] : (pz_real)0;
}

#define PZ_LAW_FEED_STATE(name, in, ff, lin)                                                \
    const pz_ctrl_input_t *lin = (in);                                                      \
    (void)(ff)
#define PZ_LAW_FEED_FF(name, in, ff, lin)                                                   \
    pz_##name##_input_t lin##_v;                                                            \
    pz_law_feed_ff((in), (ff), lin##_v.x, &lin##_v.r, lin##_v.rd);                          \
    const pz_##name##_input_t *lin = &lin##_v

#define PZ_LAW_FHAT_SHARED(name, inst, lin, f, out)                                         \
    pz_##name##_step_fhat((pz_##name##_t *)(inst), lin, f, out)
#define PZ_LAW_FHAT_OWN(name, inst, lin, f, out)                                            \
    ((void)(f), pz_##name##_step((pz_##name##_t *)(inst), lin, out))

/* No law (PZ_LAW_NONE or an unknown id): every output 0, status PZ_OK. */
static inline pz_status_t pz_law_none(pz_ctrl_output_t *out)
{
    if (out != NULL) {
        out->u = 0;
        out->u_unsat = 0;
        out->s = 0;
        out->z = 0;
        out->fhat = 0;
        out->status = PZ_OK;
    }
    return PZ_OK;
}

/* ---- the dispatchers ----------------------------------------------------------------- */

/**
 * @brief One control period of the law `kind` (pz_<name>_step).
 * @param kind a PZ_LAW_* id; PZ_LAW_NONE or an unknown id: pz_law_none (0 V, PZ_OK)
 * @param inst its initialised instance
 * @param in   state and reference
 * @param ff   FF laws: the feedforward row {r_f, r_f', .., r_f''''} of this period, or NULL;
 *             ignored by STATE laws
 * @param out  the output
 * @return the law's status word
 */
static inline pz_status_t pz_law_step(uint32_t kind, void *inst, const pz_ctrl_input_t *in,
                                      const pz_real *ff, pz_ctrl_output_t *out)
{
    switch (kind) {
#define PZ_LAW_STEP_(name, NAME, id, feed, fhat)                                            \
    case id: {                                                                              \
        PZ_LAW_FEED_##feed(name, in, ff, lin);                                              \
        return pz_##name##_step((pz_##name##_t *)inst, lin, out);                           \
    }
        PZ_LAWS(PZ_LAW_STEP_)
#undef PZ_LAW_STEP_
    default:
        return pz_law_none(out);
    }
}

/**
 * @brief pz_law_step with the observer's hysteresis estimate fhat (SHARED laws:
 *        pz_<name>_step_fhat; OWN laws ignore it and evaluate their own).
 */
static inline pz_status_t pz_law_step_fhat(uint32_t kind, void *inst,
                                           const pz_ctrl_input_t *in, const pz_real *ff,
                                           pz_real fhat, pz_ctrl_output_t *out)
{
    switch (kind) {
#define PZ_LAW_STEPF_(name, NAME, id, feed, fhat_kind)                                      \
    case id: {                                                                              \
        PZ_LAW_FEED_##feed(name, in, ff, lin);                                              \
        return PZ_LAW_FHAT_##fhat_kind(name, inst, lin, fhat, out);                         \
    }
        PZ_LAWS(PZ_LAW_STEPF_)
#undef PZ_LAW_STEPF_
    default:
        return pz_law_none(out);
    }
}

/** @brief pz_<name>_init; PZ_FAULT_PARAM for an unknown kind. */
static inline pz_status_t pz_law_init(uint32_t kind, void *inst, const void *params)
{
    switch (kind) {
#define PZ_LAW_INIT_(name, NAME, id, feed, fhat)                                            \
    case id:                                                                                \
        return pz_##name##_init((pz_##name##_t *)inst, (const pz_##name##_params_t *)params);
        PZ_LAWS(PZ_LAW_INIT_)
#undef PZ_LAW_INIT_
    default:
        return PZ_FAULT_PARAM;
    }
}

/** @brief pz_<name>_reset; PZ_OK for PZ_LAW_NONE, PZ_FAULT_UNINIT for an unknown kind. */
static inline pz_status_t pz_law_reset(uint32_t kind, void *inst)
{
    switch (kind) {
#define PZ_LAW_RESET_(name, NAME, id, feed, fhat)                                           \
    case id:                                                                                \
        return pz_##name##_reset((pz_##name##_t *)inst);
        PZ_LAWS(PZ_LAW_RESET_)
#undef PZ_LAW_RESET_
    case PZ_LAW_NONE:
        return PZ_OK;
    default:
        return PZ_FAULT_UNINIT;
    }
}

/** @brief pz_<name>_check_params; PZ_FAULT_PARAM for an unknown kind. */
static inline pz_status_t pz_law_check(uint32_t kind, const void *params)
{
    switch (kind) {
#define PZ_LAW_CHECK_(name, NAME, id, feed, fhat)                                           \
    case id:                                                                                \
        return pz_##name##_check_params((const pz_##name##_params_t *)params);
        PZ_LAWS(PZ_LAW_CHECK_)
#undef PZ_LAW_CHECK_
    default:
        return PZ_FAULT_PARAM;
    }
}

/** @return 1 for a kind id of the table, else 0 (PZ_LAW_NONE included). */
static inline int pz_law_known(uint32_t kind)
{
    switch (kind) {
#define PZ_LAW_KNOWN_(name, NAME, id, feed, fhat) case id:
        PZ_LAWS(PZ_LAW_KNOWN_)
#undef PZ_LAW_KNOWN_
        return 1;
    default:
        return 0;
    }
}

/** @return 1 for an FF law (fed the feedforward row), else 0. */
#define PZ_LAW_IS_FF_STATE 0
#define PZ_LAW_IS_FF_FF 1
static inline int pz_law_takes_ff(uint32_t kind)
{
    switch (kind) {
#define PZ_LAW_TAKES_FF_(name, NAME, id, feed, fhat)                                        \
    case id:                                                                                \
        return PZ_LAW_IS_FF_##feed;
        PZ_LAWS(PZ_LAW_TAKES_FF_)
#undef PZ_LAW_TAKES_FF_
    default:
        return 0;
    }
}

/** @return the law's name ("icsmc", ...), "none" for PZ_LAW_NONE, NULL for an unknown id. */
static inline const char *pz_law_name(uint32_t kind)
{
    switch (kind) {
#define PZ_LAW_NAME_(name, NAME, id, feed, fhat)                                            \
    case id:                                                                                \
        return #name;
        PZ_LAWS(PZ_LAW_NAME_)
#undef PZ_LAW_NAME_
    case PZ_LAW_NONE:
        return "none";
    default:
        return NULL;
    }
}

/** @return the kind id of the law named `name` (NUL-terminated), or PZ_LAW_NONE. */
static inline int pz_law_streq_(const char *a, const char *b)
{
    uint32_t i = 0u;
    while (a[i] != '\0' && a[i] == b[i]) ++i;
    return a[i] == b[i];
}

static inline uint32_t pz_law_kind(const char *name)
{
    if (name == NULL) return PZ_LAW_NONE;
#define PZ_LAW_BYNAME_(lname, NAME, id, feed, fhat)                                         \
    if (pz_law_streq_(#lname, name)) return id;
    PZ_LAWS(PZ_LAW_BYNAME_)
#undef PZ_LAW_BYNAME_
    return PZ_LAW_NONE;
}

/** @return sizeof the law's instance (0 for an unknown kind or PZ_LAW_NONE). */
static inline size_t pz_law_inst_size(uint32_t kind)
{
    switch (kind) {
#define PZ_LAW_SIZE_(name, NAME, id, feed, fhat)                                            \
    case id:                                                                                \
        return sizeof(pz_##name##_t);
        PZ_LAWS(PZ_LAW_SIZE_)
#undef PZ_LAW_SIZE_
    default:
        return 0u;
    }
}

#endif /* PZ_LAWS_H */
