/**
 * @file pz_batch.h
 * @brief A whole closed-loop experiment in C: controller_c's controller (and observer)
 *        against the emulator's C plant (hil_emulator/csrc/pz_emu_plant.c), with the
 *        record kept in caller-owned arrays. Host-side only (simulation, sweeps); it is
 *        not part of the firmware.
 *
 * Per step k (the order of piezoctl.engines.sim's Python loop, which stays the reference):
 *   x = plant state; t = k Ts
 *   with an observer: y = [phi_l x0, x2, x3] (+ perturb[k]); xc = correct(y); else xc = x
 *   out = pz_law_step(kind, xc, r[k]) (an FF law: r_f, r_f'.. from rd[k]; PZ_LAW_NONE: u_unsat =
 *   drive[k] or 0, u = u_unsat clipped to +-u_limit, in double); with an observer:
 *   predict(u)
 *   record row k; plant step(u_a, f_m[k]) with u_a = u, or with a command delay
 *   d >= 1 the command of step k - d (0 V for k < d): a bench that applies command k from
 *   a later period boundary (piezoctl_core Experiment.command_delay)
 * With devices (dev != NULL, the emulator's bench, hil_emulator devices.py):
 *   y = the sensors' readings of x instead of x (tip: phi_l x0 + noise, clipped to
 *   +-tip_range (counted in dev->range_samples), else quantised; charge: quantise(gain Q +
 *   offset + drift t + noise); current: quantise(x3 + noise)), noise[k] drawn by the caller
 *   from the devices' generators; u_a goes through the amplifier (gain, limit, first-order
 *   bandwidth, slew rate, rails) before the plant; dev->meas[k] = the readings and the
 *   voltage applied over period k.
 * With the learning feedforward (ilc != NULL, pz/pz_ilc.h, docs/learning.md), from sample
 * ilc_from on, as the firmware servo and its twin (piezoctl.engines.servo_reference) run it:
 *   e = (pz_real)r[k] - (pz_real)tip (tip: the observer's tip reading y[0], or phi_l x0
 *   without an observer); pz_ilc_step(ilc, e, held, &c) with held = the last sample's output
 *   saturated (PZ_STATUS_SATURATED); the law's reference is (pz_real)r[k] + c (an FF law:
 *   r_f + c, the derivatives unchanged); c_rec[k] = c. A law fault (PZ_FAULT_MASK) or a tip
 *   reading out of the sensor's range freezes it (PZ_ILC_FROZEN_CALLER); ilc_frozen_k is
 *   the first sample after which it was frozen (set it to UINT32_MAX before the run).
 * Rows have PZ_BATCH_NCOL columns, in the order of piezoctl.logs.recorder.COLUMNS:
 *   t r y u u_unsat q qdot Q Qdot s z fhat F_m status t_wall latency
 * (t_wall and latency are wall-clock diagnostics, NaN unless timing is set; nothing
 * else depends on them).
 */
#ifndef PZ_BATCH_H
#define PZ_BATCH_H

#include <stdint.h>

#include "pz/pz_laws.h"
#include "pz/pz_observer.h"
#include "pz_emu_plant.h"
#include "pz/pz_filter.h"
#include "pz/pz_ilc.h"

#ifdef __cplusplus
extern "C" {
#endif

#define PZ_BATCH_NCOL 16u          /**< columns of a record row */
#define PZ_BATCH_DELAY_MAX 16u     /**< most periods of command delay (queue length) */

/** The bench's devices in the loop (piezoctl_emulator.devices: Amplifier.apply and the
 *  sensors' read, the same operations in the same order). */
typedef struct {
    double amp_gain;          /**< V out per V commanded */
    double amp_limit;         /**< output limit [V] (<= amp_rail) */
    double amp_rail;          /**< hard rails [V] */
    double amp_a;             /**< first-order pole exp(-2 pi f_bw Ts); 0: no bandwidth limit */
    double amp_dv_max;        /**< slew per period [V] (INFINITY: none) */
    double amp_v;             /**< the amplifier's output (state, 0 at the start) */
    double charge_gain;       /**< 1 + charge gain error */
    double charge_offset;     /**< [C] */
    double charge_drift;      /**< [C/s] */
    double charge_res;        /**< [C] (0: no quantisation) */
    double tip_res;           /**< [m] (0: none) */
    double tip_range;         /**< +-[m] (INFINITY: unlimited) */
    double current_res;       /**< [A] (0: none) */
    const double *noise;      /**< n x 3 noise of tip, charge, current for sample k */
    double *meas;             /**< n x 4 out: tip, charge, current read; voltage applied */
    uint32_t range_samples;   /**< samples whose tip reading was out of range (out) */
} pz_batch_devices_t;

/** One experiment: what to step, the inputs, the record (all caller-owned). */
typedef struct {
    uint32_t kind;            /**< the law: a PZ_LAW_* id of pz/pz_laws.h; PZ_LAW_NONE: the
                                   open loop, u = 0 V (uncontrolled beam) or drive[] */
    void *ctrl;               /**< the initialised instance of that law (NULL for none) */
    pz_observer_t *obs;       /**< initialised and reset observer, or NULL (true state) */
    pz_emu_plant_t *plant;    /**< initialised and reset plant */
    const double *r;          /**< n references [m] */
    const double *f_m;        /**< n disturbance forces [N] */
    const double *perturb;    /**< n x 3 added to the observer's measurements, or NULL */
    const double *rd;         /**< an FF law (pz_laws.h): n x 5 feedforward reference r_f and its
                                   derivatives 1..4 (the controller's r is r_f; the record
                                   keeps r), or NULL (r, derivatives 0: static inverse) */
    const double *drive;      /**< PZ_LAW_NONE: n open-loop drive values w(k Ts) [V] (the
                                   record's u_unsat; u is w clipped to +-u_limit), or NULL
                                   (u = 0 V) */
    double u_limit;           /**< PZ_LAW_NONE with a drive: voltage limit [V], > 0 */
    double *rec;              /**< n x PZ_BATCH_NCOL record rows */
    double *x_true;           /**< n x 4 true states (with an observer), or NULL */
    double Ts;                /**< control period [s] */
    uint32_t n;               /**< steps of the experiment */
    uint32_t k;               /**< next step (0 at the start) */
    uint32_t timing;          /**< 1: t_wall and latency from the wall clock; 0: NaN */
    double t_start;           /**< wall clock of step 0 [s] (set by the first run) */
    uint32_t delay;           /**< periods of command delay, 0..PZ_BATCH_DELAY_MAX */
    double u_queue[PZ_BATCH_DELAY_MAX]; /**< the last `delay` commands, slot k % delay
                                             (zero at the start: 0 V before the first) */
    pz_batch_devices_t *dev;  /**< the bench's devices (needs obs), or NULL: ideal */
    pz_filter_t *filt_u;      /**< a law's filter stage (pz/pz_filter.h) on its command, or
                                   NULL: u = filter(law's u) clipped to +-filt_limit, its
                                   status bits OR'ed into the law's; observer and plant get
                                   the filtered u, the record's u_unsat is the filter's output */
    double filt_limit;        /**< with filt_u: the clip [V], > 0 (the law's u_limit) */
    pz_ilc_t *ilc;            /**< the learning feedforward (initialised, same precision), or
                                   NULL: none (the loop exactly as without it) */
    uint32_t ilc_from;        /**< with ilc: the first sample it runs at (before: c = 0) */
    double *c_rec;            /**< with ilc: n corrections c(k) [m] (out), or NULL */
    uint32_t ilc_frozen_k;    /**< with ilc (out): the first sample after which it was
                                   frozen; UINT32_MAX: not frozen */
    uint32_t ilc_held;        /**< with ilc (state): the last sample's output saturated */
} pz_batch_t;

/**
 * @brief Run up to max_steps more steps of the experiment (resumable: call again).
 * @param b the experiment (b->k advances)
 * @param max_steps most steps to run in this call
 * @return the steps run (0 when the experiment is complete or b is invalid)
 */
uint32_t pz_batch_run(pz_batch_t *b, uint32_t max_steps);

#ifdef __cplusplus
}
#endif
#endif /* PZ_BATCH_H */
