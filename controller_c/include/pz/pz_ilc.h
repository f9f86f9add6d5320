/**
 * @file pz_ilc.h
 * @brief Iterative learning control (ILC) over one period of a periodic reference
 *        (issue 21): the learning feedforward, docs/learning.md.
 *
 * A correction table c has one value per sample of the period (n samples). It is added
 * to the reference the control law sees (serial ILC: r_law = r + c), so the plant the
 * learning sees is the closed loop T from r_law to the tip, with T(1) = 1 thanks to the
 * law's integral action; the voltage stays the law's own, inside its u_limit clip and the
 * servo's VOLTAGE_LIMIT clamp, whatever the table holds. After period j the table of
 * period j + 1 is, circularly over the period (indices mod n):
 *
 *   c_{j+1}(k) = clip( sum_{i=-m..m} q_|i| [ c_j(k+i) + gain e_j(k+i+lead) ], limit )
 *
 * e_j(k) = r(k) - y(k) the tip error measured at sample k of period j, gain the learning
 * gain (dimensionless), lead the phase lead in samples, q the zero-phase Q-filter: a
 * triangle of half-width m, q_i = (m + 1 - i) / (m + 1)^2 (two moving averages of m + 1
 * samples, one forward, one backward: real, non-negative, Q(1) = 1).
 *
 * Bounded time per sample: the update is spread over the period. Sample k of period j + 1
 * computes c_{j+1}(k) from the stored c_j and e_j (2 m + 1 taps), so the per-sample cost
 * is fixed by m <= PZ_ILC_HALF_MAX and nothing waits for the end of a period. No heap:
 * the caller owns the four tables (c_j, c_{j+1}, e_j, e_{j+1}), PZ_ILC_STORAGE(n) reals.
 *
 * Freeze rules (pz_ilc_t.frozen, the PZ_ILC_FROZEN_* reasons): a frozen table is replayed
 * unchanged (c_{j+1} = c_j). Learning freezes after `periods` updates (0: never), when a
 * period's peak |e| exceeds `grow` times the best period so far (0: never), and when the
 * caller freezes it (pz_ilc_freeze: a fault, a wave change). pz_ilc_restart re-phases the
 * table to sample 0 (a reference jump or re-trigger), pz_ilc_reset clears it.
 * A sample with hold != 0 (the output saturated, the sample missed) or a non-finite e
 * contributes e = 0: nothing is learned from it.
 */
#ifndef PZ_ILC_H
#define PZ_ILC_H

#include "pz/pz_control.h"
#include "pz/pz_types.h"

/** Largest Q-filter half-width m (2 m + 1 taps): the bound on the per-sample time. */
#define PZ_ILC_HALF_MAX 32u
/** Reals of caller storage for a period of n samples (four tables). */
#define PZ_ILC_STORAGE(n) (4u * (uint32_t)(n))

/* Reasons in pz_ilc_t.frozen (bits). */
#define PZ_ILC_FROZEN_DONE 0x1u   /**< `periods` updates done */
#define PZ_ILC_FROZEN_GROWTH 0x2u /**< the error grew beyond `grow` x the best period */
#define PZ_ILC_FROZEN_CALLER 0x4u /**< pz_ilc_freeze (fault, wave change, config) */

typedef struct {
    pz_real gain;     /**< learning gain, 0 < gain <= 2 */
    pz_real limit;    /**< |c| <= limit [m], > 0 */
    pz_real grow;     /**< freeze when a period's peak |e| > grow x best; 0 never, else >= 1 */
    uint32_t n;       /**< samples per period, 2 <= n <= the storage's capacity */
    uint32_t lead;    /**< phase lead [samples], < n */
    uint32_t half;    /**< Q-filter half-width m, <= PZ_ILC_HALF_MAX, 2 m + 1 <= n */
    uint32_t periods; /**< updates before freezing; 0: learn forever */
} pz_ilc_params_t;

typedef struct {
    pz_ilc_params_t p;
    pz_real q[PZ_ILC_HALF_MAX + 1u]; /**< q_0..q_m */
    pz_real *c[2];     /**< the two correction tables (caller storage) */
    pz_real *e[2];     /**< the two error records (caller storage) */
    uint32_t cur;      /**< index of this period's tables (c[cur] being written) */
    uint32_t k;        /**< sample of the period, 0..n-1 */
    uint32_t has_e;    /**< 1 when e[1 - cur] holds a whole period's error */
    uint32_t learning; /**< 1: this period's table is learned, 0: replayed */
    uint32_t updates;  /**< periods whose table was learned (not replayed) */
    uint32_t periods_done; /**< whole periods run since reset / restart */
    uint32_t frozen;   /**< PZ_ILC_FROZEN_* bits; 0 while learning */
    pz_real peak;      /**< peak |e| of this period so far */
    pz_real last_peak; /**< peak |e| of the last whole period */
    pz_real best;      /**< smallest period peak since reset (0: none yet) */
    uint32_t status;   /**< PZ_FAULT_PARAM / PZ_FAULT_UNINIT latched at init */
    uint32_t magic;
} pz_ilc_t;

PZ_EXTERN_C_BEGIN

/**
 * @brief Validate ILC parameters.
 * @param p parameters
 * @return PZ_OK, or PZ_FAULT_PARAM (NULL, non-finite, out of the documented ranges)
 */
pz_status_t pz_ilc_check_params(const pz_ilc_params_t *p);

/**
 * @brief Initialise: tables zero, learning armed, sample 0.
 * @param inst    instance (caller-owned)
 * @param p       parameters; copied
 * @param storage PZ_ILC_STORAGE(cap) reals, caller-owned, outliving the instance
 * @param cap     the storage's period capacity, >= p->n
 * @return PZ_OK; PZ_FAULT_PARAM (latched) for invalid parameters, NULL storage or
 *         cap < n; PZ_FAULT_UNINIT for a NULL instance
 */
pz_status_t pz_ilc_init(pz_ilc_t *inst, const pz_ilc_params_t *p, pz_real *storage,
                        uint32_t cap);

/**
 * @brief Table to zero, sample 0, freezes cleared, learning armed again (pz_ilc_init's
 *        state with the same parameters). O(n): not for the sample ISR's hot path.
 * @param inst initialised instance
 * @return PZ_OK, or the latched init fault / PZ_FAULT_UNINIT
 */
pz_status_t pz_ilc_reset(pz_ilc_t *inst);

/**
 * @brief Re-phase to sample 0 keeping the last whole period's table (a reference jump,
 *        a re-trigger): the next period replays it, then learning resumes. O(1).
 * @param inst initialised instance
 * @return as pz_ilc_reset
 */
pz_status_t pz_ilc_restart(pz_ilc_t *inst);

/**
 * @brief Freeze (reasons != 0: or-ed into frozen) or unfreeze (0: every reason cleared,
 *        the growth reference restarts) the learning. O(1).
 * @param inst    initialised instance
 * @param reasons PZ_ILC_FROZEN_* bits, or 0
 * @return as pz_ilc_reset
 */
pz_status_t pz_ilc_freeze(pz_ilc_t *inst, uint32_t reasons);

/**
 * @brief Load a table (a saved run's) as the one period 0 replays; sample 0. O(n).
 * @param inst  initialised instance
 * @param table n values [m], each finite and |c| <= limit
 * @param n     must equal the parameters' n
 * @return PZ_OK; PZ_FAULT_INPUT (nothing loaded) for a wrong n, NULL or a bad value
 */
pz_status_t pz_ilc_load(pz_ilc_t *inst, const pz_real *table, uint32_t n);

/**
 * @brief One sample: the correction for this sample, and the error measured in it.
 *
 * Returns c(k) of this period (computed now from the last period's table and error, or
 * replayed when frozen / in the first period), records e(k), advances k; at the end of
 * a period the freeze rules run and the tables swap. Bounded: 2 m + 1 taps.
 * @param inst initialised instance
 * @param e    the tip error r - y of this sample [m]; non-finite: learned as 0
 * @param hold != 0: learn nothing from this sample (e taken as 0)
 * @param c    the correction to add to this sample's reference [m]; 0 on a fault
 * @return PZ_OK; PZ_FAULT_INPUT when e was non-finite; the init fault / PZ_FAULT_UNINIT
 */
pz_status_t pz_ilc_step(pz_ilc_t *inst, pz_real e, uint32_t hold, pz_real *c);

/**
 * @brief Read back the learned table: the correction the next whole period applies
 *        (at a period boundary) or this period's (mid-period: the values already applied
 *        and those still to come). O(n (2 m + 1)): main loop, not the ISR.
 * @param inst initialised instance
 * @param out  n values [m]
 * @param n    the capacity of out, >= the parameters' n
 * @return PZ_OK; PZ_FAULT_INPUT for NULL out or n too small
 */
pz_status_t pz_ilc_table(const pz_ilc_t *inst, pz_real *out, uint32_t n);

PZ_EXTERN_C_END

#endif /* PZ_ILC_H */
