/**
 * @file pz_rtloop.h
 * @brief The host's real-time loop in C: link fd -> decode -> check -> observer ->
 *        controller -> encode -> write, per period, with a lock-free ring to the recorder.
 *
 * HOST ONLY (POSIX: poll, clock_nanosleep, SCHED_FIFO, mlockall). Lives in host_py/csrc
 * beside the batch engine and is linked into the host's cffi extension only, never into
 * the firmware; controller_c holds only code that runs on the target. Strict-flag check
 * (-Wall -Wextra -Werror -Wshadow -Wconversion, both precisions): `make -C host_py/csrc`.
 *
 * The Python host (piezoctl.engines.rtloop) fills a pz_rtloop_config_t, allocates the instance and
 * the ring storage, and calls pz_rtloop_run() from its own thread (cffi releases the GIL
 * around the call); another Python thread drains the ring with pz_rtloop_drain() into the
 * recorder and may call pz_rtloop_request_stop() (Ctrl-C). Nothing is allocated and no
 * Python runs per period.
 *
 * Per sample k, the order of piezoctl.engines.runner's Python loop (docs/decisions/007):
 * pending Fault frame -> stop; check the sample (finite, in range, device status); observer
 * correct; controller step; controller fault -> stop; VoltageCommand k; observer predict;
 * sample into the ring; wait for sample k+1.
 *
 * Clocks. Lockstep: a poll on the arrival of Measurement k+1 (answer to command k), exact
 * sequence numbers, a gap stops the run. Real time: the bench is the clock master and
 * streams one Measurement per period; the loop waits for it with a poll bounded by an
 * absolute deadline (CLOCK_MONOTONIC), acts on the newest sample, and counts a deadline
 * overrun when its command leaves after the end of the sample's period
 * (T0 + (k+1) Ts, T0 the schedule anchored at the first sample). The ramp to 0 V is paced
 * by clock_nanosleep(TIMER_ABSTIME).
 *
 * Command timing (real time): the bench applies a command from the next period boundary,
 * so the observer predicts the period after sample k with the previous command (lockstep:
 * with command k, which the bench applies over [k, k+1)).
 *
 * Gap rule (real time): when the newest sample is k + g (g samples lost or skipped), the
 * amplifier held the last command u over the g missed periods, so the observer is
 * predicted g more times with that u before it is corrected with sample k + g (the state
 * estimate is for the actual elapsed time); the controller is stepped once, on the newest
 * sample, with the reference at its time (its integral and hysteresis memory hold over the
 * gap). piezoctl.engines.runner's Python loop applies the same rule.
 *
 * Open-loop drive (PZ_LAW_NONE with cfg.drive): the host precomputes the drive
 * waveform for every sample (the numbers the batch engine of `piezoctl sim` plays) and the
 * loop sends drive[k] clipped to +-u_limit in double, exactly as piezoctl.open_loop.OpenLoop
 * clips it, in lockstep and in real time.
 *
 * Reference feedforward (an FF law of pz/pz_laws.h, e.g. PZ_LAW_ICSMC_FF): the C does not
 * differentiate. The host precomputes r_f and its first four derivatives for every sample (piezoctl.laws.ffref:
 * the numbers `piezoctl sim` gives the controller) and hands the loop the table cfg.rd;
 * sample k (also the newest one after a real-time gap) reads row k. No allocation, no
 * Python, bounded time.
 *
 * Learning feedforward (cfg.ilc, pz/pz_ilc.h, docs/learning.md): from sample ilc_from on,
 * as pz_batch.c and the Python loop: e = (pz_real)ref[k] - (pz_real)tip, pz_ilc_step(e,
 * held) with held = the last sample's output saturated, the law's reference ref[k] + c (an
 * FF law: r_f + c). Real time: each skipped sample of a gap steps it once with hold (no
 * learning, the table stays in phase with the reference). A stop other than completion
 * freezes it (PZ_ILC_FROZEN_CALLER); res.ilc_frozen_k is the first sample after which it
 * was frozen (UINT32_MAX: never).
 */
#ifndef PZ_RTLOOP_H
#define PZ_RTLOOP_H

#include <stdint.h>

#include "pz/pz_filter.h"
#include "pz/pz_frame.h"
#include "pz/pz_ilc.h"
#include "pz/pz_observer.h"
#include "pz/pz_protocol.h"
#include "pz/pz_types.h"

#ifdef __cplusplus
extern "C" {
#endif

/* Clocks */
#define PZ_RTLOOP_LOCKSTEP 0
#define PZ_RTLOOP_REALTIME 1

/* Controller kinds: cfg.ctrl_kind is a PZ_LAW_* id of the law table (pz/pz_laws.h);
 * PZ_LAW_NONE (0) is the open loop: u = drive[k] clipped to +-u_limit, or u = 0 V without
 * a drive; every diagnostic 0. An FF law is fed the feedforward reference of cfg.rd. */

/* Exit codes (the same as piezoctl.engines.runner's) */
#define PZ_RTLOOP_EXIT_OK 0
#define PZ_RTLOOP_EXIT_CONFIG 2
#define PZ_RTLOOP_EXIT_LINK 3
#define PZ_RTLOOP_EXIT_SENSOR 4
#define PZ_RTLOOP_EXIT_DEVICE 5
#define PZ_RTLOOP_EXIT_INTERRUPT 130

/* Why the loop stopped (pz_rtloop_result_t.reason); the Python side words the message. */
#define PZ_RTLOOP_R_COMPLETED 0
#define PZ_RTLOOP_R_TIMEOUT 1       /**< no measurement within the read timeout */
#define PZ_RTLOOP_R_READ 2          /**< read() failed (err_no) or end of file (err_no 0) */
#define PZ_RTLOOP_R_WRITE 3         /**< write() failed or timed out (err_no) */
#define PZ_RTLOOP_R_STALE 4         /**< more than stale_max samples older than expected */
#define PZ_RTLOOP_R_GAP 5           /**< lockstep: seq_got != seq_expected */
#define PZ_RTLOOP_R_NONFINITE 6     /**< channel, value */
#define PZ_RTLOOP_R_RANGE 7         /**< channel, value, limit */
#define PZ_RTLOOP_R_DEVICE_STATUS 8 /**< status */
#define PZ_RTLOOP_R_FAULT_FRAME 9   /**< fault_code, status, detail */
#define PZ_RTLOOP_R_CTRL_FAULT 10   /**< status */
#define PZ_RTLOOP_R_STOP 11         /**< pz_rtloop_request_stop() (Ctrl-C) */
#define PZ_RTLOOP_R_BAD_CONFIG 12   /**< pz_rtloop_init() rejected the configuration */

/** Capacity limit of the measurement queue between the decoder and the loop. */
#define PZ_RTLOOP_MEAS_QUEUE 64u

/** One logged sample (a row of log.csv; times in s on CLOCK_MONOTONIC from the start). */
typedef struct {
    double t;       /**< k Ts [s] */
    double r;       /**< reference [m] */
    double y;       /**< measured tip [m] */
    double u;       /**< command sent [V] */
    double u_unsat; /**< law before clipping [V] */
    double x[4];    /**< observer estimate used by the controller (SI) */
    double s;       /**< sliding variable */
    double z;       /**< integral state */
    double fhat;    /**< hysteresis estimate [V] */
    double t_wall;  /**< arrival of the measurement, s since the loop started */
    double latency; /**< arrival -> command written [s] */
    uint32_t k;       /**< sample index */
    uint32_t status;  /**< controller status word */
    uint32_t gap;     /**< samples skipped just before this one (real time) */
    uint32_t overrun; /**< 1: the command left after the end of the sample's period */
} pz_rtloop_sample_t;

/** What the loop is given (caller-owned, valid for the whole run). */
typedef struct {
    int fd;                    /**< link: serial device, pty or TCP socket (framed) */
    int clock;                 /**< PZ_RTLOOP_LOCKSTEP or PZ_RTLOOP_REALTIME */
    double Ts;                 /**< period [s], > 0 */
    uint32_t n_steps;          /**< samples to run, >= 1 */
    const double *ref;         /**< reference per sample, n_steps values [m] (logged) */
    const double *rd;          /**< an FF law: n_steps x 5 values, row k = r_f and its
                                    derivatives 1..4 at k Ts [m/s^j] (the controller's r is
                                    r_f; the log keeps ref[k]), or NULL (ref[k], derivatives
                                    0: the static inverse); ignored by the other kinds */
    const double *drive;       /**< PZ_LAW_NONE: the open-loop drive, n_steps values
                                    w(k Ts) [V] (piezoctl.engines.batch.drive_series); sample k
                                    (also the newest one after a real-time gap) sends
                                    drive[k] clipped to +-u_limit (logged u_unsat =
                                    drive[k]), or NULL: 0 V; must be NULL for other kinds */
    double u_limit;            /**< with a drive: voltage limit [V], > 0 */
    int ctrl_kind;             /**< PZ_LAW_* (pz/pz_laws.h) */
    void *ctrl;                /**< initialised controller instance (NULL for NONE) */
    pz_observer_t *obs;        /**< initialised and reset observer */
    double read_timeout;       /**< link timeout per wait [s], > 0 */
    double first_read_timeout; /**< the same for sample 0 (the bench starting up) [s], > 0 */
    double write_timeout;      /**< blocking limit of one write [s], > 0 */
    uint32_t ramp_steps;       /**< commands from the last u to 0 V on a stop */
    double ramp_read_timeout;  /**< lockstep ramp: wait per reply [s] */
    double tip_limit;          /**< |tip| above: sensor fault [m] */
    double charge_limit;       /**< |Q| above: sensor fault [C] */
    double current_limit;      /**< |I| above: sensor fault [A] */
    uint32_t device_fault_bits;  /**< Measurement status bits that stop the run */
    uint32_t ctrl_fault_mask;    /**< controller status bits that stop the run */
    uint32_t stale_max;          /**< more stale samples than this: stop */
    uint8_t protocol_version;    /**< for the Heartbeat that asks for sample 0 */
    int rt_priority;           /**< > 0: try SCHED_FIFO at this priority for the run */
    int lock_memory;           /**< 1: try mlockall(MCL_CURRENT | MCL_FUTURE) for the run */
    pz_filter_t *filt_u;       /**< the law's filter stage on its command (initialised
                                    chain, pz/pz_filter.h), or NULL: u = clip(chain(u_law),
                                    filt_limit), logged u_unsat = the chain's output, its
                                    status OR'ed in before the fault check (as pz_batch.c
                                    and the Python loop); must be NULL for PZ_LAW_NONE */
    double filt_limit;         /**< with filt_u: voltage limit [V], > 0 */
    pz_ilc_t *ilc;             /**< the learning feedforward (initialised, same precision),
                                    or NULL; must be NULL for PZ_LAW_NONE */
    uint32_t ilc_from;         /**< with ilc: the first sample it runs at (before: c = 0) */
} pz_rtloop_config_t;

/** Why the loop stopped and what it counted (valid after pz_rtloop_run returns). */
typedef struct {
    int exit_code;       /**< PZ_RTLOOP_EXIT_* */
    int reason;          /**< PZ_RTLOOP_R_* */
    uint32_t k;          /**< sample at which it stopped (n_steps when completed) */
    int channel;         /**< 0 tip, 1 charge, 2 current (sensor reasons) */
    double value;        /**< offending value */
    double limit;        /**< its limit */
    uint32_t status;     /**< status word (device, controller, fault frame) */
    uint32_t fault_code; /**< Fault frame code */
    uint32_t detail;     /**< Fault frame detail */
    uint32_t seq_got;    /**< lockstep gap: received seq */
    uint32_t seq_expected; /**< lockstep gap: expected seq (mod 2^16) */
    int err_no;          /**< errno of a failed read/write (0: end of file / timeout) */
    uint32_t steps;      /**< samples processed (commands from the control law) */
    uint32_t stale;      /**< stale samples dropped */
    uint32_t missed;     /**< samples never acted on (real time) */
    uint32_t overruns;   /**< commands sent after the end of their sample's period */
    uint32_t commands;   /**< VoltageCommands written (including the ramp) */
    uint32_t measurements; /**< Measurement frames decoded */
    uint32_t faults;     /**< Fault frames decoded */
    uint32_t other;      /**< other valid frames */
    uint32_t dropped;    /**< frames the decoder rejected (bad CRC, length, garbage, ...) */
    uint32_t queue_overflow; /**< measurements dropped from the full decode queue */
    int ramped;          /**< 1: the ramp to 0 V was sent completely */
    int ramp_err_no;     /**< errno when it was not */
    int sched_policy;    /**< scheduling policy the loop ran with (SCHED_*) */
    int sched_priority;  /**< and its priority */
    int sched_err_no;    /**< errno of the SCHED_FIFO request (0: granted or not asked) */
    int mlock_err_no;    /**< errno of mlockall (0: locked or not asked) */
    int memory_locked;   /**< 1: mlockall succeeded */
    double cpu_s;        /**< CPU time of the loop thread [s] */
    double wall_s;       /**< wall time of the loop [s] */
    uint32_t ilc_frozen_k; /**< with cfg.ilc: first sample after which it was frozen
                                (UINT32_MAX: never) */
} pz_rtloop_result_t;

/** A decoded Measurement waiting for the loop. */
typedef struct {
    uint16_t seq;
    double tip, charge, current, amp_voltage;
    uint32_t status;
    double t_rx; /**< CLOCK_MONOTONIC seconds */
} pz_rtloop_meas_t;

/** Loop instance (caller-owned; pz_rtloop_init before use). */
typedef struct {
    pz_rtloop_config_t cfg;
    pz_rtloop_result_t res;
    /* single-producer (loop) / single-consumer (drainer) ring of samples */
    pz_rtloop_sample_t *ring;
    uint32_t ring_mask;
    uint32_t ring_head;     /**< written by the loop only (atomic access) */
    uint32_t ring_tail;     /**< written by the drainer only */
    uint32_t ring_overruns; /**< samples not stored: the ring was full */
    double ring_wait_s;     /**< lockstep: wall time left, for the whole run, to wait on a full ring */
    int stop_code;           /**< != 0: stop requested with this exit code */
    uint32_t progress;          /**< samples processed so far */
    /* link state */
    pz_frame_decoder_t dec;
    pz_rtloop_meas_t q[PZ_RTLOOP_MEAS_QUEUE];
    uint32_t q_head, q_n;
    int fault_pending;
    pz_msg_fault_t fault;
    uint16_t hb_seq;
    int is_socket; /**< the fd is a socket: send(MSG_NOSIGNAL) */
    double t_start;
    uint8_t rx[1024];
} pz_rtloop_t;

/** Defaults of piezoctl.engines.runner: limits, 20-step ramp, stale_max 100, 1 s lockstep timeout.
 *  @param cfg the configuration to fill (fd = -1, ref = NULL, rd = NULL, drive = NULL,
 *             obs = NULL: set them). */
void pz_rtloop_config_default(pz_rtloop_config_t *cfg);

/**
 * Check the configuration and bind the ring storage.
 * @param loop instance
 * @param cfg configuration (copied)
 * @param ring_buf storage of ring_capacity samples (caller-owned, lives as long as loop)
 * @param ring_capacity a power of two >= 2
 * @return PZ_OK, or PZ_FAULT_PARAM (nothing usable; pz_rtloop_run then returns 2)
 */
uint32_t pz_rtloop_init(pz_rtloop_t *loop, const pz_rtloop_config_t *cfg,
                        pz_rtloop_sample_t *ring_buf, uint32_t ring_capacity);

/**
 * Run the experiment to its end or to a stop (then ramp to 0 V). Blocks the calling thread.
 * @param loop an initialised instance
 * @return the exit code (also in loop->res.exit_code)
 */
int pz_rtloop_run(pz_rtloop_t *loop);

/**
 * Ask a running loop to stop (from another thread; async-signal-safe).
 * @param loop the instance
 * @param exit_code the exit code it should stop with (e.g. 130 for Ctrl-C)
 */
void pz_rtloop_request_stop(pz_rtloop_t *loop, int exit_code);

/**
 * Consumer side of the ring: move up to max samples, oldest first, into out.
 * Lock-free; never blocks the loop (a full ring drops the new sample and counts it).
 * @param loop the instance
 * @param out destination of max samples
 * @param max capacity of out
 * @return the number of samples moved
 */
uint32_t pz_rtloop_drain(pz_rtloop_t *loop, pz_rtloop_sample_t *out, uint32_t max);

/** @param loop the instance @return samples dropped because the ring was full */
uint32_t pz_rtloop_ring_overruns(const pz_rtloop_t *loop);

/** @param loop the instance @return samples processed so far (for a progress display) */
uint32_t pz_rtloop_progress(const pz_rtloop_t *loop);

#ifdef __cplusplus
}
#endif
#endif /* PZ_RTLOOP_H */
