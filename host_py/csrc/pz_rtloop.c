/* The host's real-time loop (POSIX, host only). See pz_rtloop.h (host_py/csrc, beside pz_batch.c).
 *
 * Every static carries a pz_rt_ prefix: build_cffi.py compiles all sources as one unit.
 * No heap, no recursion; per period the work is bounded by the bytes that arrived (one
 * read of at most sizeof rx), one observer correct + predict (+ one predict per skipped
 * sample in real time), one controller step and one write. */
#ifndef _GNU_SOURCE
#define _GNU_SOURCE 1 /* clock_nanosleep, ppoll, mlockall, pthread scheduling */
#endif

#include "pz_rtloop.h"
#include "pz_drive.h"

#include <errno.h>
#include <fcntl.h>
#include <math.h>
#include <poll.h>
#include <pthread.h>
#include <sched.h>
#include <signal.h>
#include <string.h>
#include <sys/mman.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <time.h>
#include <unistd.h>

#include "pz/pz_laws.h"

#define PZ_RT_WAIT_SLICE 0.01 /* longest single poll: bounds the reaction to a stop request */

static double pz_rt_now(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + (double)ts.tv_nsec * 1e-9;
}

static double pz_rt_thread_cpu(void)
{
    struct timespec ts;
    if (clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts) != 0) return 0.0;
    return (double)ts.tv_sec + (double)ts.tv_nsec * 1e-9;
}

static struct timespec pz_rt_timespec(double s)
{
    struct timespec ts;
    if (s < 0.0) s = 0.0;
    ts.tv_sec = (time_t)s;
    ts.tv_nsec = (long)((s - (double)ts.tv_sec) * 1e9);
    if (ts.tv_nsec >= 1000000000L) {
        ts.tv_sec += 1;
        ts.tv_nsec -= 1000000000L;
    }
    return ts;
}

/* Sleep until the absolute CLOCK_MONOTONIC time t [s]. */
static void pz_rt_sleep_until(double t)
{
    struct timespec ts = pz_rt_timespec(t);
    while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, NULL) == EINTR) {
    }
}

/* ------------------------------------------------------------------ configuration */

void pz_rtloop_config_default(pz_rtloop_config_t *cfg)
{
    if (cfg == NULL) return;
    memset(cfg, 0, sizeof *cfg);
    cfg->fd = -1;
    cfg->clock = PZ_RTLOOP_LOCKSTEP;
    cfg->Ts = 1e-4;
    cfg->ctrl_kind = PZ_LAW_NONE;
    cfg->read_timeout = 1.0;
    cfg->first_read_timeout = 1.0;
    cfg->write_timeout = 1.0;
    cfg->ramp_steps = 20u;
    cfg->ramp_read_timeout = 0.2;
    cfg->tip_limit = 1e-3;
    cfg->charge_limit = 1e-4;
    cfg->current_limit = 1.6e-2;
    cfg->device_fault_bits = PZ_STATUS_WATCHDOG | PZ_STATUS_SENSOR_RANGE;
    cfg->ctrl_fault_mask = PZ_FAULT_MASK;
    cfg->stale_max = 100u;
    cfg->protocol_version = (uint8_t)PZ_PROTOCOL_VERSION;
}

static int pz_rt_positive(double v) { return isfinite(v) && v > 0.0; }

uint32_t pz_rtloop_init(pz_rtloop_t *loop, const pz_rtloop_config_t *cfg,
                        pz_rtloop_sample_t *ring_buf, uint32_t ring_capacity)
{
    if (loop == NULL) return PZ_FAULT_PARAM;
    memset(loop, 0, sizeof *loop);
    loop->res.exit_code = PZ_RTLOOP_EXIT_CONFIG;
    loop->res.reason = PZ_RTLOOP_R_BAD_CONFIG;
    if (cfg == NULL || ring_buf == NULL || ring_capacity < 2u ||
        (ring_capacity & (ring_capacity - 1u)) != 0u) {
        return PZ_FAULT_PARAM;
    }
    if (cfg->fd < 0 || (cfg->clock != PZ_RTLOOP_LOCKSTEP && cfg->clock != PZ_RTLOOP_REALTIME) ||
        !pz_rt_positive(cfg->Ts) || cfg->n_steps == 0u || cfg->ref == NULL ||
        cfg->obs == NULL || cfg->ctrl_kind < PZ_LAW_NONE ||
        (cfg->ctrl_kind != PZ_LAW_NONE &&
         (cfg->ctrl == NULL || !pz_law_known((uint32_t)cfg->ctrl_kind))) ||
        !pz_rt_positive(cfg->read_timeout) || !pz_rt_positive(cfg->first_read_timeout) ||
        !pz_rt_positive(cfg->write_timeout) ||
        !pz_rt_positive(cfg->ramp_read_timeout) || !pz_rt_positive(cfg->tip_limit) ||
        !pz_rt_positive(cfg->charge_limit) || !pz_rt_positive(cfg->current_limit) ||
        (cfg->drive != NULL &&
         (cfg->ctrl_kind != PZ_LAW_NONE || !pz_rt_positive(cfg->u_limit))) ||
        (cfg->filt_u != NULL &&
         (cfg->ctrl_kind == PZ_LAW_NONE || !pz_rt_positive(cfg->filt_limit))) ||
        (cfg->ilc != NULL && cfg->ctrl_kind == PZ_LAW_NONE)) {
        return PZ_FAULT_PARAM;
    }
    loop->cfg = *cfg;
    loop->ring = ring_buf;
    loop->ring_mask = ring_capacity - 1u;
    pz_frame_decoder_init(&loop->dec);
    loop->res.exit_code = PZ_RTLOOP_EXIT_OK;
    loop->res.reason = PZ_RTLOOP_R_COMPLETED;
    loop->res.ilc_frozen_k = UINT32_MAX;
    loop->ring_wait_s = 10.0;
    return PZ_OK;
}

/* ------------------------------------------------------------------ ring (SPSC) */

static void pz_rt_push(pz_rtloop_t *L, const pz_rtloop_sample_t *s)
{
    uint32_t head = L->ring_head; /* only this thread writes it */
    uint32_t tail = __atomic_load_n(&L->ring_tail, __ATOMIC_ACQUIRE);
    if (head - tail > L->ring_mask && L->cfg.clock == PZ_RTLOOP_LOCKSTEP &&
        L->ring_wait_s > 0.0) {
        /* lockstep: nothing is due on the wall clock, so a full ring waits for the
         * consumer instead of losing log rows on a loaded machine (bounded: 10 s for the
         * whole run, or a stop request; a consumer that never drains costs 10 s once) */
        const double t0 = pz_rt_now(), give_up = t0 + L->ring_wait_s;
        while (head - tail > L->ring_mask && pz_rt_now() < give_up &&
               __atomic_load_n(&L->stop_code, __ATOMIC_ACQUIRE) == 0) {
            pz_rt_sleep_until(pz_rt_now() + 1e-4);
            tail = __atomic_load_n(&L->ring_tail, __ATOMIC_ACQUIRE);
        }
        L->ring_wait_s -= pz_rt_now() - t0;
    }
    if (head - tail > L->ring_mask) { /* full: real time never waits for the consumer */
        __atomic_fetch_add(&L->ring_overruns, 1u, __ATOMIC_RELAXED);
        return;
    }
    L->ring[head & L->ring_mask] = *s;
    __atomic_store_n(&L->ring_head, head + 1u, __ATOMIC_RELEASE);
}

uint32_t pz_rtloop_drain(pz_rtloop_t *loop, pz_rtloop_sample_t *out, uint32_t max)
{
    if (loop == NULL || out == NULL || loop->ring == NULL) return 0u;
    uint32_t tail = loop->ring_tail; /* only the consumer writes it */
    uint32_t head = __atomic_load_n(&loop->ring_head, __ATOMIC_ACQUIRE);
    uint32_t n = head - tail;
    if (n > max) n = max;
    for (uint32_t i = 0; i < n; ++i) out[i] = loop->ring[(tail + i) & loop->ring_mask];
    __atomic_store_n(&loop->ring_tail, tail + n, __ATOMIC_RELEASE);
    return n;
}

uint32_t pz_rtloop_ring_overruns(const pz_rtloop_t *loop)
{
    return loop == NULL ? 0u : __atomic_load_n(&loop->ring_overruns, __ATOMIC_RELAXED);
}

uint32_t pz_rtloop_progress(const pz_rtloop_t *loop)
{
    return loop == NULL ? 0u : __atomic_load_n(&loop->progress, __ATOMIC_RELAXED);
}

void pz_rtloop_request_stop(pz_rtloop_t *loop, int exit_code)
{
    if (loop == NULL) return;
    __atomic_store_n(&loop->stop_code, exit_code != 0 ? exit_code : PZ_RTLOOP_EXIT_INTERRUPT,
                     __ATOMIC_RELEASE);
}

/* ------------------------------------------------------------------ link */

static void pz_rt_stop(pz_rtloop_t *L, int code, int reason, uint32_t k)
{
    L->res.exit_code = code;
    L->res.reason = reason;
    L->res.k = k;
}

static ssize_t pz_rt_write_once(const pz_rtloop_t *L, const uint8_t *b, size_t n)
{
    if (L->is_socket) return send(L->cfg.fd, b, n, MSG_NOSIGNAL);
    return write(L->cfg.fd, b, n);
}

/* Write all n bytes within write_timeout. 0, or -1 with errno set. */
static int pz_rt_write_all(pz_rtloop_t *L, const uint8_t *b, size_t n)
{
    double deadline = pz_rt_now() + L->cfg.write_timeout;
    size_t off = 0;
    while (off < n) {
        ssize_t w = pz_rt_write_once(L, b + off, n - off);
        if (w > 0) {
            off += (size_t)w;
            continue;
        }
        if (w < 0 && errno == EINTR) continue;
        if (w < 0 && (errno == EAGAIN || errno == EWOULDBLOCK)) {
            double rem = deadline - pz_rt_now();
            if (rem <= 0.0) {
                errno = ETIMEDOUT;
                return -1;
            }
            struct pollfd p = {L->cfg.fd, POLLOUT, 0};
            struct timespec ts = pz_rt_timespec(rem);
            (void)ppoll(&p, 1, &ts, NULL);
            continue;
        }
        if (w == 0) errno = EIO;
        return -1;
    }
    return 0;
}

static int pz_rt_send_frame(pz_rtloop_t *L, uint8_t id, uint16_t seq, const uint8_t *payload,
                            size_t len)
{
    uint8_t wire[PZ_FRAME_WIRE_MAX];
    size_t n = pz_frame_encode(id, seq, payload, len, wire, sizeof wire);
    if (n == 0u) {
        errno = EINVAL;
        return -1;
    }
    return pz_rt_write_all(L, wire, n);
}

static int pz_rt_send_command(pz_rtloop_t *L, uint32_t k, double u)
{
    pz_msg_voltage_command_t m;
    uint8_t payload[PZ_MSG_VOLTAGE_COMMAND_LEN];
    m.voltage = (float)u;
    size_t len = pz_msg_voltage_command_encode(&m, payload, sizeof payload);
    int rc = pz_rt_send_frame(L, PZ_MSG_VOLTAGE_COMMAND, (uint16_t)(k & 0xFFFFu), payload, len);
    if (rc == 0) L->res.commands++;
    return rc;
}

static int pz_rt_send_heartbeat(pz_rtloop_t *L)
{
    pz_msg_heartbeat_t m;
    uint8_t payload[PZ_MSG_HEARTBEAT_LEN];
    m.uptime = (uint32_t)((uint64_t)(pz_rt_now() * 1000.0) & 0xFFFFFFFFu);
    m.protocol_version = L->cfg.protocol_version;
    m.state = 0u;
    size_t len = pz_msg_heartbeat_encode(&m, payload, sizeof payload);
    L->hb_seq = (uint16_t)(L->hb_seq + 1u);
    return pz_rt_send_frame(L, PZ_MSG_HEARTBEAT, L->hb_seq, payload, len);
}

static void pz_rt_on_frame(pz_rtloop_t *L, const pz_frame_t *f, double t_rx)
{
    if (f->msg_id == PZ_MSG_MEASUREMENT) {
        pz_msg_measurement_t m;
        if (pz_msg_measurement_decode(&m, f->payload, f->len) != PZ_ERR_OK) return;
        L->res.measurements++;
        if (L->q_n == PZ_RTLOOP_MEAS_QUEUE) { /* full: the oldest goes */
            L->q_head = (L->q_head + 1u) % PZ_RTLOOP_MEAS_QUEUE;
            L->q_n--;
            L->res.queue_overflow++;
        }
        pz_rtloop_meas_t *e = &L->q[(L->q_head + L->q_n) % PZ_RTLOOP_MEAS_QUEUE];
        e->seq = f->seq;
        e->tip = (double)m.tip_displacement;
        e->charge = (double)m.charge;
        e->current = (double)m.current;
        e->amp_voltage = (double)m.amp_voltage;
        e->status = m.status;
        e->t_rx = t_rx;
        L->q_n++;
    } else if (f->msg_id == PZ_MSG_FAULT) {
        pz_msg_fault_t m;
        if (pz_msg_fault_decode(&m, f->payload, f->len) != PZ_ERR_OK) return;
        L->res.faults++;
        if (!L->fault_pending) {
            L->fault_pending = 1;
            L->fault = m;
        }
    } else {
        L->res.other++;
    }
}

/* One read after poll reported the fd readable. 1: bytes processed, 0: nothing (EAGAIN),
 * -1: link error (0 bytes from a readable fd is the peer's end of file). */
static int pz_rt_read_some(pz_rtloop_t *L)
{
    ssize_t n = read(L->cfg.fd, L->rx, sizeof L->rx);
    if (n > 0) {
        double t_rx = pz_rt_now();
        pz_frame_t frame;
        for (ssize_t i = 0; i < n; ++i) {
            if (pz_frame_decoder_feed(&L->dec, L->rx[i], &frame) == PZ_FRAME_READY) {
                pz_rt_on_frame(L, &frame, t_rx);
            }
        }
        return 1;
    }
    if (n < 0 && (errno == EAGAIN || errno == EWOULDBLOCK || errno == EINTR)) return 0;
    if (n == 0 && !L->is_socket) {
        /* a tty with VMIN = VTIME = 0 also returns 0 when empty: only a hang-up is an end
         * (on a socket, 0 bytes from a readable fd is always the peer's end of file) */
        struct pollfd p = {L->cfg.fd, POLLIN, 0};
        struct timespec zero = {0, 0};
        if (ppoll(&p, 1, &zero, NULL) >= 0 && !(p.revents & (POLLHUP | POLLERR | POLLNVAL))) {
            return 0;
        }
    }
    L->res.err_no = n < 0 ? errno : 0;
    return -1;
}

static int pz_rt_pop(pz_rtloop_t *L, pz_rtloop_meas_t *m)
{
    if (L->q_n == 0u) return 0;
    *m = L->q[L->q_head];
    L->q_head = (L->q_head + 1u) % PZ_RTLOOP_MEAS_QUEUE;
    L->q_n--;
    return 1;
}

/* Wait for a measurement until now + timeout. 1: got one; 0: timeout; -1: link error
 * (res.err_no); -2: stop requested (only when honour_stop); -3: the bench refused the
 * connection (a Fault BUSY frame: another client controls it). */
static int pz_rt_wait_meas(pz_rtloop_t *L, double timeout, pz_rtloop_meas_t *m,
                           int honour_stop)
{
    double deadline = pz_rt_now() + timeout;
    for (;;) {
        if (pz_rt_pop(L, m)) return 1;
        if (L->fault_pending && L->fault.code == PZ_ERR_BUSY) return -3;
        if (honour_stop && __atomic_load_n(&L->stop_code, __ATOMIC_ACQUIRE) != 0) return -2;
        double rem = deadline - pz_rt_now();
        if (rem <= 0.0) return 0;
        if (rem > PZ_RT_WAIT_SLICE) rem = PZ_RT_WAIT_SLICE;
        struct pollfd p = {L->cfg.fd, POLLIN, 0};
        struct timespec ts = pz_rt_timespec(rem);
        int r = ppoll(&p, 1, &ts, NULL);
        if (r < 0 && errno != EINTR) {
            L->res.err_no = errno;
            return -1;
        }
        if (r > 0 && pz_rt_read_some(L) < 0) return -1;
    }
}

/* Real time: if more samples are already there, act on the newest one. */
static int pz_rt_newest(pz_rtloop_t *L, pz_rtloop_meas_t *m)
{
    /* read only what poll reports: a tty with VMIN = VTIME = 0 (pyserial) returns 0
     * from read() when it is empty, which would look like an end of file */
    struct pollfd p = {L->cfg.fd, POLLIN, 0};
    struct timespec zero = {0, 0};
    if (ppoll(&p, 1, &zero, NULL) > 0 && pz_rt_read_some(L) < 0) return -1;
    pz_rtloop_meas_t later;
    while (pz_rt_pop(L, &later)) {
        L->res.missed++;
        *m = later;
    }
    return 0;
}

static void pz_rt_link_stop(pz_rtloop_t *L, int rc, uint32_t expect)
{
    if (rc == 0) {
        pz_rt_stop(L, PZ_RTLOOP_EXIT_LINK, PZ_RTLOOP_R_TIMEOUT, expect);
    } else if (rc == -3) { /* refused: a link error, as the Python loop reports it */
        L->fault_pending = 0;
        L->res.fault_code = L->fault.code;
        L->res.status = L->fault.status;
        L->res.detail = L->fault.detail;
        pz_rt_stop(L, PZ_RTLOOP_EXIT_LINK, PZ_RTLOOP_R_FAULT_FRAME, expect);
    } else if (rc == -2) {
        pz_rt_stop(L, __atomic_load_n(&L->stop_code, __ATOMIC_ACQUIRE), PZ_RTLOOP_R_STOP,
                   expect);
    } else {
        pz_rt_stop(L, PZ_RTLOOP_EXIT_LINK, PZ_RTLOOP_R_READ, expect);
    }
}

/* The measurement for sample `expect` (piezoctl.engines.runner's next_measurement). 0, or -1 with
 * res set to the stop. */
static int pz_rt_next(pz_rtloop_t *L, uint32_t expect, pz_rtloop_meas_t *m)
{
    const double timeout = expect == 0u ? L->cfg.first_read_timeout : L->cfg.read_timeout;
    for (;;) {
        int rc = pz_rt_wait_meas(L, timeout, m, 1);
        if (rc != 1) {
            pz_rt_link_stop(L, rc, expect);
            return -1;
        }
        uint16_t lag = (uint16_t)(m->seq - (uint16_t)(expect & 0xFFFFu));
        if (lag == 0u) {
            if (L->cfg.clock == PZ_RTLOOP_REALTIME && pz_rt_newest(L, m) < 0) {
                pz_rt_link_stop(L, -1, expect);
                return -1;
            }
            return 0;
        }
        if (lag >= 0x8000u) { /* older than expected: a stale duplicate, drop it */
            L->res.stale++;
            if (L->res.stale > L->cfg.stale_max) {
                pz_rt_stop(L, PZ_RTLOOP_EXIT_SENSOR, PZ_RTLOOP_R_STALE, expect);
                return -1;
            }
            continue;
        }
        if (L->cfg.clock == PZ_RTLOOP_LOCKSTEP) {
            L->res.seq_got = m->seq;
            L->res.seq_expected = expect & 0xFFFFu;
            pz_rt_stop(L, PZ_RTLOOP_EXIT_SENSOR, PZ_RTLOOP_R_GAP, expect);
            return -1;
        }
        L->res.missed += lag; /* real time: samples were lost; act on the newest one */
        if (pz_rt_newest(L, m) < 0) {
            pz_rt_link_stop(L, -1, expect);
            return -1;
        }
        return 0;
    }
}

/* The sample index with low 16 bits seq16 closest to near (host_loop._unwrap). */
static uint32_t pz_rt_unwrap(uint16_t seq16, uint32_t near)
{
    int64_t nr = (int64_t)near;
    int64_t cand = (nr - (nr & 0xFFFF)) + (int64_t)seq16;
    if (cand < nr - 0x8000) {
        cand += 0x10000;
    } else if (cand > nr + 0x8000) {
        cand -= 0x10000;
    }
    return cand < 0 ? 0u : (uint32_t)cand;
}

/* 0: the sample may be acted on; else res is set (host_loop.check_measurement). */
static int pz_rt_check(pz_rtloop_t *L, const pz_rtloop_meas_t *m, uint32_t k)
{
    const double v[3] = {m->tip, m->charge, m->current};
    const double lim[3] = {L->cfg.tip_limit, L->cfg.charge_limit, L->cfg.current_limit};
    for (int i = 0; i < 3; ++i) {
        if (!isfinite(v[i])) {
            L->res.channel = i;
            L->res.value = v[i];
            pz_rt_stop(L, PZ_RTLOOP_EXIT_SENSOR, PZ_RTLOOP_R_NONFINITE, k);
            return -1;
        }
    }
    for (int i = 0; i < 3; ++i) {
        if (fabs(v[i]) > lim[i]) {
            L->res.channel = i;
            L->res.value = v[i];
            L->res.limit = lim[i];
            pz_rt_stop(L, PZ_RTLOOP_EXIT_SENSOR, PZ_RTLOOP_R_RANGE, k);
            return -1;
        }
    }
    if ((m->status & L->cfg.device_fault_bits) != 0u) {
        L->res.status = m->status;
        pz_rt_stop(L, PZ_RTLOOP_EXIT_DEVICE, PZ_RTLOOP_R_DEVICE_STATUS, k);
        return -1;
    }
    return 0;
}

/* The law's step for sample k through the table (pz/pz_laws.h); an FF law gets row k of
 * rd, the learning's correction *cl (NULL: none) added to its r_f (in->r already has it). */
static uint32_t pz_rt_ctrl_step(const pz_rtloop_config_t *c, uint32_t k,
                                const pz_ctrl_input_t *in, const pz_real *cl,
                                pz_ctrl_output_t *out)
{
    pz_real ff[5];
    const pz_real *row = NULL;
    if (c->rd != NULL) {
        const double *rf = c->rd + 5u * (size_t)k;
        for (int i = 0; i < 5; ++i) ff[i] = (pz_real)rf[i];
        if (cl != NULL) ff[0] = ff[0] + *cl;
        row = ff;
    }
    return pz_law_step((uint32_t)c->ctrl_kind, c->ctrl, in, row, out);
}

/* Bring the amplifier to 0 V in ramp_steps periods (host_loop._ramp_to_zero). */
static void pz_rt_ramp(pz_rtloop_t *L, uint32_t k, double u)
{
    uint32_t steps = L->cfg.ramp_steps;
    double t0 = pz_rt_now();
    L->res.ramped = 0;
    for (uint32_t i = 1; i <= steps; ++i) {
        double v = u * (1.0 - (double)i / (double)steps);
        if (pz_rt_send_command(L, k + i - 1u, v) != 0) {
            L->res.ramp_err_no = errno;
            return;
        }
        if (L->cfg.clock == PZ_RTLOOP_LOCKSTEP) {
            pz_rtloop_meas_t m;
            if (pz_rt_wait_meas(L, L->cfg.ramp_read_timeout, &m, 0) < 0) {
                L->res.ramp_err_no = L->res.err_no;
                return;
            }
        } else {
            pz_rt_sleep_until(t0 + (double)i * L->cfg.Ts);
        }
    }
    L->res.ramped = 1;
}

static void pz_rt_sched_enter(pz_rtloop_t *L, int *restore)
{
    *restore = 0;
    if (L->cfg.rt_priority > 0) {
        struct sched_param sp;
        memset(&sp, 0, sizeof sp);
        sp.sched_priority = L->cfg.rt_priority;
        int e = pthread_setschedparam(pthread_self(), SCHED_FIFO, &sp);
        L->res.sched_err_no = e;
        *restore = e == 0;
    }
    if (L->cfg.lock_memory) {
#ifdef MCL_ONFAULT
        int flags = MCL_CURRENT | MCL_FUTURE | MCL_ONFAULT; /* what is resident stays */
#else
        int flags = MCL_CURRENT | MCL_FUTURE;
#endif
        if (mlockall(flags) == 0) {
            L->res.memory_locked = 1;
        } else {
            L->res.mlock_err_no = errno;
        }
    }
    int policy = 0;
    struct sched_param cur;
    memset(&cur, 0, sizeof cur);
    if (pthread_getschedparam(pthread_self(), &policy, &cur) == 0) {
        L->res.sched_policy = policy;
        L->res.sched_priority = cur.sched_priority;
    }
}

static void pz_rt_sched_leave(pz_rtloop_t *L, int restore)
{
    if (L->res.memory_locked) (void)munlockall();
    if (restore) {
        struct sched_param sp;
        memset(&sp, 0, sizeof sp);
        (void)pthread_setschedparam(pthread_self(), SCHED_OTHER, &sp);
    }
}

/* ------------------------------------------------------------------ the loop */

int pz_rtloop_run(pz_rtloop_t *loop)
{
    if (loop == NULL) return PZ_RTLOOP_EXIT_CONFIG;
    pz_rtloop_t *L = loop;
    if (L->ring == NULL) return L->res.exit_code = PZ_RTLOOP_EXIT_CONFIG;
    const pz_rtloop_config_t *c = &L->cfg;
    const double Ts = c->Ts;
    const int realtime = c->clock == PZ_RTLOOP_REALTIME;
    int restore = 0;
    struct stat st;
    L->is_socket = fstat(c->fd, &st) == 0 && S_ISSOCK(st.st_mode);
    int fl = fcntl(c->fd, F_GETFL);
    if (fl >= 0 && !(fl & O_NONBLOCK)) (void)fcntl(c->fd, F_SETFL, fl | O_NONBLOCK);
    /* signals go to the other threads (Python handles them in its main thread) */
    sigset_t all, old_mask;
    sigfillset(&all);
    pthread_sigmask(SIG_BLOCK, &all, &old_mask);
    pz_rt_sched_enter(L, &restore);
    double cpu0 = pz_rt_thread_cpu();
    L->t_start = pz_rt_now();

    uint32_t k = 0;
    double u_last = 0.0;
    uint32_t ilc_held = 0u; /* the learning: the last sample's output saturated */
    pz_real cl = (pz_real)0;
    double T0 = 0.0; /* real time: schedule anchor, sample k is due at T0 + k Ts */
    int anchored = 0;
    pz_rtloop_meas_t m;
    pz_observer_meas_t om;
    pz_observer_output_t est;
    pz_ctrl_input_t in;
    pz_ctrl_output_t out;
    pz_rtloop_sample_t s;
    memset(&s, 0, sizeof s);

    if (pz_rt_send_heartbeat(L) != 0) {
        L->res.err_no = errno;
        pz_rt_stop(L, PZ_RTLOOP_EXIT_LINK, PZ_RTLOOP_R_WRITE, 0u);
        goto stop;
    }
    if (pz_rt_next(L, 0u, &m) != 0) goto stop;
    while (k < c->n_steps) {
        int sc = __atomic_load_n(&L->stop_code, __ATOMIC_ACQUIRE);
        if (sc != 0) {
            pz_rt_stop(L, sc, PZ_RTLOOP_R_STOP, k);
            goto stop;
        }
        if (L->fault_pending) {
            L->fault_pending = 0;
            L->res.fault_code = L->fault.code;
            L->res.status = L->fault.status;
            L->res.detail = L->fault.detail;
            pz_rt_stop(L, PZ_RTLOOP_EXIT_DEVICE, PZ_RTLOOP_R_FAULT_FRAME, k);
            goto stop;
        }
        uint32_t gap = 0;
        if (realtime) {
            uint32_t kk = pz_rt_unwrap(m.seq, k);
            if (kk > k) {
                if (kk >= c->n_steps) break;
                gap = kk - k;
                /* gap rule: the amplifier held u_last over the missed periods */
                for (uint32_t g = 0; g < gap; ++g) (void)pz_observer_predict(c->obs, (pz_real)u_last);
                /* the learning keeps in phase: a skipped sample teaches nothing */
                for (uint32_t g = k; c->ilc != NULL && g < kk; ++g) {
                    if (g >= c->ilc_from) (void)pz_ilc_step(c->ilc, (pz_real)0, 1u, &cl);
                }
                k = kk;
            }
            if (!anchored) {
                T0 = m.t_rx - (double)k * Ts;
                anchored = 1;
            }
        }
        if (pz_rt_check(L, &m, k) != 0) goto stop;
        const double t = (double)k * Ts;
        const double r = c->ref[k];
        om.y[0] = (pz_real)m.tip;
        om.y[1] = (pz_real)m.charge;
        om.y[2] = (pz_real)m.current;
        (void)pz_observer_correct(c->obs, &om, &est);
        for (int i = 0; i < 4; ++i) in.x[i] = est.x[i];
        in.r = (pz_real)r;
        cl = (pz_real)0;
        const int learn = c->ilc != NULL && k >= c->ilc_from;
        if (learn) {
            const pz_real e = (pz_real)r - (pz_real)m.tip;
            (void)pz_ilc_step(c->ilc, e, ilc_held, &cl);
            in.r = in.r + cl;
        }
        (void)pz_rt_ctrl_step(c, k, &in, learn ? &cl : NULL, &out);
        if (c->filt_u != NULL) pz_filter_stage(c->filt_u, c->filt_limit, &out);
        if (c->ilc != NULL) {
            ilc_held = (out.status & PZ_STATUS_SATURATED) != 0u;
            if (c->ilc->frozen != 0u && L->res.ilc_frozen_k == UINT32_MAX) L->res.ilc_frozen_k = k;
        }
        if ((out.status & c->ctrl_fault_mask) != 0u) {
            L->res.status = out.status;
            pz_rt_stop(L, PZ_RTLOOP_EXIT_DEVICE, PZ_RTLOOP_R_CTRL_FAULT, k);
            goto stop;
        }
        double u = (double)out.u;
        double u_unsat = (double)out.u_unsat;
        if (c->drive != NULL) {
            u_unsat = c->drive[k];
            u = pz_drive_command(u_unsat, c->u_limit);
        }
        if (pz_rt_send_command(L, k, u) != 0) {
            L->res.err_no = errno;
            pz_rt_stop(L, PZ_RTLOOP_EXIT_LINK, PZ_RTLOOP_R_WRITE, k);
            goto stop;
        }
        const double t_sent = pz_rt_now();
        /* lockstep: the bench applies command k over [k, k+1); real time: from the next
         * period boundary, so [k, k+1) still had the previous command */
        (void)pz_observer_predict(c->obs, (pz_real)(realtime ? u_last : u));
        u_last = u;
        s.t = t;
        s.r = r;
        s.y = m.tip;
        s.u = u;
        s.u_unsat = u_unsat;
        for (int i = 0; i < 4; ++i) s.x[i] = (double)est.x[i];
        s.s = (double)out.s;
        s.z = (double)out.z;
        s.fhat = (double)out.fhat;
        s.status = out.status;
        s.t_wall = m.t_rx - L->t_start;
        s.latency = t_sent - m.t_rx;
        s.k = k;
        s.gap = gap;
        s.overrun = realtime && t_sent > T0 + (double)(k + 1u) * Ts;
        L->res.overruns += s.overrun;
        pz_rt_push(L, &s);
        k++;
        L->res.steps = k;
        __atomic_store_n(&L->progress, k, __ATOMIC_RELAXED);
        if (k < c->n_steps && pz_rt_next(L, k, &m) != 0) goto stop;
    }
    pz_rt_stop(L, PZ_RTLOOP_EXIT_OK, PZ_RTLOOP_R_COMPLETED, c->n_steps);
stop:
    if (L->res.exit_code != PZ_RTLOOP_EXIT_OK && c->ilc != NULL) {
        (void)pz_ilc_freeze(c->ilc, PZ_ILC_FROZEN_CALLER);
        if (L->res.ilc_frozen_k == UINT32_MAX) L->res.ilc_frozen_k = L->res.k;
    }
    if (L->res.exit_code != PZ_RTLOOP_EXIT_OK) pz_rt_ramp(L, L->res.k, u_last);
    {
        const pz_frame_counters_t *fc = &L->dec.counters;
        L->res.dropped = fc->bad_crc + fc->bad_length + fc->overlong + fc->garbage +
                         fc->unknown_msg;
    }
    L->res.cpu_s = pz_rt_thread_cpu() - cpu0;
    L->res.wall_s = pz_rt_now() - L->t_start;
    pz_rt_sched_leave(L, restore);
    if (fl >= 0 && !(fl & O_NONBLOCK)) (void)fcntl(c->fd, F_SETFL, fl);
    pthread_sigmask(SIG_SETMASK, &old_mask, NULL);
    return L->res.exit_code;
}
