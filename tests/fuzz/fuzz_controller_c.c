/* libFuzzer harness over controller_c: frame decoder, COBS, protocol decoders, every
 * controller step, the observer and the MRC (ASan + UBSan; see tests/fuzz/Makefile).
 *
 * The first input byte picks the target; the rest drives it. Reals come from the input
 * either as one of a table of hostile values (NaN, +-inf, +-1e300 / +-FLT_MAX, subnormal,
 * -0, just past the voltage limit) or as a signed mantissa times a power of ten around
 * the physical magnitudes. Parameters start from the paper presets (fuzz_params.h,
 * generated) and get some of their words overwritten before init.
 *
 * Invariants (a violation aborts, so libFuzzer keeps the input):
 *   every controller step: out->status == the return value; only defined bits; a fault
 *   bit -> out->u == 0; always |u| <= u_limit <= 80 V and u finite; without a fault every
 *   output is finite; a non-finite input -> a fault bit.
 *   observer: without a fault the state, innovation and fhat are finite.
 *   MRC: PZ_OK -> fhat finite.
 *   frames: a frame the decoder returns has the message's payload length, decodes to
 *   words, and re-encodes to a frame the decoder returns unchanged; COBS round-trips.
 */
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "pz/pz_control.h"
#include "pz/pz_csmc.h"
#include "pz/pz_frame.h"
#include "pz/pz_icsmc.h"
#include "pz/pz_ivsc.h"
#include "pz/pz_lqr.h"
#include "pz/pz_mrc.h"
#include "pz/pz_observer.h"
#include "pz/pz_protocol.h"
#include "fuzz_params.h"

#define CHECK(c)                                                                   \
    do {                                                                           \
        if (!(c)) {                                                                \
            fprintf(stderr, "PZFUZZ invariant failed: %s (%s:%d)\n", #c, __FILE__, \
                    __LINE__);                                                     \
            abort();                                                               \
        }                                                                          \
    } while (0)

#define DEFINED_BITS                                                                  \
    (PZ_FAULT_INPUT | PZ_FAULT_PARAM | PZ_FAULT_STATE | PZ_FAULT_NUMERIC | PZ_FAULT_UNINIT | \
     PZ_STATUS_SATURATED | PZ_STATUS_INT_HELD)

typedef struct {
    const uint8_t *d;
    size_t n, i;
} rd_t;

static uint8_t rd_u8(rd_t *r) { return r->i < r->n ? r->d[r->i++] : 0u; }
static uint32_t rd_u32(rd_t *r)
{
    uint32_t v = 0;
    for (int k = 0; k < 4; ++k) v |= (uint32_t)rd_u8(r) << (8 * k);
    return v;
}
static int fin(pz_real v) { return __builtin_isfinite(v); }

static pz_real rd_real(rd_t *r, int exp_center)
{
    const uint8_t sel = rd_u8(r);
    if (sel >= 0xF0u) {
        static const double special[16] = {
            0.0, -0.0, __builtin_nan(""), __builtin_inf(), -__builtin_inf(), 1e300, -1e300,
            3.4028234e38, -3.4028234e38, 1e-45, 4.9e-324, 80.0, -80.000001, 1e-300, 1e30, -1e30};
        return (pz_real)special[sel & 15u];
    }
    const int16_t m = (int16_t)(rd_u8(r) | (rd_u8(r) << 8));
    int e = exp_center + (int)(sel % 16u) - 8; /* 10^(center-8 .. center+7) */
    double v = (double)m / 32768.0;
    while (e > 0) { v *= 10.0; --e; }
    while (e < 0) { v /= 10.0; ++e; }
    return (pz_real)v;
}

/* Overwrite some words of a parameter struct (reals or integer flags alike). */
static void mutate(rd_t *r, void *p, size_t size)
{
    const unsigned n = rd_u8(r) % 4u;
    for (unsigned k = 0; k < n; ++k) {
        const size_t nw = size / sizeof(pz_real);
        const size_t w = rd_u8(r) % nw;
        const uint8_t how = rd_u8(r) % 4u;
        pz_real *slot = (pz_real *)p + w;
        pz_real v;
        memcpy(&v, slot, sizeof v);
        if (how == 0) v = rd_real(r, 0);
        else if (how == 1) v = v * rd_real(r, 8);
        else if (how == 2) v = -v;
        else {
            uint32_t u = rd_u32(r) % 10u; /* an integer field: small values */
            memcpy(slot, &u, sizeof u);
            continue;
        }
        memcpy(slot, &v, sizeof v);
    }
}

static const int exp_x[4] = {-5, -3, -6, -4}; /* q [m], q' [m/s], Q [C], Q' [A] */

static void rd_input(rd_t *r, pz_ctrl_input_t *in)
{
    for (int i = 0; i < 4; ++i) in->x[i] = rd_real(r, exp_x[i]);
    in->r = rd_real(r, -5);
}

static int input_finite(const pz_ctrl_input_t *in)
{
    return fin(in->x[0]) && fin(in->x[1]) && fin(in->x[2]) && fin(in->x[3]) && fin(in->r);
}

static void check_out(uint32_t st, const pz_ctrl_output_t *o, pz_real u_limit, int init_ok,
                      int in_finite)
{
    CHECK(st == o->status);
    CHECK((st & ~(uint32_t)DEFINED_BITS) == 0u);
    CHECK(fin(o->u));
    CHECK(o->u <= (pz_real)PZ_U_ABS_MAX && o->u >= -(pz_real)PZ_U_ABS_MAX);
    if (st & PZ_FAULT_MASK) {
        CHECK(o->u == 0);
    } else {
        CHECK(init_ok);
        CHECK(in_finite);
        CHECK(o->u <= u_limit && o->u >= -u_limit);
        CHECK(fin(o->u_unsat) && fin(o->s) && fin(o->z) && fin(o->fhat));
    }
    if (!init_ok) CHECK(st & PZ_FAULT_MASK);
}

#define CONTROLLER_CASE(kind, T, P)                                                       \
    do {                                                                                  \
        static P p;                                                                       \
        static T c;                                                                       \
        memcpy(&p, fz_##kind##_bytes, sizeof p);                                          \
        mutate(&r, &p, sizeof p);                                                         \
        memset(&c, rd_u8(&r) & 1u ? 0 : 0xA5, sizeof c); /* zeroed or garbage memory */   \
        if (rd_u8(&r) % 8u == 0u) { /* step before init */                                \
            pz_ctrl_input_t in; pz_ctrl_output_t o;                                       \
            rd_input(&r, &in);                                                            \
            CHECK(pz_##kind##_step(&c, &in, &o) == PZ_FAULT_UNINIT && o.u == 0);          \
        }                                                                                 \
        const uint32_t st0 = pz_##kind##_init(&c, &p);                                    \
        CHECK(st0 == PZ_OK || st0 == PZ_FAULT_PARAM);                                     \
        CHECK((st0 == PZ_OK) == (pz_##kind##_check_params(&p) == PZ_OK));                 \
        const pz_real lim = p.u_limit;                                                    \
        const unsigned steps = 1u + rd_u8(&r) % 48u;                                      \
        for (unsigned k = 0; k < steps && r.i < r.n; ++k) {                               \
            pz_ctrl_input_t in; pz_ctrl_output_t o;                                       \
            rd_input(&r, &in);                                                            \
            const uint8_t op = rd_u8(&r);                                                 \
            if (op == 0xFFu) { (void)pz_##kind##_reset(&c); continue; }                  \
            uint32_t st;                                                                  \
            int inf = input_finite(&in);                                                  \
            if (EXTRA_FHAT && op >= 0xE0u) {                                              \
                const pz_real fh = rd_real(&r, 0);                                        \
                st = EXTRA_STEP(&c, &in, fh, &o);                                         \
                inf = inf && (fin(fh) || !p.use_fhat);                                    \
            } else {                                                                      \
                st = pz_##kind##_step(&c, &in, &o);                                       \
            }                                                                             \
            check_out(st, &o, lim, st0 == PZ_OK, inf);                                    \
        }                                                                                 \
    } while (0)

static void fuzz_frames(rd_t *r)
{
    static pz_frame_decoder_t d, d2;
    pz_frame_decoder_init(&d);
    pz_frame_t f, g;
    while (r->i < r->n) {
        const int rc = pz_frame_decoder_feed(&d, rd_u8(r), &f);
        CHECK(rc == PZ_FRAME_NONE || rc == PZ_FRAME_READY ||
              (rc < 0 && rc >= -PZ_ERR_VERSION_MISMATCH));
        if (rc != PZ_FRAME_READY) continue;
        CHECK(pz_msg_payload_len(f.msg_id) == (int)f.len);
        uint32_t w[PZ_MSG_FIELDS_MAX];
        CHECK(pz_msg_decode_words(f.msg_id, f.payload, f.len, w, PZ_MSG_FIELDS_MAX) == PZ_ERR_OK);
        uint8_t pl[PZ_FRAME_PAYLOAD_MAX], wire[PZ_FRAME_WIRE_MAX];
        const size_t n = pz_msg_encode_words(f.msg_id, w, PZ_MSG_FIELDS_MAX, pl, sizeof pl);
        CHECK(n == f.len && memcmp(pl, f.payload, n) == 0);
        const size_t e = pz_frame_encode(f.msg_id, f.seq, pl, n, wire, sizeof wire);
        CHECK(e > 0u && e <= PZ_FRAME_WIRE_MAX);
        pz_frame_decoder_init(&d2);
        int got = 0;
        for (size_t i = 0; i < e; ++i) {
            if (pz_frame_decoder_feed(&d2, wire[i], &g) == PZ_FRAME_READY) got = 1;
        }
        CHECK(got && g.msg_id == f.msg_id && g.seq == f.seq && g.len == f.len &&
              memcmp(g.payload, f.payload, f.len) == 0);
    }
}

static void fuzz_cobs(rd_t *r)
{
    const size_t n = r->n - r->i;
    const uint8_t *in = r->d + r->i;
    static uint8_t enc[4096], dec[4096];
    size_t m = 0;
    const int rc = pz_cobs_decode(in, n, dec, sizeof dec, &m);
    CHECK(rc == PZ_ERR_OK || rc == -PZ_ERR_GARBAGE);
    if (rc == PZ_ERR_OK) CHECK(m <= n);
    if (n <= 2000u) {
        const size_t e = pz_cobs_encode(in, n, enc, sizeof enc);
        CHECK(e > 0u && e <= PZ_COBS_MAX_ENCODED(n));
        for (size_t i = 0; i < e; ++i) CHECK(enc[i] != 0u);
        CHECK(pz_cobs_decode(enc, e, dec, sizeof dec, &m) == PZ_ERR_OK);
        CHECK(m == n && memcmp(dec, in, n) == 0);
    }
    r->i = r->n;
}

static void fuzz_decoders(rd_t *r)
{
    const uint8_t id = rd_u8(r);
    const size_t n = r->n - r->i;
    uint32_t w[PZ_MSG_FIELDS_MAX];
    const int rc = pz_msg_decode_words(id, r->d + r->i, n, w, PZ_MSG_FIELDS_MAX);
    const int len = pz_msg_payload_len(id);
    CHECK(rc == PZ_ERR_OK || rc == -PZ_ERR_BAD_LENGTH || rc == -PZ_ERR_UNKNOWN_MSG);
    CHECK((rc == -PZ_ERR_UNKNOWN_MSG) == (len < 0));
    CHECK((rc == PZ_ERR_OK) == (len >= 0 && (size_t)len == n));
    r->i = r->n;
}

static void fuzz_observer_loop(rd_t *r)
{
    static pz_observer_params_t op;
    static pz_icsmc_params_t cp;
    static pz_observer_t o;
    static pz_icsmc_t c;
    memcpy(&op, fz_observer_bytes, sizeof op);
    memcpy(&cp, fz_icsmc_bytes, sizeof cp);
    mutate(r, &op, sizeof op);
    const uint32_t so = pz_observer_init(&o, &op);
    CHECK(so == PZ_OK || so == PZ_FAULT_PARAM);
    const uint32_t sc = pz_icsmc_init(&c, &cp);
    CHECK(sc == PZ_OK);
    if (rd_u8(r) & 1u) {
        pz_real x0[4];
        for (int i = 0; i < 4; ++i) x0[i] = rd_real(r, exp_x[i]);
        (void)pz_observer_reset(&o, x0);
    }
    const unsigned steps = 1u + rd_u8(r) % 48u;
    for (unsigned k = 0; k < steps && r->i < r->n; ++k) {
        pz_observer_meas_t m;
        m.y[0] = rd_real(r, -5);
        m.y[1] = rd_real(r, -6);
        m.y[2] = rd_real(r, -4);
        pz_observer_output_t e;
        const uint32_t st = pz_observer_correct(&o, &m, &e);
        CHECK(st == e.status && (st & ~(uint32_t)DEFINED_BITS) == 0u);
        if (!(st & (PZ_FAULT_PARAM | PZ_FAULT_STATE | PZ_FAULT_UNINIT | PZ_FAULT_NUMERIC))) {
            for (int i = 0; i < 4; ++i) CHECK(fin(e.x[i]));
            for (int j = 0; j < 3; ++j) CHECK(fin(e.innov[j]));
            CHECK(fin(e.fhat));
        }
        pz_ctrl_input_t in = {{e.x[0], e.x[1], e.x[2], e.x[3]}, rd_real(r, -5)};
        pz_ctrl_output_t out;
        const uint32_t su = (rd_u8(r) & 1u) ? pz_icsmc_step_fhat(&c, &in, e.fhat, &out)
                                            : pz_icsmc_step(&c, &in, &out);
        check_out(su, &out, cp.u_limit, 1, input_finite(&in) && fin(e.fhat));
        const pz_real u = (rd_u8(r) % 8u == 0u) ? rd_real(r, 1) : out.u;
        const uint32_t sp = pz_observer_predict(&o, u);
        CHECK((sp & ~(uint32_t)DEFINED_BITS) == 0u);
        pz_real x[4];
        pz_observer_get_state(&o, x);
        if (!(o.status & PZ_FAULT_MASK)) {
            for (int i = 0; i < 4; ++i) CHECK(fin(x[i]));
        }
    }
}

static void fuzz_mrc(rd_t *r)
{
    static pz_mrc_params_t p;
    static pz_mrc_t m;
    memcpy(&p, fz_icsmc_bytes + offsetof(pz_icsmc_params_t, mrc), sizeof p);
    mutate(r, &p, sizeof p);
    const uint32_t s0 = pz_mrc_init(&m, &p);
    CHECK(s0 == PZ_OK || s0 == PZ_FAULT_PARAM);
    while (r->i < r->n) {
        pz_real f = 1;
        const pz_real q = rd_real(r, -6);
        const uint32_t st = (rd_u8(r) & 1u) ? pz_mrc_update(&m, q, &f) : pz_mrc_peek(&m, q, &f);
        CHECK((st & ~(uint32_t)DEFINED_BITS) == 0u);
        if (st == PZ_OK) CHECK(fin(f) && s0 == PZ_OK && fin(q));
        else CHECK(f == 0);
    }
}

static uint32_t no_extra(void *c, const pz_ctrl_input_t *in, pz_real f, pz_ctrl_output_t *o)
{
    (void)c; (void)in; (void)f; (void)o;
    return 0;
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    if (size < 1) return 0;
    rd_t r = {data, size, 1};
    switch (data[0] % 9u) {
    case 0: fuzz_frames(&r); break;
    case 1: fuzz_cobs(&r); break;
    case 2: fuzz_decoders(&r); break;
    case 3: {
#define EXTRA_FHAT 1
#define EXTRA_STEP pz_icsmc_step_fhat
        CONTROLLER_CASE(icsmc, pz_icsmc_t, pz_icsmc_params_t);
#undef EXTRA_FHAT
#undef EXTRA_STEP
        break;
    }
#define EXTRA_FHAT 0
#define EXTRA_STEP(a, b, c_, d) no_extra((void *)(a), b, c_, d)
    case 4: CONTROLLER_CASE(csmc, pz_csmc_t, pz_csmc_params_t); break;
    case 5: CONTROLLER_CASE(ivsc, pz_ivsc_t, pz_ivsc_params_t); break;
    case 6: CONTROLLER_CASE(lqr, pz_lqr_t, pz_lqr_params_t); break;
#undef EXTRA_FHAT
#undef EXTRA_STEP
    case 7: fuzz_observer_loop(&r); break;
    default: fuzz_mrc(&r); break;
    }
    return 0;
}
