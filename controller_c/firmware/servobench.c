/* Servo ISR budget image: the servo's sample ISR (servo_fe_complete) and each of its parts
 * on a synthetic closed-loop-like sample sequence, timed with the board counter; exits
 * through semihosting. benchmarks/firmware_budget.py boots it under QEMU -icount shift=0
 * (1 instruction = 1 ns of virtual time) and converts ticks to instructions with the CAL
 * line; on the STM32F407 the counter is DWT->CYCCNT, i.e. the same lines give cycles.
 *
 * Output: "CAL instr ticks hz", then "PART name n ticks" per part:
 *   isr_ilc10  the same with the servo's learning on (10 harmonics, 400-sample period: two
 *              updates in the 1000 samples)
 *   isr        servo_fe_complete: plausibility, wave, observer correct, ICSMC (+ its MRC),
 *              clamp, DAC write (stubbed: the code computation only), observer predict,
 *              recorder (12 channels)
 *   frontend   code -> SI for the three channels, plausibility, DAC code
 *   observer   pz_observer_correct + pz_observer_predict (incl. the observer's MRC)
 *   icsmc_mrc  pz_icsmc_step (ICSMC + its MRC)
 *   wave       wave_next (step)
 *   recorder   recorder_sample (12 of 14 channels, every sample)
 *   icsmc_ff   pz_icsmc_ff_step (ICSMC + MRC + the reference feedforward, issue 21)
 *   ilc_h10    pz_ilc_step, 10 harmonics, a 400-sample period (two updates); ilc_h64 the
 *              same with 64 harmonics (PZ_ILC_HARM_MAX)
 *   isr_filt2  servo_fe_complete with the filter stage on: 2 biquads (notches 300 / 900 Hz)
 *   filt2      pz_filter_step, the same 2-biquad chain alone
 *   isr_ff     servo_fe_complete with the reference feedforward on (FF_ENABLE: icsmc_ff fed
 *              a 1000-row table of a 10 Hz sine, issue 21.1); isr_ff_ilc10 the same with the
 *              learning of isr_ilc10
 *   base       the loop with an empty call (subtracted by the script)
 * and "MAX name ticks" for the isr and ilc parts: the dearest sample. */
#include <math.h>
#include <stdint.h>

#include "benchio.h"
#include "board/board.h"
#include "board/frontend.h"
#include "params_gen.h"
#include "pz/pz_filter.h"
#include "pz/pz_ilc.h"
#include "pz/pz_protocol.h"
#include "recorder.h"
#include "semihosting.h"
#include "servo.h"
#include "wave.h"

#ifndef PZ_BENCH_N
#define PZ_BENCH_N 1000u
#endif

pz_icsmc_t fw_ctl;
pz_observer_t fw_obs;
volatile float fw_u_lim = 80.0f;
volatile float board_fe_volts;
static volatile uint32_t dac_sink;

int board_fe_start(uint32_t rate_hz) { return rate_hz ? 0 : -1; }
void board_fe_stop(void) {}
void board_fe_write(float volts, uint32_t status)
{
    const uint32_t code = fe_volts_to_dac(volts);
    board_fe_volts = (float)((int32_t)code - FE_DAC_MID) * FE_DAC_LSB;
    dac_sink = code ^ status;
}

/* A sample k of a plausible closed-loop trajectory: tip ~ 10 um step with ringing,
 * charge ~ 2 uC, current ~ uA, as ADC codes (triangles + LCG noise, all in range). */
static uint32_t lcg = 12345u;
static fe_sample_t sample(uint32_t k)
{
    lcg = lcg * 1664525u + 1013904223u;
    const int32_t noise = (int32_t)(lcg >> 26) - 32;
    const int32_t tri = (int32_t)(k % 200u < 100u ? k % 200u : 200u - k % 200u) - 50;
    const uint32_t tip = (uint32_t)(FE_ADC_MID + (FE_ADC_MID * 10) / 26 + tri * 8 + noise);
    const uint32_t q = (uint32_t)(FE_ADC_MID + FE_ADC_MID / 5 + tri * 4 + noise);
    const uint32_t i = (uint32_t)(FE_ADC_MID + tri * 16 + noise);
    const fe_sample_t s = {fe_code_to_si(tip, FE_TIP_LSB), fe_code_to_si(q, FE_CHARGE_LSB),
                           fe_code_to_si(i, FE_CURRENT_LSB)};
    return s;
}

/* the samples are made before each one is timed (the same sequence for every part: the
 * generator restarts), not stored: the STM32F407's CCM holds the learning's and the
 * feedforward's tables, its SRAM the recorder ring */
static float recv[REC_NCH];

enum { P_ISR, P_ISR_ILC, P_FE, P_OBS, P_CTL, P_WAVE, P_REC, P_FF, P_ILC10, P_ILC64,
       P_ISR_FILT, P_FILT, P_ISR_FF, P_ISR_FF_ILC, P_BASE, P_N };
static const char *const names[P_N] = {"isr", "isr_ilc10", "frontend", "observer",
                                       "icsmc_mrc", "wave", "recorder", "icsmc_ff", "ilc_h10",
                                       "ilc_h64", "isr_filt2", "filt2", "isr_ff",
                                       "isr_ff_ilc10", "base"};

/* the filter stage: notches at 300 and 900 Hz at 10 kHz (piezoctl.laws.filters.notch,
 * widths 60 / 180 Hz, 40 dB), as float32 {b0, b1, b2, a1, a2} */
static const float filt_sec[2][5] = {
    {0.98179048f, -1.92843914f, 0.98142260f, -1.92843914f, 0.96321303f},
    {0.94965100f, -1.60277486f, 0.94863385f, -1.60277486f, 0.89828479f}};
static pz_filter_t filt;

/* the learning: a 400-sample period (25 Hz at 10 kHz: the 1000 samples run two updates,
 * each computed over samples 0..H and switched in at H + 1), its cos / sin table; the
 * feedforward's table: 1000 rows */
#define BENCH_ILC_N 400u
#define BENCH_FF_N 1000u
static float ilc_cs[PZ_ILC_TABLE(BENCH_ILC_N)] __attribute__((section(".ccm.bench_cs")));
static pz_ilc_t ilc;
static pz_icsmc_ff_t ff_ctl;

static void ilc_setup(uint32_t harmonics)
{
    static pz_ilc_params_t p;
    for (uint32_t k = 0; k < BENCH_ILC_N; ++k) {
        const float w = 6.28318530718f * (float)k / (float)BENCH_ILC_N;
        ilc_cs[k] = cosf(w);
        ilc_cs[BENCH_ILC_N + k] = sinf(w);
    }
    for (uint32_t h = 0; h <= harmonics; ++h) {
        p.l_re[h] = 0.5f;
        p.l_im[h] = h ? 0.1f : 0.0f;
        p.q[h] = 1.0f;
    }
    p.limit = 1e-5f;
    p.grow = 2.0f;
    p.n = BENCH_ILC_N;
    p.harmonics = harmonics;
    p.periods = 0u;
    (void)pz_ilc_init(&ilc, &p, ilc_cs);
}

static void ff_setup(void)
{
    /* the paper plant's nominal model (config/plants/paper_strong.toml) */
    const pz_icsmc_ff_params_t fp = {pz_default_params,
                                     {4.6056e-4f, 1.0e-3f, 24.52f, -1240.67f, 4.0597e6f,
                                      -433.04f, 76.092f, 3090.0f}};
    (void)pz_icsmc_ff_init(&ff_ctl, &fp);
}

/* the servo's reference feedforward (FF_*): the paper_strong model of ff_setup and a
 * 1000-row table of a 10 um, 10 Hz sine with its derivatives (FF_LOOP 0); on = 0: off */
static void ff_table(float on)
{
    static const uint16_t ids[8] = {PZ_PARAM_FF_MODEL_M, PZ_PARAM_FF_MODEL_G, PZ_PARAM_FF_MODEL_K,
                                    PZ_PARAM_FF_MODEL_K1, PZ_PARAM_FF_MODEL_K2,
                                    PZ_PARAM_FF_MODEL_K3, PZ_PARAM_FF_MODEL_L,
                                    PZ_PARAM_FF_MODEL_R};
    static const float md[8] = {4.6056e-4f, 1.0e-3f, 24.52f, -1240.67f, 4.0597e6f,
                                -433.04f, 76.092f, 3090.0f};
    float v;
    if (on != 0.0f) {
        for (uint32_t i = 0; i < 8u; ++i) {
            v = md[i];
            (void)servo_param(ids[i], 1, &v);
        }
        v = 1.0f;
        (void)servo_param(PZ_PARAM_WAVE_TABLE_SEL, 1, &v);
        uint32_t cap;
        float *tab = servo_table(&cap);
        const float w = 6.28318530718f * 10.0f;
        for (uint32_t k = 0; k < BENCH_FF_N && 5u * k + 4u < cap; ++k) {
            const float th = w * (float)k / (float)PZ_RATE_HZ;
            const float sn = 1e-5f * sinf(th), cs = 1e-5f * cosf(th);
            const float row[5] = {sn, w * cs, -w * w * sn, -w * w * w * cs, w * w * w * w * sn};
            for (uint32_t j = 0; j < 5u; ++j) tab[5u * k + j] = row[j];
        }
        v = 0.0f;
        (void)servo_param(PZ_PARAM_WAVE_TABLE_SEL, 1, &v);
        v = (float)BENCH_FF_N;
        (void)servo_param(PZ_PARAM_FF_N, 1, &v);
        v = 0.0f;
        (void)servo_param(PZ_PARAM_FF_LOOP, 1, &v);
    }
    v = on;
    (void)servo_param(PZ_PARAM_FF_ENABLE, 1, &v);
}

__attribute__((noinline)) static void part(uint32_t which, const fe_sample_t *s, uint32_t k)
{
    switch (which) {
    case P_ISR:
    case P_ISR_ILC:
    case P_ISR_FILT:
    case P_ISR_FF:
    case P_ISR_FF_ILC:
        servo_fe_complete(s);
        break;
    case P_FE: {
        const uint32_t codes[3] = {(uint32_t)(s->tip / FE_TIP_LSB) + (uint32_t)FE_ADC_MID,
                                   (uint32_t)k & 0xFFFu, 7u};
        fe_sample_t t = {fe_code_to_si(codes[0], FE_TIP_LSB), fe_code_to_si(codes[1], FE_CHARGE_LSB),
                         fe_code_to_si(codes[2], FE_CURRENT_LSB)};
        board_fe_write(servo_bench_frontend(&t), 0u);
        break;
    }
    case P_OBS: {
        const pz_observer_meas_t m = {{s->tip, s->charge, s->current}};
        pz_observer_output_t o;
        (void)pz_observer_correct(&fw_obs, &m, &o);
        (void)pz_observer_predict(&fw_obs, (pz_real)(k & 7u));
        break;
    }
    case P_CTL: {
        pz_icsmc_input_t in = {{s->tip * 8.0f, 1e-4f, s->charge, s->current}, 1e-5f};
        pz_icsmc_output_t out;
        (void)pz_icsmc_step(&fw_ctl, &in, &out);
        break;
    }
    case P_WAVE:
        recv[0] = wave_next();
        break;
    case P_FF: {
        const float rd = 1e-5f * (float)(k & 15u);
        pz_icsmc_ff_input_t in = {{s->tip * 8.0f, 1e-4f, s->charge, s->current}, 1e-5f,
                                  {rd, -rd, rd, -rd}};
        pz_icsmc_ff_output_t out;
        (void)pz_icsmc_ff_step(&ff_ctl, &in, &out);
        break;
    }
    case P_ILC10:
    case P_ILC64: {
        pz_real c;
        (void)pz_ilc_step(&ilc, s->tip * 1e-3f, 0u, &c);
        recv[2] = c;
        break;
    }
    case P_FILT: {
        pz_real y;
        (void)pz_filter_step(&filt, s->tip * 1e5f, &y);
        recv[3] = y;
        break;
    }
    case P_REC:
        recv[1] = s->tip;
        recorder_sample(recv);
        break;
    default:
        __asm volatile("" ::"r"(s) : "memory");
        break;
    }
}

int main(void)
{
    board_init();
    (void)pz_bench_calibrate(100000u); /* the CAL line */
    for (uint32_t p = 0; p < P_N; ++p) {
        (void)pz_icsmc_init(&fw_ctl, &pz_default_params);
        (void)pz_observer_init(&fw_obs, &pz_default_observer_params);
        servo_init(PZ_RATE_HZ);
        float v = 1.0f; /* step wave, recorder: 12 channels, triggered at the wave start */
        (void)servo_param(PZ_PARAM_WAVE_KIND, 1, &v);
        v = 1e-5f;
        (void)servo_param(PZ_PARAM_WAVE_AMPLITUDE, 1, &v);
        if (p == P_ISR_FF || p == P_ISR_FF_ILC) ff_table(1.0f);
        if (p == P_ISR_ILC || p == P_ISR_FF_ILC) { /* the servo's learning on: 10 harmonics, a 1000-sample period */
            const uint16_t ids[] = {PZ_PARAM_ILC_N, PZ_PARAM_ILC_HARMONICS, PZ_PARAM_ILC_ENABLE};
            const float vals[] = {(float)BENCH_ILC_N, 10.0f, 1.0f};
            for (uint32_t i = 0; i < 3u; ++i) {
                v = vals[i];
                (void)servo_param(ids[i], 1, &v);
            }
            for (uint32_t h = 0; h <= 10u; ++h) {
                v = (float)h;
                (void)servo_param(PZ_PARAM_ILC_SEL, 1, &v);
                v = 0.5f;
                (void)servo_param(PZ_PARAM_ILC_L_RE, 1, &v);
                v = 1.0f;
                (void)servo_param(PZ_PARAM_ILC_Q, 1, &v);
            }
        }
        v = p == P_ISR_FILT ? 2.0f : 0.0f; /* the filter stage: 2 biquads, or off */
        if (p == P_ISR_FILT) {
            static const uint16_t ids[5] = {PZ_PARAM_FILT_B0, PZ_PARAM_FILT_B1,
                                            PZ_PARAM_FILT_B2, PZ_PARAM_FILT_A1,
                                            PZ_PARAM_FILT_A2};
            for (uint32_t i = 0; i < 2u; ++i) {
                float w = (float)i;
                (void)servo_param(PZ_PARAM_FILT_SEL, 1, &w);
                for (uint32_t j = 0; j < 5u; ++j) {
                    w = filt_sec[i][j];
                    (void)servo_param(ids[j], 1, &w);
                }
            }
            float off = 0.0f; /* the learning of isr_ilc10 off again */
            (void)servo_param(PZ_PARAM_ILC_ENABLE, 1, &off);
        }
        (void)servo_param(PZ_PARAM_FILT_N, 1, &v);
        v = 1.0f;
        (void)servo_param(PZ_PARAM_SERVO_COMMAND, 1, &v); /* arm */
        wave_trigger();
        recorder_trigger();
        if (p == P_ILC10 || p == P_ILC64) ilc_setup(p == P_ILC10 ? 10u : PZ_ILC_HARM_MAX);
        if (p == P_FF) ff_setup();
        if (p == P_FILT) {
            static pz_filter_params_t fp;
            fp.n_sections = 2u;
            for (uint32_t i = 0; i < 2u; ++i) {
                fp.s[i] = (pz_biquad_t){filt_sec[i][0], filt_sec[i][1], filt_sec[i][2],
                                        filt_sec[i][3], filt_sec[i][4]};
            }
            (void)pz_filter_init(&filt, &fp);
        }
        uint32_t total = 0, worst = 0;
        lcg = 12345u; /* every part the same samples */
        for (uint32_t k = 0; k < PZ_BENCH_N; ++k) {
            const fe_sample_t sk = sample(k);
            const uint32_t t0 = board_counter_read();
            part(p, &sk, k);
            const uint32_t dt = board_counter_read() - t0;
            total += dt;
            if (dt > worst) worst = dt;
#ifdef PZ_BENCH_TRACE /* make OPT="-Os -DPZ_BENCH_TRACE": every sample's ticks */
            const uint32_t tr[2] = {k, dt};
            pz_bench_line("T", names[p], tr, 2u);
#endif
        }
#ifdef PZ_BENCH_SECTIONS
        {
            extern uint32_t servo_prof[12];
            pz_bench_line("SEC", names[p], servo_prof, 10u);
            for (uint32_t i = 0; i < 12u; ++i) servo_prof[i] = 0u;
        }
#endif
        const uint32_t rep[3] = {PZ_BENCH_N, total, servo_state()};
        pz_bench_line("PART", names[p], rep, 3u);
        if (p == P_ILC10 || p == P_ILC64 || p == P_ISR || p == P_ISR_ILC || p == P_ISR_FILT ||
            p == P_ISR_FF || p == P_ISR_FF_ILC)
            pz_bench_line("MAX", names[p], &worst, 1u);
        if (p == P_ISR_FF || p == P_ISR_FF_ILC) ff_table(0.0f); /* FF_ENABLE 0 again */
    }
    pz_bench_puts("END 0\n");
    sh_exit(0);
}
