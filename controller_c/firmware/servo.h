/**
 * @file servo.h
 * @brief The servo: the loop closed on the target, paced by the analog front end.
 *
 * Per sample (servo_fe_complete, interrupt context of the sample completion):
 *   plausibility of tip / charge / current (NaN or |v| > LIMIT_* -> 0 V, latched fault
 *   SENSOR_RANGE, Fault frame) -> wave_next() = r -> pz_observer_correct ->
 *   pz_law_step(FW_LAW) -> VOLTAGE_LIMIT clamp -> board_fe_write(u) -> pz_observer_predict(u)
 *   -> recorder_sample. A tick without a completed conversion (servo_fe_tick_missed)
 *   holds the output; FE_WATCHDOG_PERIODS of them in a row -> 0 V, latched fault
 *   WATCHDOG. Host silent for HOST_TIMEOUT_MS (counted in sample periods, so it is
 *   deterministic under QEMU) -> HOST_POLICY: keep running, or ramp to 0 V (fault
 *   LINK_LOST). SERVO_COMMAND 2 (stop) ramps to 0 V at SERVO_RAMP_V_PER_S, then idles.
 *
 * States: SERVO_IDLE (0 V), SERVO_ARMED (waiting for the first sample: then controller
 * and observer are reset and the wave / recorder triggers fire), SERVO_RUNNING,
 * SERVO_RAMP (ramping to 0 V), SERVO_FAULT (0 V until SERVO_COMMAND 4).
 */
#ifndef PZ_SERVO_H
#define PZ_SERVO_H

#include <stdint.h>

#include "board/frontend.h"
#include "pz/pz_icsmc.h"
#include "pz/pz_laws.h"
#include "pz/pz_observer.h"

/** Capacity of the learning feedforward's period in samples (its cos / sin table: 8 bytes
 * a sample, in the .ccm section: the STM32F407's core-coupled RAM). The Makefile's
 * ILC_N_MAX (default 5000: a 10 Hz scan at 50 kHz). */
#ifndef ILC_N_MAX
#define ILC_N_MAX 5000u
#endif

/** Capacity of the reference feedforward's table in rows (FF_ENABLE, docs/learning.md): a
 * row {r_f and its derivatives 1..4} per sample, 20 bytes. The Makefile's FF_N_MAX. */
#ifndef FF_N_MAX
#define FF_N_MAX 4096u
#endif

/** The law the servo steps: a PZ_LAW_* id of the table pz/pz_laws.h (reset, step through
 *  pz_law_reset / pz_law_step[_fhat]); its instance is fw_ctl. */
#ifndef FW_LAW
#define FW_LAW PZ_LAW_ICSMC
#endif

enum { SERVO_IDLE = 0, SERVO_ARMED = 1, SERVO_RUNNING = 2, SERVO_RAMP = 3, SERVO_FAULT = 4 };

/** Servo flags in bits 16..23 of the recorder's status channel. */
#define SERVO_FLAG_FAULT 0x01u      /**< a fault is latched (output 0 V) */
#define SERVO_FLAG_RAMP 0x02u       /**< ramping to 0 V (stop or host silent) */
#define SERVO_FLAG_HOST_SILENT 0x04u /**< the host was silent for HOST_TIMEOUT_MS */
#define SERVO_FLAG_FE_MISSED 0x08u  /**< this period's conversion did not complete */
#define SERVO_FLAG_RUNNING 0x10u    /**< the control law produced this output */

/** The controller and observer instances (main.c), shared with the co-processor mode. */
extern pz_icsmc_t fw_ctl;
extern pz_observer_t fw_obs;
/** Voltage limit [V] (VOLTAGE_LIMIT), shared with the co-processor mode. */
extern volatile float fw_u_lim;

void servo_init(uint32_t rate_hz);
/** ParamGet/ParamSet of a servo parameter (PZ_PARAM_SERVO_*, FE_*, HOST_*, LIMIT_*,
 * WAVE_*, REC_*). @return PZ_ERR_* result, or -1 if id is not a servo parameter */
int servo_param(uint16_t id, int set, float *value);
/** @return SERVO_* state */
uint32_t servo_state(void);
/** Main loop work (recorder stream). @return 1 if it did something */
int servo_poll(void);

/** The table WaveTable / WaveTableRead address (WAVE_TABLE_SEL: 0 the wave's, 1 the
 * feedforward's, row-major, 5 values a row) and its capacity in values. */
float *servo_table(uint32_t *cap);

/** Cost per part, for the self-test benchmark: one sample through each part alone. */
float servo_bench_frontend(const fe_sample_t *s);

/**
 * @brief The firmware's output clamp after the controller (the VOLTAGE_LIMIT parameter),
 *        shared by the host-loop ISR (main.c) and the servo ISR.
 * @param u      the controller's command [V]
 * @param lim    the limit [V], > 0
 * @param status PZ_STATUS_SATURATED is or-ed in when u was clipped
 * @return u clipped to [-lim, lim]
 */
static inline float servo_clamp_output(float u, float lim, uint32_t *status)
{
    if (u > lim) {
        *status |= PZ_STATUS_SATURATED;
        return lim;
    }
    if (u < -lim) {
        *status |= PZ_STATUS_SATURATED;
        return -lim;
    }
    return u;
}

#endif /* PZ_SERVO_H */
