/**
 * @file pz_ilc.h
 * @brief Iterative learning control (ILC) over one period of a periodic reference
 *        (issue 21): the learning feedforward, docs/learning.md.
 *
 * Serial ILC: a correction c(k), one value per sample k = 0..n-1 of the period, is added
 * to the reference the control law sees (r_law = r + c). The loop the learning sees is the
 * closed loop P from r_law to the tip; the voltage stays the law's own, inside its u_limit
 * clip and the servo's VOLTAGE_LIMIT clamp, whatever the table holds.
 *
 * The table is held by its harmonics h = 0..H of the period (w_h = 2 pi h / n):
 *   c(k) = clip( a_0 + sum_{h=1..H} (a_h cos(w_h k) + b_h sin(w_h k)), limit )
 * and the update after period j, per harmonic, in complex form C_h = a_h - j b_h and
 * E_h the error's harmonic (e(k) = r(k) - y(k) = sum Re(E_h e^{j w_h k}) + rest):
 *   C_h <- Q_h (C_h + L_h E_h)
 * L_h the learning filter (the host computes it: gain x e^{j w_h lead} x, with the model,
 * 1 / P^(w_h): learning gain, phase lead, model inverse), Q_h in [0, 1] the robustness
 * filter (real: zero phase over the period; harmonics above H are not learned, Q = 0).
 * Monotone convergence: |Q_h (1 - L_h P(w_h))| < 1 for every h (docs/learning.md).
 *
 * Bounded time: each sample costs H + 1 harmonics (the output and the error's Fourier
 * sums, 4 multiply-adds each). The period's update is spread over the next period: its
 * sample h (h = 0..H) computes harmonic h of the new table into the second table (the
 * tables and the sums are double-buffered), while the output runs the old table whole;
 * at sample H + 1 the new table switches in at once. The switch is bumpless: the step
 * J = c_new(H + 1) - c_old(H + 1) (c_old(H + 1) kept from the last period's sample H + 1)
 * is blended out linearly over m = n / 8 samples, c(k) = c_new(k) - J (m - i) / m at the
 * i-th sample after the switch, so the correction is continuous across an update (no
 * step beyond the table's own slope plus J / m). No sample costs more than one
 * harmonic's update plus O(1).
 * No heap, no libm: the caller owns the cos / sin table of the period (PZ_ILC_TABLE(n)
 * reals: cos(2 pi k / n), then sin(2 pi k / n), k = 0..n-1, e.g. from the host).
 *
 * Freeze rules (pz_ilc_t.frozen, PZ_ILC_FROZEN_* reasons): a frozen table is replayed
 * unchanged. Learning freezes after `periods` updates (0: never), when a period's peak
 * |e| exceeds `grow` x the best period so far (0: never), and when the caller freezes it
 * (pz_ilc_freeze: a fault, a wave change). pz_ilc_restart re-phases to sample 0 and drops
 * the partial period's error (a reference jump), pz_ilc_reset clears the table.
 * A sample with hold != 0 (the output saturated) or a non-finite e teaches e = 0.
 */
#ifndef PZ_ILC_H
#define PZ_ILC_H

#include "pz/pz_control.h"
#include "pz/pz_types.h"

/** Largest number of learned harmonics H (the bound on the per-sample time). */
#define PZ_ILC_HARM_MAX 64u
/** Reals of the caller's cos / sin table for a period of n samples. */
#define PZ_ILC_TABLE(n) (2u * (uint32_t)(n))

/* Reasons in pz_ilc_t.frozen (bits). */
#define PZ_ILC_FROZEN_DONE 0x1u   /**< `periods` updates done */
#define PZ_ILC_FROZEN_GROWTH 0x2u /**< the error grew beyond `grow` x the best period */
#define PZ_ILC_FROZEN_CALLER 0x4u /**< pz_ilc_freeze (fault, wave change, config) */

typedef struct {
    pz_real l_re[PZ_ILC_HARM_MAX + 1u]; /**< learning filter L_h, real part, h = 0..H */
    pz_real l_im[PZ_ILC_HARM_MAX + 1u]; /**< imaginary part (l_im[0] must be 0) */
    pz_real q[PZ_ILC_HARM_MAX + 1u];    /**< Q_h in [0, 1] */
    pz_real limit;    /**< |c(k)| <= limit [m], > 0 */
    pz_real grow;     /**< freeze when a period's peak |e| > grow x best; 0 never, else >= 1 */
    uint32_t n;       /**< samples per period, >= 2 H + 2 */
    uint32_t harmonics; /**< H, 0..PZ_ILC_HARM_MAX */
    uint32_t periods; /**< updates before freezing; 0: learn forever */
} pz_ilc_params_t;

typedef struct {
    pz_ilc_params_t p;
    const pz_real *cs; /**< caller's table: cos at cs[k], sin at cs[n + k] */
    pz_real inv_n, two_n; /**< 1 / n, 2 / n */
    pz_real a[PZ_ILC_HARM_MAX + 1u]; /**< the table's cosine coefficients a_0..a_H [m] (while
                                      *   act is 1 na holds them; init, reset, restart and
                                      *   load leave act 0) */
    pz_real b[PZ_ILC_HARM_MAX + 1u]; /**< sine coefficients (b_0 = 0) [m] */
    pz_real ea[2][PZ_ILC_HARM_MAX + 1u]; /**< error sums, cosine: [cur] this period's,
                                          *   [1 - cur] the last period's (being used) */
    pz_real eb[2][PZ_ILC_HARM_MAX + 1u]; /**< sine */
    pz_real na[PZ_ILC_HARM_MAX + 1u]; /**< the second table (double buffer): a, b and na, nb
                                       *   take turns as the table the output runs (act) */
    pz_real nb[PZ_ILC_HARM_MAX + 1u];
    uint32_t act;      /**< 0: the output runs a, b; 1: na, nb (the other one gets the update) */
    uint32_t cur;      /**< which sums this period accumulates */
    uint32_t pend;     /**< harmonics of the last period's update still to compute */
    uint32_t pend_learn; /**< 1: they update the table; 0: their sums are only cleared */
    uint32_t sw;       /**< 1: the computed update switches in at the next sample (H + 1) */
    uint32_t blend;    /**< samples of the switch's blend still to run (m .. 1; 0: none) */
    uint32_t blend_n;  /**< m, the blend's length: n / 8 (at least 1) */
    pz_real inv_blend; /**< 1 / m */
    pz_real jump;      /**< the switch's step at sample H + 1: new table - old, blended out */
    pz_real c_sw;      /**< the table's value (unclipped) at sample H + 1 of this period */
    uint32_t k;        /**< sample of the period, 0..n-1 */
    uint32_t updates;  /**< periods whose error updated the table */
    uint32_t periods_done; /**< whole periods run since reset / restart */
    uint32_t frozen;   /**< PZ_ILC_FROZEN_* bits; 0 while learning */
    pz_real peak;      /**< peak |e| of this period so far */
    pz_real last_peak; /**< peak |e| of the last whole period */
    pz_real best;      /**< smallest period peak since reset / unfreeze (0: none yet) */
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
 * @brief Initialise: table zero, learning armed, sample 0.
 * @param inst initialised on return (caller-owned)
 * @param p    parameters; copied
 * @param cs   PZ_ILC_TABLE(p->n) reals: cos(2 pi k / n) for k = 0..n-1, then
 *             sin(2 pi k / n); caller-owned, read (never written), outliving the instance
 * @return PZ_OK; PZ_FAULT_PARAM (latched) for invalid parameters or a NULL table;
 *         PZ_FAULT_UNINIT for a NULL instance
 */
pz_status_t pz_ilc_init(pz_ilc_t *inst, const pz_ilc_params_t *p, const pz_real *cs);

/**
 * @brief Table to zero, sample 0, freezes cleared, learning armed again. O(H).
 * @param inst initialised instance
 * @return PZ_OK, or the latched init fault / PZ_FAULT_UNINIT
 */
pz_status_t pz_ilc_reset(pz_ilc_t *inst);

/**
 * @brief Re-phase to sample 0, keep the table (a pending update is applied first), drop
 *        this partial period's error (a reference jump, a re-trigger): the next whole
 *        period learns as usual. O(H).
 * @param inst initialised instance
 * @return as pz_ilc_reset
 */
pz_status_t pz_ilc_restart(pz_ilc_t *inst);

/**
 * @brief Freeze (reasons != 0: or-ed into frozen) or unfreeze (0: every reason cleared,
 *        the update count and the growth reference restart) the learning. O(1).
 * @param inst    initialised instance
 * @param reasons PZ_ILC_FROZEN_* bits, or 0
 * @return as pz_ilc_reset
 */
pz_status_t pz_ilc_freeze(pz_ilc_t *inst, uint32_t reasons);

/**
 * @brief Load a table (a saved run's): its harmonics 0..H become the correction;
 *        re-phases to sample 0 like pz_ilc_restart. O(n H): not for the sample ISR.
 * @param inst  initialised instance
 * @param table n values [m], each finite and |c| <= limit
 * @param n     must equal the parameters' n
 * @return PZ_OK; PZ_FAULT_INPUT (nothing loaded) for a wrong n, NULL or a bad value
 */
pz_status_t pz_ilc_load(pz_ilc_t *inst, const pz_real *table, uint32_t n);

/**
 * @brief One sample: the correction for this sample, and the error measured in it.
 *
 * Computes one harmonic of the last period's update while one is pending (the new table
 * switches in at sample H + 1, blended: see above), returns c(k),
 * adds e(k) into the period's error harmonics, advances k; after the period's last sample
 * the freeze rules run and the update (unless frozen) is scheduled.
 * @param inst initialised instance
 * @param e    the tip error r - y of this sample [m]; non-finite: learned as 0
 * @param hold != 0: learn nothing from this sample (e taken as 0)
 * @param c    the correction to add to this sample's reference [m]; 0 on a fault
 * @return PZ_OK; PZ_FAULT_INPUT when e was non-finite; the init fault / PZ_FAULT_UNINIT
 */
pz_status_t pz_ilc_step(pz_ilc_t *inst, pz_real e, uint32_t hold, pz_real *c);

/**
 * @brief Read back the table: c(k) for k = 0..n-1 from the harmonics with a pending
 *        update applied (what the next whole period applies). O(n H): main loop.
 * @param inst initialised instance
 * @param out  n values [m]
 * @param n    the capacity of out, >= the parameters' n
 * @return PZ_OK; PZ_FAULT_INPUT for NULL out or n too small
 */
pz_status_t pz_ilc_table(const pz_ilc_t *inst, pz_real *out, uint32_t n);

/**
 * @brief One value of the read-back table: c(k) as pz_ilc_table gives it. O(H).
 * @param inst initialised instance (NULL or not initialised: 0)
 * @param k    sample of the period, < n (else 0)
 * @return the correction [m]
 */
pz_real pz_ilc_value(const pz_ilc_t *inst, uint32_t k);

PZ_EXTERN_C_END

#endif /* PZ_ILC_H */
