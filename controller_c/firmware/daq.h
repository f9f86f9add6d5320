/**
 * @file daq.h
 * @brief The bench role: the MCU as the host loop's DAQ + amplifier (docs/firmware.md "DAQ").
 *
 * The host runs observer and controller (`piezoctl run --transport serial:...`); the MCU
 * is what the emulator is to that loop, on the same protocol and link:
 *
 *   - per sample tick k of the front end (daq_fe_complete, interrupt context): the three
 *     conversions in SI (float32), plausibility, one Measurement seq k (tip, charge,
 *     current, amp_voltage = the DAC output over the period that ended at t_k, status),
 *     queued; the main loop (daq_poll) encodes and frames it (the codec stays out of the
 *     interrupt);
 *   - VoltageCommand seq k (main loop): clamped to VOLTAGE_LIMIT (the DAC's rounding
 *     included) and to the slew limit, written to the DAC for period k; exactly one DAC
 *     write per period; a current above the current limit trips to 0 V;
 *   - a command is IN TIME when it arrives before the next tick. A late command (any seq
 *     other than the open period's, or a second one for it) is not applied: counted
 *     (DAQ_LATE_COMMANDS) and answered with Fault STALE_SEQ (detail expected << 16 |
 *     received), as the emulator does. A period whose command never came holds the last
 *     output (zero-order hold) and counts as missing (DAQ_LATE_COMMANDS too);
 *   - amplifier watchdog: WATCHDOG_MS worth of periods in a row without an in-time command
 *     -> 0 V, STATUS_WATCHDOG in every Measurement, one Fault WATCHDOG (detail = ms); the
 *     next valid command clears the trip (its own period is already written: it takes
 *     effect from the next one);
 *   - Heartbeat -> Heartbeat (main.c; state 1 idle, 2 running, 3 tripped); the first one
 *     starts the sample clock (the host's request for sample 0); ParamGet/ParamSet addressed to the DAQ, the amplifier, the firmware
 *     or broadcast; CLOCK_MODE as below.
 *
 * Where the front end waits for the DAC (QEMU's bridge: it sends tick k+1 only after the
 * FrontendCommand of tick k, DAQ_FE_WAITS = 1) no command can be late: period k's command
 * drives the whole period [t_k, t_k+1), the semantics of the emulator's lockstep clock
 * (CLOCK_MODE 0), deterministic. The "before the next tick" deadline is then a dead-peer
 * bound of DAQ_WAIT_MS of virtual time (default 10 s, the emulator's lockstep link
 * timeout): a host silent that long trips the watchdog (0 V), after which ticks are answered
 * at once with 0 V until a command clears the trip. On a board with a free-running sample
 * clock (DAQ_FE_WAITS = 0, CLOCK_MODE 1) the next tick is the deadline.
 */
#ifndef PZ_DAQ_H
#define PZ_DAQ_H

#include <stdint.h>

#include "board/frontend.h"
#include "pz/pz_frame.h"

#ifdef __cplusplus
extern "C" {
#endif

#ifndef DAQ_FE_WAITS
#define DAQ_FE_WAITS 0u /**< 1: the front end waits for each DAC write (QEMU's bridge) */
#endif
#ifndef DAQ_WAIT_MS
#define DAQ_WAIT_MS 10000u /**< DAQ_FE_WAITS: dead-peer bound per command [ms virtual] */
#endif

/** Counters of the DAQ (diagnostics, DAQ_* parameters). */
typedef struct {
    uint32_t samples;  /**< ticks with a completed conversion since the start */
    uint32_t commands; /**< commands applied in time */
    uint32_t late;     /**< commands late (not applied) + periods without a command */
    uint32_t missed;   /**< ticks without a completed conversion (output held) */
    uint32_t trips;    /**< watchdog trips */
    uint32_t tx_dropped; /**< samples dropped: the main loop fell 8 samples behind */
} daq_counters_t;

/** @brief Reset the role (not streaming, watchdog armed by the first command).
 *  @param rate_hz the front end's sample rate */
void daq_init(uint32_t rate_hz);
/** @brief A service frame for the DAQ (main loop): VoltageCommand. @param f the frame
 *  @return 1 handled, 0 not a DAQ message (the caller serves it) */
int daq_service(const pz_frame_t *f);
/** @brief ParamGet/ParamSet of a parameter the DAQ owns (WATCHDOG_MS, CLOCK_MODE,
 *  DAQ_LATE_COMMANDS). @return PZ_ERR_* or -1 if not the DAQ's */
int daq_param(uint16_t id, int set, float *value);
/** @brief 1 if requests addressed to node @p target are the DAQ's. */
int daq_takes_target(uint8_t target);
/** @brief A valid Heartbeat of the right version arrived (main.c answers it): the first
 *  one starts the sample clock, if the servo is idle. */
void daq_heartbeat(void);
/** @brief Main loop: send the queued Measurements (and a Fault of the ISR), the dead-peer
 *  bound where the front end waits. @return 1 if it did something */
int daq_poll(void);
/** @brief First power-on limits (config/board/first_power_on.toml): each command moves the
 *  DAC by at most slew_v_per_s / rate per period; a current sample above current_a trips
 *  to 0 V with Fault SENSOR_RANGE (detail 4). 0 = no limit. */
void daq_set_limits(float slew_v_per_s, float current_a);
/** @brief Heartbeat state: 1 idle, 2 running, 3 tripped. */
uint32_t daq_node_state(void);
/** @brief The counters (read-only view). */
const daq_counters_t *daq_counters(void);

/** @brief Tick k with a completed conversion (front-end interrupt). @param s the sample */
void daq_fe_complete(const fe_sample_t *s);
/** @brief Tick k without a completed conversion: hold, Measurement with NaN channels. */
void daq_fe_tick_missed(void);

#ifdef __cplusplus
}
#endif
#endif /* PZ_DAQ_H */
