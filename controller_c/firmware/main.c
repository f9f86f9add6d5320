/* piezoctl firmware: observer + ICSMC (+ MRC estimator) at a fixed rate in the SysTick ISR,
 * protocol v1 (docs/protocol.md) on the UART. See docs/firmware.md.
 *
 * SysTick ISR, each period (PZ_RATE_HZ):
 *   - a new ControlRequest seq k (tip, charge, current, r): pz_observer_correct ->
 *     pz_icsmc_step(x+_k, r) -> output u_k -> pz_observer_predict(u_k) -> ControlOutput
 *     seq k (u, status, tick). All float32, the timing convention of pz_observer.h.
 *   - a new StateCommand seq k (x, r): pz_icsmc_step only (the host estimated x), same
 *     reply. Mixing the two is allowed but the observer is not updated by StateCommand.
 *   - no request for wd_periods periods in a row (WATCHDOG_MS, default
 *     PZ_WATCHDOG_DEFAULT_MS): output 0 V, one ControlOutput (seq of the last request,
 *     u = 0, PZ_STATUS_WATCHDOG) and one Fault WATCHDOG (detail = periods); the next
 *     request resets controller and observer first and carries PZ_STATUS_RESYNC. The
 *     firmware boots in that tripped state (0 V until the first request), without a Fault.
 * Between requests the last command is held (zero-order hold).
 *
 * Main loop: bytes in/out (link_poll) and the service messages (this file, service()):
 *   Heartbeat -> Heartbeat (uptime ms, version, state 1 idle / 2 running / 3 faulted);
 *                another protocol version -> Fault VERSION_MISMATCH.
 *   ParamGet / ParamSet (target firmware or broadcast) -> ParamValue, request's seq:
 *     WATCHDOG_MS rw 1..1000; VOLTAGE_LIMIT rw (0, 80] V, an output clamp after the
 *     controller; SAMPLE_RATE, PROTOCOL_VERSION, NODE_ID read-only;
 *     FW_CTRL_<MEMBER>: a named member of a staged pz_icsmc_params_t, FW_PARAM_CTRL_COMMIT;
 *     FW_OBS_<MEMBER>: the same for pz_observer_params_t, FW_PARAM_OBS_COMMIT
 *     (fw_param_ids.h, generated from the headers; docs/firmware.md "Parameters").
 *   any other valid message -> Fault UNKNOWN_MSG (detail = msg id); a Fault is ignored.
 * Built with PZ_ROLE_DAQ (piezoctl_daq.elf) the image is also the host loop's bench: daq.c
 * takes VoltageCommand, the DAQ's parameters and the front end's samples (daq.h). */
#include <stddef.h>
#include <stdint.h>
#include <string.h>

#include "board/board.h"
#ifdef PZ_ROLE_DAQ
#include "daq.h"
#endif
#include "fw_params.h"
#include "link.h"
#include "params_gen.h"
#include "pz/pz_icsmc.h"
#include "pz/pz_observer.h"
#include "pz/pz_protocol.h"
#ifdef PZ_HAVE_PROFILE
#include "profile_gen.h" /* the board's first power-on limits (tools/board_profile.py) */
#endif
#include "servo.h"
#include "wave.h"

#ifndef PZ_RATE_HZ
#define PZ_RATE_HZ 10000u
#endif
#ifndef PZ_WATCHDOG_MS
#define PZ_WATCHDOG_MS PZ_WATCHDOG_DEFAULT_MS
#endif
#if (PZ_RATE_HZ % 1000u) != 0u
#error "PZ_RATE_HZ must be a multiple of 1000 (uptime in ms)"
#endif
#if !PZ_GEN_HAVE_OBSERVER
#error "params_gen.h has no observer (gen_params.py --no-observer): the firmware needs one"
#endif

#ifndef PZ_IDLE_SPINS
#define PZ_IDLE_SPINS 16u /* empty polls before board_idle(); see board.h */
#endif

pz_icsmc_t fw_ctl;
pz_observer_t fw_obs;
static volatile uint32_t tick;
static volatile uint32_t uptime_ms;
static uint32_t ms_sub;
static uint32_t missed;
static volatile uint32_t tripped = 1; /* start tripped: 0 V until the first request */
static uint16_t last_seq;
static uint16_t fault_seq;
static volatile uint32_t wd_ms = PZ_WATCHDOG_MS;
static volatile uint32_t wd_periods = (PZ_WATCHDOG_MS * PZ_RATE_HZ + 999u) / 1000u;
#ifdef PZ_HAVE_PROFILE
volatile float fw_u_lim = PZ_PROFILE_VOLTAGE_LIMIT;
#else
volatile float fw_u_lim = 80.0f;
#endif
static volatile uint32_t latched_fault; /* controller or observer rejected params at init */

static void send_fault_isr(uint8_t code, uint16_t status, uint32_t detail)
{
    pz_msg_fault_t f = {code, status, detail};
    uint8_t pl[PZ_MSG_FAULT_LEN];
    (void)pz_msg_fault_encode(&f, pl, sizeof pl);
    fault_seq = (uint16_t)(fault_seq + 1u);
    (void)link_send_isr(PZ_MSG_FAULT, fault_seq, pl, sizeof pl);
}

static void send_output_isr(uint16_t seq, float u, uint16_t status, uint32_t t)
{
    pz_msg_control_output_t m = {u, status, t};
    uint8_t pl[PZ_MSG_CONTROL_OUTPUT_LEN];
    (void)pz_msg_control_output_encode(&m, pl, sizeof pl);
    (void)link_send_isr(PZ_MSG_CONTROL_OUTPUT, seq, pl, sizeof pl);
}

void SysTick_Handler(void)
{
    const uint32_t t = tick + 1u;
    tick = t;
    if (++ms_sub >= PZ_RATE_HZ / 1000u) {
        ms_sub = 0;
        uptime_ms = uptime_ms + 1u;
    }
    link_request_t req;
    if (link_take_request(&req)) {
        uint32_t fw = 0;
        if (tripped) {
            pz_icsmc_reset(&fw_ctl);
            (void)pz_observer_reset(&fw_obs, NULL);
            tripped = 0;
            fw |= PZ_STATUS_RESYNC;
        }
        missed = 0;
        last_seq = req.seq;
        pz_icsmc_input_t in;
        uint32_t st_obs = 0;
        if (req.kind == LINK_REQ_CONTROL) {
            const pz_observer_meas_t m = {{req.v[0], req.v[1], req.v[2]}};
            pz_observer_output_t o;
            st_obs = pz_observer_correct(&fw_obs, &m, &o);
            for (int i = 0; i < 4; ++i) in.x[i] = o.x[i];
            in.r = req.v[3];
        } else {
            for (int i = 0; i < 4; ++i) in.x[i] = req.v[i];
            in.r = req.v[4];
        }
        pz_icsmc_output_t out;
        const uint32_t st = pz_icsmc_step(&fw_ctl, &in, &out);
        const float u = servo_clamp_output((float)out.u, fw_u_lim, &fw);
        board_output_set(u);
        if (req.kind == LINK_REQ_CONTROL) st_obs |= pz_observer_predict(&fw_obs, (pz_real)u);
        if (link_take_error_flag()) fw |= PZ_STATUS_LINK_ERR;
        send_output_isr(req.seq, u, (uint16_t)(((st | st_obs) & 0x0FFFu) | fw), t);
    } else if (!tripped && ++missed >= wd_periods) {
        tripped = 1;
        board_output_set(0.0f);
        send_output_isr(last_seq, 0.0f, (uint16_t)PZ_STATUS_WATCHDOG, t);
        send_fault_isr((uint8_t)PZ_ERR_WATCHDOG, (uint16_t)PZ_STATUS_WATCHDOG, missed);
    }
}

/* ---- service messages (main loop) ------------------------------------------------------ */

static pz_icsmc_params_t staged_ctl;
static pz_observer_params_t staged_obs;
static uint16_t hb_seq, svc_fault_seq;

static void send_fault_main(uint8_t code, uint32_t detail)
{
    pz_msg_fault_t f = {code, (uint16_t)(tripped ? PZ_STATUS_WATCHDOG : 0u), detail};
    uint8_t pl[PZ_MSG_FAULT_LEN];
    (void)pz_msg_fault_encode(&f, pl, sizeof pl);
    svc_fault_seq = (uint16_t)(svc_fault_seq + 1u);
    (void)link_send_main(PZ_MSG_FAULT, svc_fault_seq, pl, sizeof pl);
}

/* A word of a named member of the staged struct at base (fw_params.h, generated from the
 * headers: the member is found by its id range and offsetof, never as "word i of the
 * struct"): get (set == 0) or set. Returns PZ_ERR_*. */
static int member_access(void *base, uint16_t id, int set, float *value)
{
    const fw_param_entry_t *e = 0;
    for (uint32_t i = 0; i < FW_PARAM_MEMBERS_N && e == 0; ++i) {
        const fw_param_entry_t *m = &fw_param_members[i];
        if ((uint16_t)(id - m->id) < m->words) e = m;
    }
    if (e == 0) return PZ_ERR_BAD_PARAM; /* not reached: the ids of a struct are contiguous */
    uint8_t *p = (uint8_t *)base + e->offset + 4u * (uint16_t)(id - e->id);
    if (!set) {
        if (e->is_int) {
            uint32_t w;
            memcpy(&w, p, 4);
            *value = (float)w;
        } else {
            memcpy(value, p, 4);
        }
        return PZ_ERR_OK;
    }
    const float v = *value;
    if (e->is_int) {
        if (!(v >= 0.0f && v <= 16777216.0f) || (float)(uint32_t)v != v) return PZ_ERR_BAD_PARAM;
        const uint32_t w = (uint32_t)v;
        memcpy(p, &w, 4);
    } else {
        memcpy(p, &v, 4); /* inf allowed (e_rc); NaN rejected at commit */
    }
    return PZ_ERR_OK;
}
/* Apply the staged parameters: output 0 V and trip, so the next request resets both. */
static int commit(int which, int set, float *value)
{
    if (!set) {
        *value = (float)latched_fault;
        return PZ_ERR_OK;
    }
    if (*value == 0.0f) { /* reload the build-time defaults into the staging copy */
        if (which == 0) staged_ctl = pz_default_params;
        else staged_obs = pz_default_observer_params;
        return PZ_ERR_OK;
    }
    if (*value != 1.0f) return PZ_ERR_BAD_PARAM;
    if (which == 0 ? pz_icsmc_check_params(&staged_ctl) != PZ_OK
                   : pz_observer_check_params(&staged_obs) != PZ_OK)
        return PZ_ERR_BAD_PARAM;
    board_irq_disable();
    tripped = 1;
    board_output_set(0.0f);
    if (which == 0) (void)pz_icsmc_init(&fw_ctl, &staged_ctl);
    else (void)pz_observer_init(&fw_obs, &staged_obs);
    board_irq_enable();
    return PZ_ERR_OK;
}

static int param(uint16_t id, int set, float *value)
{
    float v = set ? *value : 0.0f;
#ifdef PZ_ROLE_DAQ
    const int daq_res = daq_param(id, set, value); /* the DAQ role's WATCHDOG_MS, CLOCK_MODE */
    if (daq_res >= 0) return daq_res;
#endif
    int res = servo_param(id, set, value);
    if (res >= 0) return res;
    res = PZ_ERR_OK;
    switch (id) {
    case PZ_PARAM_WATCHDOG_MS:
        if (set) {
            if (!(v >= 1.0f && v <= 1000.0f)) return PZ_ERR_BAD_PARAM;
            const uint32_t ms = (uint32_t)(v + 0.5f);
            wd_ms = ms;
            wd_periods = (ms * PZ_RATE_HZ + 999u) / 1000u;
        }
        *value = (float)wd_ms;
        return PZ_ERR_OK;
    case PZ_PARAM_VOLTAGE_LIMIT:
        if (set) {
            if (!(v > 0.0f && v <= (float)PZ_U_ABS_MAX)) {
                *value = fw_u_lim;
                return PZ_ERR_BAD_PARAM;
            }
            fw_u_lim = v;
        }
        *value = fw_u_lim;
        return PZ_ERR_OK;
    case PZ_PARAM_SAMPLE_RATE:
        res = set ? PZ_ERR_READ_ONLY : PZ_ERR_OK;
        *value = (float)PZ_RATE_HZ;
        return res;
    case PZ_PARAM_PROTOCOL_VERSION:
        res = set ? PZ_ERR_READ_ONLY : PZ_ERR_OK;
        *value = (float)PZ_PROTOCOL_VERSION;
        return res;
    case PZ_PARAM_NODE_ID:
        res = set ? PZ_ERR_READ_ONLY : PZ_ERR_OK;
        *value = (float)PZ_NODE_FIRMWARE;
        return res;
    case FW_PARAM_CTRL_COMMIT:
        return commit(0, set, value);
    case FW_PARAM_OBS_COMMIT:
        return commit(1, set, value);
    default:
        break;
    }
    if (id >= FW_PARAM_CTRL_WORD && id < FW_PARAM_CTRL_WORD + FW_CTRL_N)
        return member_access(&staged_ctl, id, set, value);
    if (id >= FW_PARAM_OBS_WORD && id < FW_PARAM_OBS_WORD + FW_OBS_N)
        return member_access(&staged_obs, id, set, value);
    *value = 0.0f;
    return PZ_ERR_BAD_PARAM;
}

/* WaveTable (write, answered with the read-back) / WaveTableRead (answered with WaveTable).
 * Writes are refused (Fault BAD_PARAM, detail = index) unless the servo is idle. */
static void wave_table_msg(const pz_frame_t *f)
{
    uint32_t index, count;
    pz_msg_wave_table_t t;
    if (f->msg_id == PZ_MSG_WAVE_TABLE) {
        if (pz_msg_wave_table_decode(&t, f->payload, f->len) != PZ_ERR_OK) return;
        index = t.index;
        count = t.count;
    } else {
        pz_msg_wave_table_read_t r;
        if (pz_msg_wave_table_read_decode(&r, f->payload, f->len) != PZ_ERR_OK) return;
        index = r.index;
        count = r.count;
    }
    const uint32_t st = servo_state();
    uint32_t cap;
    float *const tab = servo_table(&cap); /* WAVE_TABLE_SEL: the wave's or the feedforward's */
    if (count < 1u || count > 12u || index + count > cap ||
        (f->msg_id == PZ_MSG_WAVE_TABLE && st != SERVO_IDLE && st != SERVO_FAULT)) {
        send_fault_main((uint8_t)PZ_ERR_BAD_PARAM, index);
        return;
    }
    float *v[12] = {&t.v0, &t.v1, &t.v2, &t.v3, &t.v4, &t.v5,
                    &t.v6, &t.v7, &t.v8, &t.v9, &t.v10, &t.v11};
    if (f->msg_id == PZ_MSG_WAVE_TABLE) {
        for (uint32_t i = 0; i < count; ++i) tab[index + i] = *v[i];
    }
    t.index = (uint16_t)index;
    t.count = (uint8_t)count;
    for (uint32_t i = 0; i < 12u; ++i) *v[i] = i < count ? tab[index + i] : 0.0f;
    uint8_t pl[PZ_MSG_WAVE_TABLE_LEN];
    (void)pz_msg_wave_table_encode(&t, pl, sizeof pl);
    (void)link_send_main(PZ_MSG_WAVE_TABLE, f->seq, pl, sizeof pl);
}

static void service(const pz_frame_t *f)
{
#ifdef PZ_ROLE_DAQ
    if (daq_service(f)) return; /* VoltageCommand */
#endif
    switch (f->msg_id) {
    case PZ_MSG_HEARTBEAT: {
        pz_msg_heartbeat_t hb;
        if (pz_msg_heartbeat_decode(&hb, f->payload, f->len) != PZ_ERR_OK) return;
        if (hb.protocol_version != PZ_PROTOCOL_VERSION) {
            send_fault_main((uint8_t)PZ_ERR_VERSION_MISMATCH, hb.protocol_version);
            return;
        }
        const uint32_t sv = servo_state();
#ifdef PZ_ROLE_DAQ
        const uint8_t node_state = (uint8_t)(sv == SERVO_IDLE ? daq_node_state() : 2u);
#else
        const uint8_t node_state =
            (uint8_t)(latched_fault || sv == SERVO_FAULT
                          ? 3u
                          : ((sv == SERVO_RUNNING || sv == SERVO_RAMP || !tripped) ? 2u : 1u));
#endif
        const pz_msg_heartbeat_t me = {uptime_ms, (uint8_t)PZ_PROTOCOL_VERSION, node_state};
        uint8_t pl[PZ_MSG_HEARTBEAT_LEN];
        (void)pz_msg_heartbeat_encode(&me, pl, sizeof pl);
        hb_seq = (uint16_t)(hb_seq + 1u);
        (void)link_send_main(PZ_MSG_HEARTBEAT, hb_seq, pl, sizeof pl);
#ifdef PZ_ROLE_DAQ
        daq_heartbeat(); /* the first one starts the sample clock: Measurement 0 follows */
#endif
        return;
    }
    case PZ_MSG_PARAM_GET:
    case PZ_MSG_PARAM_SET: {
        uint8_t target;
        uint16_t id;
        float value = 0.0f;
        int set = f->msg_id == PZ_MSG_PARAM_SET;
        if (set) {
            pz_msg_param_set_t m;
            if (pz_msg_param_set_decode(&m, f->payload, f->len) != PZ_ERR_OK) return;
            target = m.target;
            id = m.param;
            value = m.value;
        } else {
            pz_msg_param_get_t m;
            if (pz_msg_param_get_decode(&m, f->payload, f->len) != PZ_ERR_OK) return;
            target = m.target;
            id = m.param;
        }
#ifdef PZ_ROLE_DAQ
        if (!daq_takes_target(target)) return;
#else
        if (target != PZ_NODE_FIRMWARE && target != PZ_NODE_BROADCAST) return;
#endif
        const int res = param(id, set, &value);
        const pz_msg_param_value_t pv = {id, value, (uint8_t)res};
        uint8_t pl[PZ_MSG_PARAM_VALUE_LEN];
        (void)pz_msg_param_value_encode(&pv, pl, sizeof pl);
        (void)link_send_main(PZ_MSG_PARAM_VALUE, f->seq, pl, sizeof pl);
        return;
    }
    case PZ_MSG_WAVE_TABLE:
    case PZ_MSG_WAVE_TABLE_READ:
        wave_table_msg(f);
        return;
    case PZ_MSG_FAULT:
        return;
    default:
        send_fault_main((uint8_t)PZ_ERR_UNKNOWN_MSG, f->msg_id);
        return;
    }
}

int main(void)
{
    board_init(); /* output at 0 V */
    link_init(service);
    servo_init(PZ_RATE_HZ);
#ifdef PZ_ROLE_DAQ
    daq_init(PZ_RATE_HZ);
#endif
#ifdef PZ_HAVE_PROFILE
    { /* first power-on: the servo's current plausibility limit and ramp, the watchdog */
        float v = PZ_PROFILE_CURRENT_LIMIT;
        (void)servo_param(PZ_PARAM_LIMIT_CURRENT, 1, &v);
        v = PZ_PROFILE_SLEW_V_PER_S;
        (void)servo_param(PZ_PARAM_SERVO_RAMP_V_PER_S, 1, &v);
        v = (float)PZ_PROFILE_WATCHDOG_MS;
        (void)param(PZ_PARAM_WATCHDOG_MS, 1, &v);
#ifdef PZ_ROLE_DAQ
        daq_set_limits(PZ_PROFILE_SLEW_V_PER_S, PZ_PROFILE_CURRENT_LIMIT);
#endif
    }
#endif
    staged_ctl = pz_default_params;
    staged_obs = pz_default_observer_params;
    if (pz_icsmc_init(&fw_ctl, &pz_default_params) != PZ_OK) latched_fault |= 1u;
    if (pz_observer_init(&fw_obs, &pz_default_observer_params) != PZ_OK) latched_fault |= 2u;
    /* Invalid generated parameters still start the loop: the controller then answers
     * every request with PZ_FAULT_PARAM and 0 V, and valid ones can be uploaded. */
    if (board_systick_start(PZ_RATE_HZ) != 0) {
        for (;;) {
        }
    }
    uint32_t idle = 0;
    for (;;) {
#ifdef PZ_ROLE_DAQ
        const int busy = link_poll() | servo_poll() | daq_poll();
#else
        const int busy = link_poll() | servo_poll();
#endif
        if (busy) {
            idle = 0;
        } else if (++idle >= PZ_IDLE_SPINS) {
            board_idle();
        }
    }
}
