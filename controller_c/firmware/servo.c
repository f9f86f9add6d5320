/* The servo, see servo.h. */
#include "servo.h"

#include <math.h>
#include <string.h>

#include "board/board.h"
#include "link.h"
#include "pz/pz_filter.h"
#include "pz/pz_ilc.h"
#include "pz/pz_protocol.h"
#include "recorder.h"
#include "wave.h"

static volatile uint32_t state = SERVO_IDLE;
static volatile uint32_t fault_code, last_cmd, samples;
static uint32_t rate;
static uint32_t fe_missed, host_silent, host_flag;
static float ramp_u, ramp_step;
static uint16_t fault_seq;

/* configuration (main loop writes while idle; the ISR reads) */
static volatile uint32_t fe_wd_periods = 2u, host_policy, host_timeout_ms = 100u, host_periods;
static volatile float lim_tip, lim_charge, lim_current, ramp_rate = 100.0f;

/* The learning feedforward (docs/learning.md): its parameters (main loop, while idle), the
 * instance (initialised at each arm: a new run learns from zero) and the cos / sin table
 * of the period (computed at the arm, in double, rounded to float: as the host's twin). */
static pz_ilc_params_t ilc_p = {.limit = 1e-5f, .grow = 2.0f, .n = 1000u, .periods = 20u};
static pz_ilc_t fw_ilc;
static float ilc_cs[PZ_ILC_TABLE(ILC_N_MAX)] __attribute__((section(".ccm.ilc_cs")));
static uint32_t ilc_enable, ilc_start, ilc_sel, ilc_index, ilc_on, ilc_held;
/* The table a run starts from (a saved table, `learning.table`): its harmonics, uploaded
 * through WaveTable with WAVE_TABLE_SEL 2 (a_0..a_HMAX, then b_0..b_HMAX, read back; all
 * 0: learn from zero) and set into the instance at each arm, as pz_ilc_load sets them. */
#define ILC_AB_N (2u * (PZ_ILC_HARM_MAX + 1u))
static float ilc_ab[ILC_AB_N];

/* The reference feedforward (FF_ENABLE: the law FW_LAW with its model inverse, icsmc_ff):
 * the host's table of rows {r_f and its derivatives 1..4}, one a sample; after row
 * FF_N - 1 it plays on from row FF_LOOP (the lead-in, then one period forever). The
 * nominal model is FF_MODEL_*; the inverse's coefficients are set up at each arm. */
#ifdef FF_IN_CCM /* STM32F407: in the CCM next to the learning's table (SRAM: the recorder) */
static float ff_tab[FF_N_MAX * 5u] __attribute__((section(".ccm.ff_tab")));
#else
static float ff_tab[FF_N_MAX * 5u];
#endif
static pz_ff_model_t ff_model;
static uint32_t ff_enable, ff_n = 1u, ff_loop, ff_on, ff_k, table_sel;

/* The filter stage on the law's command (FILT_*, docs/frf.md): the sections (main loop,
 * while idle), the chain (initialised, state zeroed, at each arm), its clip FILT_LIMIT. */
static pz_filter_params_t filt_p;
static pz_filter_t fw_filt;
static uint32_t filt_sel, filt_on;
/* Open-loop drive (SERVO_DRIVE 1, piezoctl frf --target): the wave is the command u [V]
 * for the next run only (the arm takes it into drive_run and clears SERVO_DRIVE). */
static uint32_t drive_on, drive_run;
static float filt_lim = 80.0f;

float *servo_table(uint32_t *cap)
{
    if (table_sel == 2u) {
        *cap = ILC_AB_N;
        return ilc_ab;
    }
    *cap = table_sel ? FF_N_MAX * 5u : WAVE_TABLE_MAX;
    return table_sel ? ff_tab : wave_table;
}

static void set_host_timeout(uint32_t ms)
{
    host_timeout_ms = ms;
    host_periods = (uint32_t)(((uint64_t)ms * rate + 999u) / 1000u);
}

void servo_init(uint32_t rate_hz)
{
    rate = rate_hz;
    for (uint32_t i = 0; i < FF_N_MAX * 5u; ++i) ff_tab[i] = 0.0f; /* .ccm is not zeroed */
    wave_defaults();
    recorder_defaults();
    /* default plausibility: inside the ADC range (the rail codes 0 and FE_ADC_MAX are out) */
    lim_tip = ((float)FE_ADC_MID - 1.5f) * FE_TIP_LSB;
    lim_charge = ((float)FE_ADC_MID - 1.5f) * FE_CHARGE_LSB;
    lim_current = ((float)FE_ADC_MID - 1.5f) * FE_CURRENT_LSB;
    set_host_timeout(100u);
    state = SERVO_IDLE;
}

uint32_t servo_state(void) { return state; }

/* A Fault the TX ring had no room for (the recorder stream fills it): kept here and sent
 * by the main loop before any further record, so the host always hears of the fault. */
static uint8_t fault_pl[PZ_MSG_FAULT_LEN];
static uint16_t fault_pl_seq;
static volatile uint32_t fault_pending;

static void send_fault(uint8_t code, uint32_t status, uint32_t detail)
{
    pz_msg_fault_t f = {code, (uint16_t)status, detail};
    uint8_t pl[PZ_MSG_FAULT_LEN];
    (void)pz_msg_fault_encode(&f, pl, sizeof pl);
    fault_seq = (uint16_t)(fault_seq + 1u);
    if (!link_send_isr(PZ_MSG_FAULT, fault_seq, pl, sizeof pl) && !fault_pending) {
        for (uint32_t i = 0; i < sizeof pl; ++i) fault_pl[i] = pl[i];
        fault_pl_seq = fault_seq;
        fault_pending = 1u;
    }
}

/* A fault: 0 V (the caller writes it), latched until SERVO_COMMAND 4; the sample clock is
 * stopped too (nothing runs until the host clears the fault and arms again). */
static void latch(uint8_t code, uint32_t status, uint32_t detail)
{
    if (state == SERVO_FAULT) return;
    state = SERVO_FAULT;
    if (ilc_on) (void)pz_ilc_freeze(&fw_ilc, PZ_ILC_FROZEN_CALLER);
    fault_code = code;
    send_fault(code, status, detail);
    board_fe_stop();
}

static int in_range(float v, float lim) { return v >= -lim && v <= lim; } /* NaN: 0 */

/* The command the DAC gets for u: the voltage limit holds for the DAC's rounded output
 * too (a code rounded beyond +-lim is moved one code toward 0 V). */
static float dac_safe(float u, float lim)
{
    const float v = (float)((int32_t)fe_volts_to_dac(u) - FE_DAC_MID) * FE_DAC_LSB;
    if (v > lim) return u - FE_DAC_LSB;
    if (v < -lim) return u + FE_DAC_LSB;
    return u;
}

float servo_bench_frontend(const fe_sample_t *s)
{
    const uint32_t ok = (uint32_t)in_range(s->tip, lim_tip) &
                        (uint32_t)in_range(s->charge, lim_charge) &
                        (uint32_t)in_range(s->current, lim_current);
    return ok ? s->tip : 0.0f;
}

static void record(float r, const fe_sample_t *s, const pz_ctrl_output_t *o, const float *x,
                   float u, uint32_t status, uint32_t flags)
{
    const float v[REC_NCH] = {r, s->tip, u, o->u_unsat, x[0], x[1], x[2], x[3], o->s, o->z,
                              o->fhat, (float)((status & 0xFFFFu) | (flags << 16)),
                              s->charge, s->current};
    recorder_sample(v);
}

/* Host-silence and ramp bookkeeping; returns the flags. */
static uint32_t host_check(void)
{
    if (link_host_activity) {
        link_host_activity = 0u;
        host_silent = 0u;
        host_flag = 0u;
    } else if (host_silent < 0xFFFFFFFFu) {
        ++host_silent;
    }
    if (!host_flag && host_silent >= host_periods) {
        host_flag = 1u;
        if (host_policy == 1u && state == SERVO_RUNNING) {
            state = SERVO_RAMP;
            ramp_u = board_fe_volts;
            send_fault((uint8_t)PZ_ERR_LINK_LOST, 0u, host_silent);
        }
    }
    return host_flag ? SERVO_FLAG_HOST_SILENT : 0u;
}

static float ramp_next(void)
{
    if (ramp_u > ramp_step) ramp_u -= ramp_step;
    else if (ramp_u < -ramp_step) ramp_u += ramp_step;
    else ramp_u = 0.0f;
    return ramp_u;
}

void servo_fe_complete(const fe_sample_t *s)
{
    static const pz_ctrl_output_t zero_out;
    static const float zero_x[4];
    uint32_t flags = host_check();
    fe_missed = 0u;
    uint32_t st = state;
    if (st == SERVO_ARMED) { /* law and observer were reset by the arm (cmd), not here */
        samples = 0u;
        ff_k = 0u;
        state = st = SERVO_RUNNING;
        if (wave_cfg.trigger == 0u) {
            wave_trigger();
            if (rec_cfg.trigger == REC_TRIG_WAVE) recorder_trigger();
        }
    }
    if (st == SERVO_IDLE || st == SERVO_FAULT) {
        board_fe_write(0.0f, st == SERVO_FAULT ? PZ_STATUS_WATCHDOG : 0u);
        return;
    }
    samples = samples + 1u;
    const float r = wave_next();
    uint32_t status = 0u;
    /* the plausibility check in one test (|v| <= lim, lim > 0: in_range; NaN fails) */
    if (!((uint32_t)(fabsf(s->tip) <= lim_tip) & (uint32_t)(fabsf(s->charge) <= lim_charge) &
          (uint32_t)(fabsf(s->current) <= lim_current))) {
        /* detail: bits 0..2 the channels out of range (tip, charge, current), bits 3..5
         * those of them that were NaN (an invalid conversion) */
        const uint32_t which = (uint32_t)!in_range(s->tip, lim_tip) |
                               ((uint32_t)!in_range(s->charge, lim_charge) << 1) |
                               ((uint32_t)!in_range(s->current, lim_current) << 2) |
                               ((uint32_t)(s->tip != s->tip) << 3) |
                               ((uint32_t)(s->charge != s->charge) << 4) |
                               ((uint32_t)(s->current != s->current) << 5);
        status = PZ_STATUS_SENSOR_RANGE;
        board_fe_write(0.0f, status);
        latch((uint8_t)PZ_ERR_SENSOR_RANGE, status, which);
        record(r, s, &zero_out, zero_x, 0.0f, status, flags | SERVO_FLAG_FAULT);
        return;
    }
    if (st == SERVO_RAMP) {
        const float u = ramp_next();
        board_fe_write(u, 0u);
        record(r, s, &zero_out, zero_x, u, 0u, flags | SERVO_FLAG_RAMP);
        if (u == 0.0f) {
            state = SERVO_IDLE;
            board_fe_stop();
        }
        return;
    }
    const pz_observer_meas_t m = {{s->tip, s->charge, s->current}};
    pz_observer_output_t ob;
    const uint32_t st_obs = pz_observer_correct(&fw_obs, &m, &ob);
    pz_ctrl_input_t in;
    for (int i = 0; i < 4; ++i) in.x[i] = ob.x[i];
    /* the learning's correction for this sample, learned from this sample's error */
    pz_real c = 0.0f;
    if (ilc_on && samples > ilc_start) (void)pz_ilc_step(&fw_ilc, r - s->tip, ilc_held, &c);
    in.r = r + c;
    pz_ctrl_output_t out;
    /* the law FW_LAW through the table (pz/pz_laws.h). The observer ran the MRC at the
     * corrected charge: a law that takes an estimate shares it (one MRC per period); with
     * the observer's MRC off the law evaluates its own. With the feedforward: its kind
     * PZ_LAW_ICSMC_FF fed this sample's row (the correction added to r_f) */
    uint32_t st_ctl;
    if (drive_run) { /* open-loop drive: the wave is the command */
        out = zero_out;
        out.u = out.u_unsat = r;
        st_ctl = 0u;
    } else if (ff_on) {
        const float *row = &ff_tab[ff_k * 5u];
        const pz_real ffr[5] = {row[0] + c, row[1], row[2], row[3], row[4]};
        ff_k = ff_k + 1u == ff_n ? ff_loop : ff_k + 1u;
        st_ctl = fw_obs.p.use_mrc
                     ? pz_law_step_fhat(PZ_LAW_ICSMC_FF, &fw_ctl, &in, ffr, ob.fhat, &out)
                     : pz_law_step(PZ_LAW_ICSMC_FF, &fw_ctl, &in, ffr, &out);
    } else {
        st_ctl = fw_obs.p.use_mrc
                     ? pz_law_step_fhat(FW_LAW, &fw_ctl, &in, NULL, ob.fhat, &out)
                     : pz_law_step(FW_LAW, &fw_ctl, &in, NULL, &out);
    }
    if (filt_on) { /* the filter stage: u = clip(chain(u_law), FILT_LIMIT), as the host's */
        pz_real yf;
        st_ctl |= pz_filter_step(&fw_filt, out.u, &yf);
        out.u_unsat = yf;
        out.u = yf > filt_lim ? filt_lim : (yf < -filt_lim ? -filt_lim : yf);
    }
    status = (st_ctl | st_obs) & 0x0FFFu;
    const float lim = fw_u_lim;
    const float u = servo_clamp_output((float)out.u, lim, &status);
    ilc_held = (status & PZ_STATUS_SATURATED) != 0u;
    board_fe_write(dac_safe(u, lim), status);
    const uint32_t st2 = pz_observer_predict(&fw_obs, (pz_real)u);
    status |= st2 & 0x0FFFu;
    record(r, s, &out, in.x, u, status, flags | SERVO_FLAG_RUNNING);
    if (recorder_done()) { /* the recorded length ends the run here: the ramp to 0 V */
        ramp_u = board_fe_volts;
        state = SERVO_RAMP;
    }
}

void servo_fe_tick_missed(void)
{
    static const pz_ctrl_output_t zero_out;
    static const float zero_x[4];
    const uint32_t flags = host_check() | SERVO_FLAG_FE_MISSED;
    const uint32_t st = state;
    if (st != SERVO_RUNNING && st != SERVO_RAMP) {
        board_fe_write(0.0f, 0u);
        return;
    }
    samples = samples + 1u;
    const float r = wave_next();
    const fe_sample_t none = {__builtin_nanf(""), __builtin_nanf(""), __builtin_nanf("")};
    if (++fe_missed >= fe_wd_periods) {
        board_fe_write(0.0f, PZ_STATUS_WATCHDOG);
        latch((uint8_t)PZ_ERR_WATCHDOG, PZ_STATUS_WATCHDOG, fe_missed);
        record(r, &none, &zero_out, zero_x, 0.0f, PZ_STATUS_WATCHDOG, flags | SERVO_FLAG_FAULT);
        return;
    }
    const float u = board_fe_volts; /* hold the last output */
    board_fe_write(u, 0u);
    record(r, &none, &zero_out, zero_x, u, 0u, flags);
    if (st == SERVO_RUNNING && recorder_done()) { /* as servo_fe_complete */
        ramp_u = u;
        state = SERVO_RAMP;
    }
}

int servo_poll(void)
{
    if (fault_pending) { /* the fault first: no record before it is out */
        if (link_send_main_if_room(PZ_MSG_FAULT, fault_pl_seq, fault_pl, sizeof fault_pl))
            fault_pending = 0u;
        return 1;
    }
    return recorder_poll();
}

/* ---- parameters (main loop) --------------------------------------------------------- */
static int is_count(float v, float lo, float hi)
{
    return v >= lo && v <= hi && (float)(uint32_t)v == v;
}

/* not inlined: its arm path's locals stay out of servo_param's frame, which every ParamGet
 * takes while the sample ISR may nest on top (1 KB stack) */
__attribute__((noinline)) static int cmd(float v)
{
    if (!is_count(v, 1.0f, 4.0f)) return PZ_ERR_BAD_PARAM;
    const uint32_t c = (uint32_t)v;
    last_cmd = c;
    if (c == 1u && state == SERVO_IDLE) { /* the run starts from a reset law and observer */
        (void)pz_law_reset(FW_LAW, &fw_ctl);
        (void)pz_observer_reset(&fw_obs, NULL);
    }
    if (c == 1u && state == SERVO_IDLE && ilc_enable && ilc_p.n <= ILC_N_MAX) {
        const uint32_t n = ilc_p.n; /* the period's table, here rather than in the ISR */
        for (uint32_t k = 0; k < n; ++k) {
            const double w = 6.283185307179586 * (double)k / (double)n;
            ilc_cs[k] = (float)cos(w);
            ilc_cs[n + k] = (float)sin(w);
        }
    }
    board_irq_disable();
    int res = PZ_ERR_OK;
    switch (c) {
    case 1: /* arm */
        if (state == SERVO_IDLE && FW_LAW == PZ_LAW_ICSMC) { /* the feedforward on / off */
            if (ff_enable && ff_loop < ff_n) {
                const pz_icsmc_ff_params_t fp = {fw_ctl.p, ff_model};
                (void)pz_icsmc_ff_init(&fw_ctl, &fp); /* a refused model latches: no arm */
            } else {
                fw_ctl.has_ff = 0u;
            }
        }
        if (state != SERVO_IDLE || !wave_check(&wave_cfg) || !recorder_check(&rec_cfg) ||
            (ff_enable && (FW_LAW != PZ_LAW_ICSMC || ff_loop >= ff_n)) ||
            (fw_ctl.status & 0x00FFu) ||
            (ilc_enable && (ilc_p.n > ILC_N_MAX || pz_ilc_init(&fw_ilc, &ilc_p, ilc_cs))) ||
            (filt_p.n_sections && pz_filter_init(&fw_filt, &filt_p))) {
            res = PZ_ERR_BAD_PARAM;
            break;
        }
        if (ilc_enable) { /* the starting table's harmonics: finite, |a_h|, |b_h| <= 2 limit */
            int ok = ilc_ab[PZ_ILC_HARM_MAX + 1u] == 0.0f;
            for (uint32_t h = 0; h <= ilc_p.harmonics; ++h) {
                const float a = ilc_ab[h], b = ilc_ab[PZ_ILC_HARM_MAX + 1u + h];
                ok = ok && a == a && b == b && fabsf(a) <= 2.0f * ilc_p.limit &&
                     fabsf(b) <= 2.0f * ilc_p.limit;
            }
            if (!ok) {
                res = PZ_ERR_BAD_PARAM;
                break;
            }
            for (uint32_t h = 0; h <= ilc_p.harmonics; ++h) {
                fw_ilc.a[h] = ilc_ab[h];
                fw_ilc.b[h] = ilc_ab[PZ_ILC_HARM_MAX + 1u + h];
            }
        }
        filt_on = filt_p.n_sections != 0u;
        ilc_on = ilc_enable;
        ilc_held = 0u;
        ff_on = ff_enable;
        drive_run = drive_on;
        drive_on = 0u;
        wave_reset();
        recorder_arm();
        fe_missed = host_silent = host_flag = 0u;
        link_host_activity = 0u;
        ramp_step = ramp_rate / (float)rate;
        state = SERVO_ARMED;
        if (board_fe_start(rate) != 0) {
            state = SERVO_IDLE;
            res = PZ_ERR_BAD_PARAM;
        }
        break;
    case 2: /* stop: ramp to 0 V */
        if (state == SERVO_RUNNING) {
            ramp_u = board_fe_volts;
            state = SERVO_RAMP;
        } else if (state == SERVO_ARMED) {
            state = SERVO_IDLE;
        }
        break;
    case 3: /* recorder trigger (and the wave with WAVE_TRIGGER 1) */
        recorder_trigger();
        if (wave_cfg.trigger == 1u && state == SERVO_RUNNING) {
            wave_trigger();
            if (ilc_on) (void)pz_ilc_restart(&fw_ilc); /* the wave restarts: re-phase */
            ff_k = 0u; /* and the feedforward's table with it */
        }
        break;
    default: /* 4: clear a latched fault */
        if (state == SERVO_FAULT) {
            fault_code = 0u;
            state = SERVO_IDLE;
        }
        break;
    }
    board_irq_enable();
    return res;
}

#define RO(val)                                                                              \
    do {                                                                                     \
        *value = (float)(val);                                                               \
        return set ? PZ_ERR_READ_ONLY : PZ_ERR_OK;                                           \
    } while (0)
#define RW_COUNT(var, lo, hi)                                                                \
    do {                                                                                     \
        if (set) {                                                                           \
            if (!idle || !is_count(v, (float)(lo), (float)(hi))) {                           \
                *value = (float)(var);                                                       \
                return PZ_ERR_BAD_PARAM;                                                     \
            }                                                                                \
            var = (uint32_t)v;                                                               \
        }                                                                                    \
        *value = (float)(var);                                                               \
        return PZ_ERR_OK;                                                                    \
    } while (0)
#define RW_FLOAT(var, ok)                                                                    \
    do {                                                                                     \
        if (set) {                                                                           \
            if (!idle || !(ok)) {                                                            \
                *value = (var);                                                              \
                return PZ_ERR_BAD_PARAM;                                                     \
            }                                                                                \
            var = v;                                                                         \
        }                                                                                    \
        *value = (var);                                                                      \
        return PZ_ERR_OK;                                                                    \
    } while (0)
#define FIN(x) ((x) == (x) && (x) - (x) == 0.0f)

int servo_param(uint16_t id, int set, float *value)
{
    const float v = set ? *value : 0.0f;
    const int idle = state == SERVO_IDLE || state == SERVO_FAULT;
    switch (id) {
    case PZ_PARAM_SERVO_COMMAND:
        if (set) {
            const int r = cmd(v);
            *value = (float)last_cmd;
            return r;
        }
        *value = (float)last_cmd;
        return PZ_ERR_OK;
    case PZ_PARAM_SERVO_STATE: RO(state);
    case PZ_PARAM_SERVO_FAULT: RO(fault_code);
    case PZ_PARAM_SERVO_SAMPLES: RO(samples & 0xFFFFFFu);
    case PZ_PARAM_SERVO_RAMP_V_PER_S: RW_FLOAT(ramp_rate, v > 0.0f && v <= 1e7f);
    case PZ_PARAM_SERVO_DRIVE: RW_COUNT(drive_on, 0, 1);
    case PZ_PARAM_FE_WATCHDOG_PERIODS: RW_COUNT(fe_wd_periods, 1, 1000);
    case PZ_PARAM_HOST_POLICY: RW_COUNT(host_policy, 0, 1);
    case PZ_PARAM_HOST_TIMEOUT_MS:
        if (set) {
            if (!idle || !is_count(v, 1.0f, 60000.0f)) {
                *value = (float)host_timeout_ms;
                return PZ_ERR_BAD_PARAM;
            }
            set_host_timeout((uint32_t)v);
        }
        *value = (float)host_timeout_ms;
        return PZ_ERR_OK;
    case PZ_PARAM_LIMIT_TIP: RW_FLOAT(lim_tip, v > 0.0f && FIN(v));
    case PZ_PARAM_LIMIT_CHARGE: RW_FLOAT(lim_charge, v > 0.0f && FIN(v));
    case PZ_PARAM_LIMIT_CURRENT: RW_FLOAT(lim_current, v > 0.0f && FIN(v));
    case PZ_PARAM_FE_TIP_LSB: RO(FE_TIP_LSB);
    case PZ_PARAM_FE_CHARGE_LSB: RO(FE_CHARGE_LSB);
    case PZ_PARAM_FE_CURRENT_LSB: RO(FE_CURRENT_LSB);
    case PZ_PARAM_FE_DAC_LSB: RO(FE_DAC_LSB);
    case PZ_PARAM_FE_ADC_BITS: RO(FE_ADC_BITS);
    case PZ_PARAM_WAVE_KIND: RW_COUNT(wave_cfg.kind, 0, WAVE_KINDS - 1);
    case PZ_PARAM_WAVE_AMPLITUDE: RW_FLOAT(wave_cfg.amplitude, FIN(v));
    case PZ_PARAM_WAVE_OFFSET: RW_FLOAT(wave_cfg.offset, FIN(v));
    case PZ_PARAM_WAVE_PERIOD: RW_FLOAT(wave_cfg.period, v >= 2.0f && v <= 16777216.0f);
    case PZ_PARAM_WAVE_PHASE: RW_FLOAT(wave_cfg.phase, FIN(v));
    case PZ_PARAM_WAVE_CHIRP_F0: RW_FLOAT(wave_cfg.f0, FIN(v));
    case PZ_PARAM_WAVE_CHIRP_F1: RW_FLOAT(wave_cfg.f1, FIN(v));
    case PZ_PARAM_WAVE_DELAY: RW_COUNT(wave_cfg.delay, 0, 16777216);
    case PZ_PARAM_WAVE_RATE_DIV: RW_COUNT(wave_cfg.rate_div, 1, 65535);
    case PZ_PARAM_WAVE_REPEAT: RW_COUNT(wave_cfg.repeat, 0, 16777216);
    case PZ_PARAM_WAVE_TRIGGER: RW_COUNT(wave_cfg.trigger, 0, 1);
    case PZ_PARAM_WAVE_TABLE_LEN: RW_COUNT(wave_cfg.table_len, 1, WAVE_TABLE_MAX);
    case PZ_PARAM_WAVE_TABLE_MAX: RO(WAVE_TABLE_MAX);
    case PZ_PARAM_REC_CHANNELS: RW_COUNT(rec_cfg.channels, 1, (1u << REC_NCH) - 1u);
    case PZ_PARAM_REC_RATE_DIV: RW_COUNT(rec_cfg.rate_div, 1, 65535);
    case PZ_PARAM_REC_TRIGGER: RW_COUNT(rec_cfg.trigger, 0, 2);
    case PZ_PARAM_REC_THRESH_CHANNEL: RW_COUNT(rec_cfg.thresh_channel, 0, REC_NCH - 1u);
    case PZ_PARAM_REC_THRESHOLD: RW_FLOAT(rec_cfg.threshold, FIN(v));
    case PZ_PARAM_REC_LENGTH: RW_COUNT(rec_cfg.length, 0, 16777216);
    case PZ_PARAM_REC_CAPACITY: RO(recorder_capacity());
    case PZ_PARAM_REC_COUNT: RO(recorder_count() & 0xFFFFFFu);
    case PZ_PARAM_REC_DROPPED: RO(recorder_dropped() & 0xFFFFFFu);
    case PZ_PARAM_ILC_ENABLE: RW_COUNT(ilc_enable, 0, 1);
    case PZ_PARAM_ILC_N: RW_COUNT(ilc_p.n, 2, ILC_N_MAX);
    case PZ_PARAM_ILC_HARMONICS: RW_COUNT(ilc_p.harmonics, 0, PZ_ILC_HARM_MAX);
    case PZ_PARAM_ILC_LIMIT: RW_FLOAT(ilc_p.limit, v > 0.0f && FIN(v));
    case PZ_PARAM_ILC_GROW: RW_FLOAT(ilc_p.grow, v == 0.0f || (v >= 1.0f && FIN(v)));
    case PZ_PARAM_ILC_PERIODS: RW_COUNT(ilc_p.periods, 0, 16777216);
    case PZ_PARAM_ILC_START: RW_COUNT(ilc_start, 0, 16777216);
    case PZ_PARAM_ILC_SEL: RW_COUNT(ilc_sel, 0, PZ_ILC_HARM_MAX);
    case PZ_PARAM_ILC_L_RE: RW_FLOAT(ilc_p.l_re[ilc_sel], FIN(v));
    case PZ_PARAM_ILC_L_IM: RW_FLOAT(ilc_p.l_im[ilc_sel], FIN(v) && (ilc_sel || v == 0.0f));
    case PZ_PARAM_ILC_Q: RW_FLOAT(ilc_p.q[ilc_sel], v >= 0.0f && v <= 1.0f);
    case PZ_PARAM_ILC_UPDATES: RO(fw_ilc.updates & 0xFFFFFFu);
    case PZ_PARAM_ILC_FROZEN: RO(fw_ilc.frozen);
    case PZ_PARAM_ILC_TABLE_INDEX: RW_COUNT(ilc_index, 0, ILC_N_MAX - 1u);
    case PZ_PARAM_ILC_TABLE_VALUE: RO(pz_ilc_value(&fw_ilc, ilc_index));
    case PZ_PARAM_ILC_N_MAX: RO(ILC_N_MAX);
    case PZ_PARAM_FF_ENABLE: RW_COUNT(ff_enable, 0, 1);
    case PZ_PARAM_FF_N: RW_COUNT(ff_n, 1, FF_N_MAX);
    case PZ_PARAM_FF_LOOP: RW_COUNT(ff_loop, 0, FF_N_MAX - 1u);
    case PZ_PARAM_FF_N_MAX: RO(FF_N_MAX);
    case PZ_PARAM_FF_MODEL_M: RW_FLOAT(ff_model.m, v > 0.0f && FIN(v));
    case PZ_PARAM_FF_MODEL_G: RW_FLOAT(ff_model.g, FIN(v));
    case PZ_PARAM_FF_MODEL_K: RW_FLOAT(ff_model.k, FIN(v));
    case PZ_PARAM_FF_MODEL_K1: RW_FLOAT(ff_model.k1, v != 0.0f && FIN(v));
    case PZ_PARAM_FF_MODEL_K2: RW_FLOAT(ff_model.k2, FIN(v));
    case PZ_PARAM_FF_MODEL_K3: RW_FLOAT(ff_model.k3, FIN(v));
    case PZ_PARAM_FF_MODEL_L: RW_FLOAT(ff_model.L, v > 0.0f && FIN(v));
    case PZ_PARAM_FF_MODEL_R: RW_FLOAT(ff_model.R, FIN(v));
    case PZ_PARAM_WAVE_TABLE_SEL: RW_COUNT(table_sel, 0, 2);
    case PZ_PARAM_FILT_N: RW_COUNT(filt_p.n_sections, 0, PZ_FILTER_MAX_SECTIONS);
    case PZ_PARAM_FILT_SEL: RW_COUNT(filt_sel, 0, PZ_FILTER_MAX_SECTIONS - 1u);
    case PZ_PARAM_FILT_B0: RW_FLOAT(filt_p.s[filt_sel].b0, FIN(v));
    case PZ_PARAM_FILT_B1: RW_FLOAT(filt_p.s[filt_sel].b1, FIN(v));
    case PZ_PARAM_FILT_B2: RW_FLOAT(filt_p.s[filt_sel].b2, FIN(v));
    case PZ_PARAM_FILT_A1: RW_FLOAT(filt_p.s[filt_sel].a1, FIN(v));
    case PZ_PARAM_FILT_A2: RW_FLOAT(filt_p.s[filt_sel].a2, FIN(v));
    case PZ_PARAM_FILT_LIMIT: RW_FLOAT(filt_lim, v > 0.0f && FIN(v));
    case PZ_PARAM_FILT_MAX: RO(PZ_FILTER_MAX_SECTIONS);
    default:
        return -1;
    }
}
