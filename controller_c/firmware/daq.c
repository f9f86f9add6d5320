/* The bench role: the MCU as the host loop's DAQ, see daq.h. */
#include "daq.h"

#include "board/board.h"
#include "link.h"
#include "pz/pz_protocol.h"
#include "servo.h"

static uint32_t rate;
static volatile uint32_t streaming;  /* the sample clock runs */
static volatile uint32_t tripped;    /* watchdog: 0 V */
static volatile uint32_t armed;      /* a command has been applied since the start */
static volatile uint32_t open_seq;   /* seq (mod 2^16) of the open period */
static volatile uint32_t open_valid; /* a tick opened a period */
static volatile uint32_t written;    /* the open period's DAC value is decided */
static volatile uint32_t t_open;     /* board counter at the open tick */
static uint32_t tick_k;              /* ticks since the sample clock started */
static uint32_t no_cmd_run;          /* periods in a row without an in-time command */
static volatile uint32_t wd_ms = PZ_WATCHDOG_DEFAULT_MS;
static volatile uint32_t wd_periods;
static volatile float held;          /* volts on the DAC (the last write) */
static float applied_prev;           /* volts over the period that ended at this tick */
static uint16_t fault_seq;
static uint32_t sensor_bad;
static daq_counters_t cnt;
static float slew_step = 3.0e38f;   /* |du| per period at most (daq_set_limits) */
static float current_limit = 3.0e38f; /* |current| above it: 0 V, Fault SENSOR_RANGE */

/* Samples from the ISR to the main loop, which encodes and frames them (CRC-16 + COBS:
 * ~760 instructions, two thirds of the per-sample work, kept out of the interrupt). One
 * producer (the sample ISR), one consumer (daq_poll); a full queue drops the new sample
 * (counted: the host sees the gap). */
#define DAQ_QUEUE 8u /* power of two */
typedef struct {
    uint32_t seq;
    float tip, charge, current, amp;
    uint32_t status;
} daq_sample_t;
static daq_sample_t queue[DAQ_QUEUE];
static volatile uint32_t q_head, q_tail;
/* a Fault raised in the ISR (watchdog trip), sent by the main loop before the next sample */
static volatile uint32_t fault_pending, fault_code_p, fault_detail_p;

static uint32_t periods_of(uint32_t ms) { return (uint32_t)(((uint64_t)ms * rate + 999u) / 1000u); }

void daq_init(uint32_t rate_hz)
{
    rate = rate_hz;
    streaming = tripped = armed = 0u;
    open_valid = written = 0u;
    no_cmd_run = 0u;
    tick_k = 0u;
    wd_periods = periods_of(wd_ms);
    held = applied_prev = 0.0f;
    sensor_bad = 0u;
    q_head = q_tail = 0u;
    fault_pending = 0u;
    cnt = (daq_counters_t){0u, 0u, 0u, 0u, 0u, 0u};
}

const daq_counters_t *daq_counters(void) { return &cnt; }
uint32_t daq_node_state(void) { return tripped ? 3u : (armed ? 2u : 1u); }
int daq_takes_target(uint8_t target)
{
    return target == PZ_NODE_DAQ || target == PZ_NODE_AMPLIFIER || target == PZ_NODE_FIRMWARE ||
           target == PZ_NODE_BROADCAST;
}


/* from the ISR or with interrupts masked */
static void send_fault(uint8_t code, uint32_t detail)
{
    const pz_msg_fault_t f = {code, (uint16_t)(tripped ? PZ_STATUS_WATCHDOG : 0u), detail};
    uint8_t pl[PZ_MSG_FAULT_LEN];
    (void)pz_msg_fault_encode(&f, pl, sizeof pl);
    fault_seq = (uint16_t)(fault_seq + 1u);
    (void)link_send_isr(PZ_MSG_FAULT, fault_seq, pl, sizeof pl);
}

/* The DAC value of the open period (one write per period). */
static void write_dac(float volts, uint32_t status)
{
    board_fe_write(volts, status);
    held = board_fe_volts;
    written = 1u;
}

static void trip_code(uint32_t code, uint32_t detail) /* interrupt context or masked */
{
    tripped = 1u;
    cnt.trips = cnt.trips + 1u;
    fault_code_p = code;
    fault_detail_p = detail;
    fault_pending = 1u;
}

static void trip(uint32_t ms) { trip_code((uint32_t)PZ_ERR_WATCHDOG, ms); }

void daq_set_limits(float slew_v_per_s, float current_a)
{
    board_irq_disable();
    slew_step = slew_v_per_s > 0.0f ? slew_v_per_s / (float)rate : 3.0e38f;
    current_limit = current_a > 0.0f ? current_a : 3.0e38f;
    board_irq_enable();
}

/* A new tick: close the previous period, open this one. Interrupt context. */
static void open_period(void)
{
    if (open_valid && !written) { /* its command never came in time: output held */
        cnt.late = cnt.late + 1u;
        if (!tripped && armed && ++no_cmd_run >= wd_periods)
            trip((uint32_t)(((uint64_t)no_cmd_run * 1000u + rate / 2u) / rate));
    }
    applied_prev = held;
    open_seq = tick_k & 0xFFFFu; /* = the QEMU bridge's seq of this tick */
    tick_k = tick_k + 1u;
    open_valid = 1u;
    written = 0u;
    t_open = board_counter_read();
    if (tripped) write_dac(0.0f, PZ_STATUS_WATCHDOG);
}

static void send_measurement(float tip, float charge, float current)
{
    const uint32_t h = q_head;
    if (h - q_tail >= DAQ_QUEUE) {
        cnt.tx_dropped = cnt.tx_dropped + 1u;
        return;
    }
    daq_sample_t *e = &queue[h & (DAQ_QUEUE - 1u)];
    e->seq = open_seq;
    e->tip = tip;
    e->charge = charge;
    e->current = current;
    e->amp = applied_prev;
    e->status = (tripped ? PZ_STATUS_WATCHDOG : 0u) | (sensor_bad ? PZ_STATUS_SENSOR_RANGE : 0u);
    q_head = h + 1u;
}

static int in_fs(float v, float fs) { return v >= -fs && v <= fs; } /* NaN: 0 */

void daq_fe_complete(const fe_sample_t *s)
{
    open_period();
    cnt.samples = cnt.samples + 1u;
    sensor_bad = !(in_fs(s->tip, FE_TIP_FS) && in_fs(s->charge, FE_CHARGE_FS) &&
                   in_fs(s->current, FE_CURRENT_FS));
    if (!in_fs(s->current, current_limit)) { /* the current limit: 0 V at once */
        if (!tripped) trip_code((uint32_t)PZ_ERR_SENSOR_RANGE, 4u);
        if (!written) write_dac(0.0f, PZ_STATUS_SENSOR_RANGE);
    }
    send_measurement(s->tip, s->charge, s->current);
}

void daq_fe_tick_missed(void)
{
    open_period();
    cnt.missed = cnt.missed + 1u;
    sensor_bad = 1u;
    const float nan = __builtin_nanf("");
    send_measurement(nan, nan, nan);
}

/* The dac_safe rule of the servo: the limit holds for the DAC's rounded output too. */
static float limited(float v, float lim)
{
    uint32_t st = 0u;
    float u = servo_clamp_output(v, lim, &st);
    if (u > held + slew_step) u = held + slew_step; /* the slew limit (first power-on) */
    if (u < held - slew_step) u = held - slew_step;
    const float d = (float)((int32_t)fe_volts_to_dac(u) - FE_DAC_MID) * FE_DAC_LSB;
    if (d > lim) return u - FE_DAC_LSB;
    if (d < -lim) return u + FE_DAC_LSB;
    return u;
}

static void on_command(uint16_t seq, float voltage)
{
    board_irq_disable();
    const int finite = voltage == voltage && voltage - voltage == 0.0f;
    if (!finite) {
        send_fault((uint8_t)PZ_ERR_BAD_PARAM, PZ_MSG_VOLTAGE_COMMAND);
    } else if (tripped) { /* clears the trip; its period is already at 0 V */
        tripped = 0u;
        no_cmd_run = 0u;
        cnt.late = cnt.late + 1u;
    } else if (open_valid && !written && seq == open_seq) {
        write_dac(limited(voltage, fw_u_lim), 0u);
        armed = 1u;
        no_cmd_run = 0u;
        cnt.commands = cnt.commands + 1u;
    } else {
        cnt.late = cnt.late + 1u;
        send_fault((uint8_t)PZ_ERR_STALE_SEQ, ((open_seq + (written ? 1u : 0u)) & 0xFFFFu) << 16 | seq);
    }
    board_irq_enable();
}

/* Main loop: the pending Fault, then the queued samples as Measurement frames. */
static int drain(void)
{
    int busy = 0;
    if (fault_pending) {
        board_irq_disable();
        send_fault((uint8_t)fault_code_p, fault_detail_p);
        fault_pending = 0u;
        board_irq_enable();
        busy = 1;
    }
    while (q_tail != q_head) {
        const daq_sample_t *e = &queue[q_tail & (DAQ_QUEUE - 1u)];
        const uint32_t link_err = link_take_error_flag() ? PZ_STATUS_LINK_ERR : 0u;
        const pz_msg_measurement_t m = {e->tip, e->charge, e->current, e->amp,
                                        (uint16_t)(e->status | link_err)};
        uint8_t pl[PZ_MSG_MEASUREMENT_LEN];
        (void)pz_msg_measurement_encode(&m, pl, sizeof pl);
        if (!link_send_main_if_room(PZ_MSG_MEASUREMENT, (uint16_t)e->seq, pl, sizeof pl))
            break; /* the TX ring is full: the next poll, once bytes have left */
        q_tail = q_tail + 1u;
        busy = 1;
    }
    return busy;
}

int daq_poll(void)
{
    const int busy = drain();
#if DAQ_FE_WAITS
    if (!open_valid || written || !streaming) return busy;
    const uint32_t ticks = (uint32_t)(((uint64_t)DAQ_WAIT_MS * board_counter_hz()) / 1000u);
    board_irq_disable();
    int acted = 0;
    if (!written && board_counter_read() - t_open >= ticks) { /* the host is silent */
        if (!tripped) trip(DAQ_WAIT_MS);
        cnt.late = cnt.late + 1u;
        write_dac(0.0f, PZ_STATUS_WATCHDOG);
        acted = 1;
    }
    board_irq_enable();
    return acted | busy;
#else
    return busy;
#endif
}

void daq_heartbeat(void)
{
    if (!streaming && servo_state() == SERVO_IDLE) { /* the host asks for sample 0 */
        tick_k = 0u;
        open_valid = 0u;
        streaming = 1u;
        if (board_fe_start(rate) != 0) streaming = 0u;
    }
}

int daq_service(const pz_frame_t *f)
{
    if (f->msg_id == PZ_MSG_VOLTAGE_COMMAND) {
        pz_msg_voltage_command_t m;
        if (pz_msg_voltage_command_decode(&m, f->payload, f->len) != PZ_ERR_OK) return 1;
        on_command(f->seq, m.voltage);
        return 1;
    }
    return 0;
}

int daq_param(uint16_t id, int set, float *value)
{
    const float v = set ? *value : 0.0f;
    switch (id) {
    case PZ_PARAM_WATCHDOG_MS:
        if (set) {
            if (!(v >= 1.0f && v <= 1000.0f)) {
                *value = (float)wd_ms;
                return PZ_ERR_BAD_PARAM;
            }
            wd_ms = (uint32_t)(v + 0.5f);
            wd_periods = periods_of(wd_ms);
        }
        *value = (float)wd_ms;
        return PZ_ERR_OK;
    case PZ_PARAM_CLOCK_MODE:
        *value = DAQ_FE_WAITS ? 0.0f : 1.0f;
        return set ? PZ_ERR_READ_ONLY : PZ_ERR_OK;
    case PZ_PARAM_DAQ_LATE_COMMANDS:
        *value = (float)(cnt.late & 0xFFFFFFu);
        return set ? PZ_ERR_READ_ONLY : PZ_ERR_OK;
    case PZ_PARAM_DAQ_SAMPLES:
        *value = (float)(cnt.samples & 0xFFFFFFu);
        return set ? PZ_ERR_READ_ONLY : PZ_ERR_OK;
    default:
        return -1;
    }
}

#ifdef PZ_ROLE_DAQ
/* The DAQ image links with -Wl,--wrap=servo_fe_complete,--wrap=servo_fe_tick_missed: the
 * board's front-end interrupt reaches the DAQ while it streams and the servo is idle, the
 * servo otherwise (one role at a time on the one front end; servo.c is unchanged). */
void __real_servo_fe_complete(const fe_sample_t *s);
void __real_servo_fe_tick_missed(void);
void __wrap_servo_fe_complete(const fe_sample_t *s);
void __wrap_servo_fe_tick_missed(void);

void __wrap_servo_fe_complete(const fe_sample_t *s)
{
    if (streaming && servo_state() == SERVO_IDLE) daq_fe_complete(s);
    else __real_servo_fe_complete(s);
}

void __wrap_servo_fe_tick_missed(void)
{
    if (streaming && servo_state() == SERVO_IDLE) daq_fe_tick_missed();
    else __real_servo_fe_tick_missed();
}
#endif
