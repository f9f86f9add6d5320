/**
 * @file pz_observer.h
 * @brief Fixed-rate state observer for eq. (8): Kalman / Luenberger predictor-corrector.
 *
 * The bench measures the tip y = phi_l q, the charge Q and the current Q', not q'. The
 * observer rebuilds x = [q, q', Q, Q'] for the ICSMC from the linear part of eq. (8) with
 * the hysteresis treated as a known input, fhat = MRC(Q) (pz_mrc, eq. 3):
 *
 *   correct:  x+_k   = x-_k + L (y_k - C x-_k)          (measurement update)
 *   predict:  x-_k+1 = Ad x+_k + Bd (u_k - fhat_k)      (time update, ZOH)
 *
 * Timing convention (one control period, sample k):
 *   read y_k -> pz_observer_correct (out = x+_k) -> pz_icsmc_step(x+_k) -> apply u_k
 *            -> pz_observer_predict(u_k)   (x-_k+1 is ready for the next sample)
 * fhat_k is the MRC estimate at the corrected charge x+_k[2] (updated in correct), i.e.
 * the same value the ICSMC's own estimator computes from the same state.
 *
 * Scaling (docs/decisions/006-observer.md): the observer works on scaled states
 * xs = x / x_scale and scaled measurements ys = y / y_scale (elementwise). All matrices
 * in the parameters are for the scaled coordinates:
 *   ad_delta = S^-1 (Ad - I) S   (the "delta form": Ad is close to I at 10 kHz, so
 *                                 storing Ad - I keeps the float32 digits that matter)
 *   bd = S^-1 Bd,  c = Sy^-1 C S,  l = S^-1 L Sy,   S = diag(x_scale), Sy = diag(y_scale)
 * Inputs and outputs of the API are in SI units; piezoctl.observer.design_observer
 * computes everything (powers of two for the scales, so scaling itself is exact).
 *
 * Channels: channel_mask selects the measurements the design uses (e.g. no current
 * sensor: PZ_OBS_CH_TIP | PZ_OBS_CH_CHARGE, with a gain L designed for that subset).
 * A non-finite value on a used channel skips that channel's correction for this step and
 * sets PZ_FAULT_INPUT in the returned status; the estimate stays finite. Unused channels
 * are never read.
 *
 * Faults: invalid parameters latch PZ_FAULT_PARAM, a non-finite internal state latches
 * PZ_FAULT_STATE (until reset). While a fault is latched, correct writes NaN into
 * out->x, so a downstream pz_icsmc_step sees a non-finite state and outputs 0 V.
 *
 * Scales: 2^-100 <= x_scale, y_scale <= 2^100 (checked at init), and every committed
 * estimate has a finite value in SI units (|xs_i| <= xs_lim_i = REAL_MAX / x_scale_i):
 * an estimate that would leave that range is a PZ_FAULT_NUMERIC and is not committed.
 *
 * Cost: fixed, no heap, no recursion. The predicted measurement C x-_k+1 is formed at the
 * end of predict, so between the measurement and the command (correct) there are 3
 * scalings, 3 subtractions, 12 multiply-adds for L nu, 4 + 3 scalings back to SI and the
 * MRC update (O(n_elements)); predict: 16 + 4 multiply-adds and 12 for C x-. Non-finite
 * values are looked for once, at the end (NaN propagates), and only then channel by
 * channel.
 */
#ifndef PZ_OBSERVER_H
#define PZ_OBSERVER_H

#include "pz/pz_control.h"
#include "pz/pz_mrc.h"
#include "pz/pz_types.h"

#ifdef __cplusplus
extern "C" {
#endif

#define PZ_OBS_NX 4 /**< states [q, q', Q, Q'] */
#define PZ_OBS_NY 3 /**< measurements [tip, Q, Q'] */

/* Measurement channels (bit i = y[i]). */
#define PZ_OBS_CH_TIP 0x1u     /**< y[0]: tip displacement [m] */
#define PZ_OBS_CH_CHARGE 0x2u  /**< y[1]: charge [C] */
#define PZ_OBS_CH_CURRENT 0x4u /**< y[2]: current [A] */
#define PZ_OBS_CH_ALL 0x7u

typedef struct {
    pz_real x_scale[PZ_OBS_NX];                /**< x = x_scale * xs, each > 0 */
    pz_real y_scale[PZ_OBS_NY];                /**< y = y_scale * ys, each > 0 */
    pz_real ad_delta[PZ_OBS_NX][PZ_OBS_NX];    /**< S^-1 (Ad - I) S */
    pz_real bd[PZ_OBS_NX];                     /**< S^-1 Bd (input: voltage [V]) */
    pz_real c[PZ_OBS_NY][PZ_OBS_NX];           /**< Sy^-1 C S */
    pz_real l[PZ_OBS_NX][PZ_OBS_NY];           /**< S^-1 L Sy (filter-form gain) */
    uint32_t channel_mask;                     /**< PZ_OBS_CH_* bits used, != 0 */
    uint32_t use_mrc;                          /**< 1: subtract the internal MRC fhat */
    pz_mrc_params_t mrc;                       /**< hysteresis estimator (use_mrc) */
} pz_observer_params_t;

typedef struct {
    pz_real y[PZ_OBS_NY];  /**< [tip [m], charge [C], current [A]]; NaN = missing */
} pz_observer_meas_t;

typedef struct {
    pz_real x[PZ_OBS_NX];      /**< corrected estimate x+_k [q, q', Q, Q'] in SI units */
    pz_real innov[PZ_OBS_NY];  /**< y_k - C x-_k in SI units; 0 on a skipped channel */
    pz_real fhat;              /**< hysteresis estimate used by the next predict [V] */
    uint32_t status;           /**< PZ_* bits */
} pz_observer_output_t;

typedef struct {
    pz_observer_params_t p;
    pz_mrc_t mrc;
    pz_real xs[PZ_OBS_NX];               /**< current scaled estimate (x+ or x-) */
    pz_real inv_x_scale[PZ_OBS_NX];
    pz_real inv_y_scale[PZ_OBS_NY];
    pz_real xs_lim[PZ_OBS_NX];           /**< |xs_i| bound that keeps x finite in SI */
    pz_real c_used[PZ_OBS_NY][PZ_OBS_NX]; /**< c with the rows of unused channels at 0 */
    pz_real yhat[PZ_OBS_NY];             /**< C xs (scaled), formed by predict and reset */
    uint32_t yhat_valid;                 /**< yhat belongs to the current xs */
    pz_real fhat;                        /**< fhat_k from the last correct [V] */
    uint32_t status;                     /**< latched faults (PARAM, STATE) */
    uint32_t magic;                      /**< PZ_INIT_MAGIC once init ran */
} pz_observer_t;

/**
 * @brief Validate and copy the parameters; estimate at 0.
 * @param inst   instance (caller-owned)
 * @param params parameters; copied
 * @return PZ_OK; PZ_FAULT_PARAM (latched: correct writes NaN states until a valid init);
 *         PZ_FAULT_UNINIT for a NULL inst.
 */
pz_status_t pz_observer_init(pz_observer_t *inst, const pz_observer_params_t *params);

/**
 * @brief Estimate to x0 and the MRC memory committed at x0[2] (as the emulator's
 *        Plant.reset does); clears a latched state fault.
 * @param inst initialised instance
 * @param x0   initial state in SI units, or NULL for zeros; a non-finite x0, or one
 *             outside the scaled range, gives the zero state and PZ_FAULT_INPUT
 * @return PZ_OK, PZ_FAULT_INPUT, the latched PZ_FAULT_PARAM, or PZ_FAULT_UNINIT (NULL or
 *         never initialised).
 */
pz_status_t pz_observer_reset(pz_observer_t *inst, const pz_real *x0);

/**
 * @brief Measurement update at sample k (see the timing convention).
 * @param inst initialised instance
 * @param meas the measurements; NaN = missing on that channel
 * @param out  corrected estimate (SI), innovation, fhat; NaN states on a latched fault
 * @return out->status: PZ_OK; PZ_FAULT_INPUT (a used channel non-finite: skipped);
 *         PZ_FAULT_NUMERIC (finite inputs overflowed: the prior is kept); a latched
 *         PZ_FAULT_PARAM / PZ_FAULT_STATE; PZ_FAULT_UNINIT (NULL or never initialised).
 */
pz_status_t pz_observer_correct(pz_observer_t *inst, const pz_observer_meas_t *meas,
                                pz_observer_output_t *out);

/**
 * @brief Time update with the command u_k [V] held over the period (ZOH).
 * @param inst initialised instance
 * @param u    command [V]; with use_mrc = 0 pass u_k - fhat_k yourself. A non-finite u
 *             is taken as 0 V (what the amplifier outputs on a controller fault)
 * @return PZ_OK; PZ_FAULT_INPUT (non-finite u); PZ_FAULT_NUMERIC (overflow: not
 *         committed); a latched fault; PZ_FAULT_UNINIT (NULL or never initialised).
 */
pz_status_t pz_observer_predict(pz_observer_t *inst, pz_real u);

/**
 * @brief Current estimate in SI units (x+ after correct, x- after predict).
 * @param inst initialised instance
 * @param x    out: the estimate; NaN on a latched fault, NULL or never initialised inst
 */
void pz_observer_get_state(const pz_observer_t *inst, pz_real x[PZ_OBS_NX]);

/**
 * @brief Check observer parameters without an instance.
 * @param params parameters (NULL is invalid)
 * @return PZ_OK or PZ_FAULT_PARAM.
 */
pz_status_t pz_observer_check_params(const pz_observer_params_t *params);

#ifdef __cplusplus
}
#endif
#endif /* PZ_OBSERVER_H */
