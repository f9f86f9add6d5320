/* Self-test image: proves on the target that the image boots, the FPU works and the
 * controller runs, then measures the cost of one control step.
 *
 *   1. FPU check (CPACR enabled, VSQRT gives the IEEE result).
 *   2. PZ_SELFTEST_N steps of pz_icsmc_step (default parameters from params_gen.h) on the
 *      deterministic synthetic sequence below; every output is printed over the UART as
 *      raw float32 bits, followed by an FNV-1a checksum of those bits. The host test
 *      (tests/firmware/test_firmware_qemu.py) regenerates the same inputs and compares
 *      with the host's float32 cffi build.
 *   3. Step cost: counter ticks for PZ_BENCH_N steps minus the same loop calling an
 *      empty function, for three cases of pz_icsmc_step alone (see bench_case) and two
 *      of the firmware's whole control step (bench_full: a ControlRequest frame through
 *      pz_frame_decoder_feed + payload decode, observer correct, ICSMC, observer predict,
 *      ControlOutput payload + pz_frame_encode), plus a calibration loop of a known
 *      instruction count (under QEMU -icount shift=0: instructions per tick).
 *   4. Exit through semihosting with 0, or a failure code (see EXIT_*).
 *
 * Synthetic sequence (mirrored exactly in the Python test; keep them in step):
 *   lcg_{k+1} = 1664525 lcg_k + 1013904223 (mod 2^32), lcg_0 = 12345; noise = (lcg >> 24) - 128
 *   tri(k, P) = 2 min(k mod P, P - k mod P) - P/2            in [-P/2, P/2]
 *   x_i = (float)(tri(k, P_i) M_i + 16 noise) * 2^-E_i       (integers < 2^24: exact)
 *   phase 0 (k < N/3): small signals, E = {34, 32, 40, 37} (mostly unsaturated);
 *   phase 1: the closed-loop magnitudes, E = {30, 28, 36, 33} (saturation, anti-windup);
 *   phase 2: Q with E = 27 (|Q| ~ 1e-3 C: every MRC element slips).
 *   r = 10737 * 2^-30 (~10 um) from k = 50; x[1] = NaN when k mod 397 = 396.
 * Noise is drawn once per component in the order x0, x1, x2, x3. */
#include <stdint.h>

#include "benchio.h"
#include "board/board.h"
#include "params_gen.h"
#include "pz/pz_frame.h"
#include "pz/pz_icsmc.h"
#include "pz/pz_observer.h"
#include "pz/pz_protocol.h"
#include "semihosting.h"

#ifndef PZ_SELFTEST_N
#define PZ_SELFTEST_N 1200u
#endif
#ifndef PZ_BENCH_N
#define PZ_BENCH_N 1000u
#endif

enum { EXIT_OK = 0, EXIT_PARAMS = 1, EXIT_FPU = 2, EXIT_COUNTER = 3 };

static uint32_t bits(float f)
{
    union {
        float f;
        uint32_t u;
    } c = {f};
    return c.u;
}

/* ---- the synthetic sequence ---------------------------------------------------------- */
typedef struct {
    uint32_t lcg;
    uint32_t n;
} gen_t;

static const uint32_t P[4] = {200u, 150u, 250u, 130u};
static const int32_t M[4] = {1000, 1333, 1100, 1500};
/* 2^-E as exact float constants; row = phase. */
static const float SCALE[3][4] = {
    {0x1p-34f, 0x1p-32f, 0x1p-40f, 0x1p-37f},
    {0x1p-30f, 0x1p-28f, 0x1p-36f, 0x1p-33f},
    {0x1p-30f, 0x1p-28f, 0x1p-27f, 0x1p-33f},
};

static int32_t tri(uint32_t k, uint32_t p)
{
    const uint32_t ph = k % p;
    const uint32_t t = ph < p - ph ? ph : p - ph;
    return 2 * (int32_t)t - (int32_t)(p / 2u);
}

__attribute__((noinline)) static void gen_input(gen_t *g, uint32_t k, pz_icsmc_input_t *in)
{
    const uint32_t phase = k < g->n / 3u ? 0u : (k < 2u * (g->n / 3u) ? 1u : 2u);
    for (int i = 0; i < 4; ++i) {
        g->lcg = g->lcg * 1664525u + 1013904223u;
        const int32_t noise = (int32_t)(g->lcg >> 24) - 128;
        const int32_t v = tri(k, P[i]) * M[i] + 16 * noise;
        in->x[i] = (pz_real)v * SCALE[phase][i];
    }
    in->r = k >= 50u ? (pz_real)10737 * 0x1p-30f : (pz_real)0;
    if (k % 397u == 396u) in->x[1] = __builtin_nanf("");
}

/* ---- checks -------------------------------------------------------------------------- */
static int fpu_ok(void)
{
    if (((*(volatile uint32_t *)0xE000ED88u >> 20) & 0xFu) != 0xFu) return 0;
    volatile float two = 2.0f;
    return bits(__builtin_sqrtf(two)) == 0x3FB504F3u && bits(two * 1.5f) == 0x40400000u;
}

static uint32_t fnv1a(uint32_t h, uint32_t v)
{
    for (int i = 0; i < 4; ++i) {
        h ^= (v >> (8 * i)) & 0xFFu;
        h *= 16777619u;
    }
    return h;
}

/* ---- benchmark ----------------------------------------------------------------------- */
__attribute__((noinline)) static uint32_t empty_step(pz_icsmc_t *c, const pz_icsmc_input_t *in,
                                                     pz_icsmc_output_t *out)
{
    __asm volatile("" ::"r"(c), "r"(in), "r"(out) : "memory");
    return 0;
}

typedef uint32_t (*step_fn)(pz_icsmc_t *, const pz_icsmc_input_t *, pz_icsmc_output_t *);

/* Ticks for PZ_BENCH_N steps starting at sequence index k0; *max_one the largest single
 * call (counter read overhead included; resolution 1 tick). */
static uint32_t bench_loop(pz_icsmc_t *c, step_fn fn, uint32_t k0, uint32_t *max_one)
{
    gen_t g = {12345u, 3u * PZ_BENCH_N};
    pz_icsmc_input_t in;
    pz_icsmc_output_t out;
    uint32_t total = 0, mx = 0;
    for (uint32_t k = 0; k < PZ_BENCH_N; ++k) {
        gen_input(&g, k0 + k, &in);
        const uint32_t t0 = board_counter_read();
        (void)fn(c, &in, &out);
        const uint32_t dt = board_counter_read() - t0;
        total += dt;
        if (dt > mx) mx = dt;
    }
    *max_one = mx;
    return total;
}

static void bench_case(const char *name, const pz_icsmc_params_t *p, uint32_t phase)
{
    static pz_icsmc_t c;
    (void)pz_icsmc_init(&c, p);
    uint32_t mx_step, mx_base;
    const uint32_t k0 = phase * PZ_BENCH_N;
    const uint32_t t_step = bench_loop(&c, pz_icsmc_step, k0, &mx_step);
    const uint32_t t_base = bench_loop(&c, empty_step, k0, &mx_base);
    const uint32_t v[5] = {PZ_BENCH_N, t_step, t_base, mx_step, mx_base};
    pz_bench_line("BENCH", name, v, 5u);
}

/* ---- the firmware's whole control step (main.c's ISR path + the frame codec) -------- */
static pz_frame_decoder_t bdec;
static pz_frame_t bframe;

/* The two halves of the codec, inlined into both measured steps below (so each step's
 * code is what it was when they were written out). */
__attribute__((always_inline)) static inline int rx_request(const uint8_t *wire, uint32_t n,
                                                            pz_msg_control_request_t *m)
{
    int r = PZ_FRAME_NONE;
    for (uint32_t i = 0; i < n; ++i) r = pz_frame_decoder_feed(&bdec, wire[i], &bframe);
    return r == PZ_FRAME_READY &&
           pz_msg_control_request_decode(m, bframe.payload, bframe.len) == PZ_ERR_OK;
}

__attribute__((always_inline)) static inline uint32_t tx_output(
    const pz_msg_control_output_t *co, uint8_t *tx)
{
    uint8_t pl[PZ_MSG_CONTROL_OUTPUT_LEN];
    (void)pz_msg_control_output_encode(co, pl, sizeof pl);
    return (uint32_t)pz_frame_encode(PZ_MSG_CONTROL_OUTPUT, bframe.seq, pl, sizeof pl, tx,
                                     PZ_FRAME_WIRE_MAX);
}

__attribute__((noinline)) static uint32_t full_step(pz_icsmc_t *c, pz_observer_t *o,
                                                    const uint8_t *wire, uint32_t n,
                                                    uint8_t *tx)
{
    pz_msg_control_request_t m;
    if (!rx_request(wire, n, &m)) return 0u;
    const pz_observer_meas_t meas = {{m.tip_displacement, m.charge, m.current}};
    pz_observer_output_t est;
    uint32_t st = pz_observer_correct(o, &meas, &est);
    pz_icsmc_input_t in = {{est.x[0], est.x[1], est.x[2], est.x[3]}, m.reference};
    pz_icsmc_output_t out;
    st |= pz_icsmc_step(c, &in, &out);
    st |= pz_observer_predict(o, out.u);
    const pz_msg_control_output_t co = {out.u, (uint16_t)(st & 0x0FFFu), bframe.seq};
    return tx_output(&co, tx);
}

/* The frame codec alone: the same decode + encode, no observer, no controller. */
__attribute__((noinline)) static uint32_t codec_step(pz_icsmc_t *c, pz_observer_t *o,
                                                     const uint8_t *wire, uint32_t n,
                                                     uint8_t *tx)
{
    (void)c;
    (void)o;
    pz_msg_control_request_t m;
    if (!rx_request(wire, n, &m)) return 0u;
    const pz_msg_control_output_t co = {m.reference, 0u, bframe.seq};
    return tx_output(&co, tx);
}

__attribute__((noinline)) static uint32_t empty_full(pz_icsmc_t *c, pz_observer_t *o,
                                                     const uint8_t *wire, uint32_t n,
                                                     uint8_t *tx)
{
    __asm volatile("" ::"r"(c), "r"(o), "r"(wire), "r"(n), "r"(tx) : "memory");
    return 0;
}

typedef uint32_t (*full_fn)(pz_icsmc_t *, pz_observer_t *, const uint8_t *, uint32_t,
                            uint8_t *);

static uint32_t bench_full_loop(pz_icsmc_t *c, pz_observer_t *o, full_fn fn, uint32_t k0,
                                uint32_t *max_one, uint32_t *bad)
{
    gen_t g = {12345u, 3u * PZ_BENCH_N};
    pz_icsmc_input_t x;
    uint8_t wire[PZ_FRAME_WIRE_MAX], tx[PZ_FRAME_WIRE_MAX], pl[PZ_MSG_CONTROL_REQUEST_LEN];
    uint32_t total = 0, mx = 0;
    for (uint32_t k = 0; k < PZ_BENCH_N; ++k) {
        gen_input(&g, k0 + k, &x);
        /* measurements y = [phi_l q, Q, dQ] of the synthetic state */
        const pz_msg_control_request_t m = {0.72f * x.x[0], x.x[2], x.x[3], x.r};
        (void)pz_msg_control_request_encode(&m, pl, sizeof pl);
        const uint32_t n = (uint32_t)pz_frame_encode(PZ_MSG_CONTROL_REQUEST, (uint16_t)k, pl,
                                                     sizeof pl, wire, sizeof wire);
        const uint32_t t0 = board_counter_read();
        const uint32_t sent = fn(c, o, wire, n, tx);
        const uint32_t dt = board_counter_read() - t0;
        if (fn != empty_full && sent == 0u) *bad = *bad + 1u;
        total += dt;
        if (dt > mx) mx = dt;
    }
    *max_one = mx;
    return total;
}

static void bench_full(const char *name, full_fn fn, const pz_icsmc_params_t *p,
                       const pz_observer_params_t *op, uint32_t phase)
{
    static pz_icsmc_t c;
    static pz_observer_t o;
    (void)pz_icsmc_init(&c, p);
    (void)pz_observer_init(&o, op);
    pz_frame_decoder_init(&bdec);
    uint32_t mx_step, mx_base, bad = 0;
    const uint32_t k0 = phase * PZ_BENCH_N;
    const uint32_t t_step = bench_full_loop(&c, &o, fn, k0, &mx_step, &bad);
    const uint32_t t_base = bench_full_loop(&c, &o, empty_full, k0, &mx_base, &bad);
    /* the last value: frames the decoder did not return, must be 0 */
    const uint32_t v[6] = {PZ_BENCH_N, t_step, t_base, mx_step, mx_base, bad};
    pz_bench_line("BENCH", name, v, 6u);
}

int main(void)
{
    board_init();
    pz_bench_puts("PZFW selftest board=");
    pz_bench_puts(board_name);
    pz_bench_puts(" controller=" PZ_GEN_CONTROLLER_NAME " rate_hz=");
    pz_bench_put_dec((uint32_t)PZ_GEN_RATE_HZ);
    pz_bench_putc('\n');
    if (!fpu_ok()) {
        pz_bench_puts("FAIL fpu\n");
        sh_exit(EXIT_FPU);
    }
    static pz_icsmc_t ctl;
    if (pz_icsmc_init(&ctl, &pz_default_params) != PZ_OK) {
        pz_bench_puts("FAIL params\n");
        sh_exit(EXIT_PARAMS);
    }
    gen_t g = {12345u, PZ_SELFTEST_N};
    uint32_t h = 2166136261u;
    for (uint32_t k = 0; k < PZ_SELFTEST_N; ++k) {
        pz_icsmc_input_t in;
        pz_icsmc_output_t out;
        gen_input(&g, k, &in);
        (void)pz_icsmc_step(&ctl, &in, &out);
        const uint32_t w[6] = {bits(out.u), bits(out.u_unsat), bits(out.s), bits(out.z),
                               bits(out.fhat), out.status};
        pz_bench_puts("S ");
        pz_bench_put_dec(k);
        for (int i = 0; i < 6; ++i) {
            pz_bench_putc(' ');
            pz_bench_put_hex(w[i]);
            h = fnv1a(h, w[i]);
        }
        pz_bench_putc('\n');
    }
    pz_bench_puts("CHK ");
    pz_bench_put_hex(h);
    pz_bench_putc('\n');

    if (pz_bench_calibrate(100000u) == 0) { /* else it printed the CAL line */
        pz_bench_puts("FAIL counter\n");
        sh_exit(EXIT_COUNTER);
    }

    bench_case("paper4_small", &pz_default_params, 0);
    bench_case("paper4_sat", &pz_default_params, 1);
    /* Worst case for the budget: 5 MRC elements, all finite so all can slip
     * (element 5 of Table 1 with a finite slip field), |Q| ~ 1e-3 C, saturating. */
    static pz_icsmc_params_t p5;
    p5 = pz_default_params;
    p5.mrc.n_elements = 5u;
    p5.mrc.beta[4] = (pz_real)1.67796e6;
    p5.mrc.e_rc[4] = (pz_real)0.2e6;
    bench_case("mrc5_slip_worst", &p5, 2);
    /* The firmware's control step: frame decode + observer + ICSMC + predict + encode. */
    bench_full("codec_only", codec_step, &pz_default_params, &pz_default_observer_params, 1);
    bench_full("full_paper4_sat", full_step, &pz_default_params, &pz_default_observer_params, 1);
    static pz_observer_params_t o5;
    o5 = pz_default_observer_params;
    o5.mrc = p5.mrc; /* the observer's MRC with the same 5 slipping elements */
    bench_full("full_mrc5_worst", full_step, &p5, &o5, 2);
    pz_bench_puts("END 0\n");
    sh_exit(EXIT_OK);
}
