/* The payload codec over the message list PZ_MESSAGES (hand-written; included once, by the
 * generated pz_protocol.c, which defines PZ_MESSAGES and, in pz/pz_protocol.h, each
 * message's field list PZ_MSG_<M>_FIELDS(X) = X(wire type, member, offset) ...).
 *
 * One inline helper per wire type and direction (pz_proto_put_<t>, pz_proto_get_<t>, and the
 * 32-bit word conversions pz_proto_<t>_to_word / pz_proto_word_to_<t>): every message's
 * codec is the same code over its field list, unrolled by the compiler as spelled-out
 * per-message functions would be -- no table walk on the codec path.
 * Little-endian, packed, no heap, no recursion, O(payload). */
#ifndef PZ_PROTOCOL_CODEC_H
#define PZ_PROTOCOL_CODEC_H

#include "pz/pz_protocol.h"

#ifndef PZ_MESSAGES
#error "pz_protocol_codec.h is included by the generated pz_protocol.c only"
#endif

typedef union { float f; uint32_t u; } pz_proto_f32_bits_t;

static inline uint32_t pz_proto_f32_to_bits(float v)
{
    pz_proto_f32_bits_t c;
    c.f = v;
    return c.u;
}
static inline float pz_proto_f32_from_bits(uint32_t u)
{
    pz_proto_f32_bits_t c;
    c.u = u;
    return c.f;
}
static inline void pz_proto_put_u8(uint8_t *p, uint8_t v) { p[0] = v; }
static inline void pz_proto_put_u16(uint8_t *p, uint16_t v)
{
    p[0] = (uint8_t)(v & 0xFFu);
    p[1] = (uint8_t)(v >> 8);
}
static inline void pz_proto_put_u32(uint8_t *p, uint32_t v)
{
    p[0] = (uint8_t)(v & 0xFFu);
    p[1] = (uint8_t)((v >> 8) & 0xFFu);
    p[2] = (uint8_t)((v >> 16) & 0xFFu);
    p[3] = (uint8_t)(v >> 24);
}
static inline void pz_proto_put_i16(uint8_t *p, int16_t v) { pz_proto_put_u16(p, (uint16_t)v); }
static inline void pz_proto_put_i32(uint8_t *p, int32_t v) { pz_proto_put_u32(p, (uint32_t)v); }
static inline void pz_proto_put_f32(uint8_t *p, float v) { pz_proto_put_u32(p, pz_proto_f32_to_bits(v)); }
static inline uint8_t pz_proto_get_u8(const uint8_t *p) { return p[0]; }
static inline uint16_t pz_proto_get_u16(const uint8_t *p)
{
    return (uint16_t)((uint16_t)p[0] | (uint16_t)((uint16_t)p[1] << 8));
}
static inline uint32_t pz_proto_get_u32(const uint8_t *p)
{
    return (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) | ((uint32_t)p[3] << 24);
}
static inline int16_t pz_proto_get_i16(const uint8_t *p) { return (int16_t)pz_proto_get_u16(p); }
static inline int32_t pz_proto_get_i32(const uint8_t *p) { return (int32_t)pz_proto_get_u32(p); }
static inline float pz_proto_get_f32(const uint8_t *p) { return pz_proto_f32_from_bits(pz_proto_get_u32(p)); }

/* A field as one 32-bit word (pz_msg_encode_words / pz_msg_decode_words): unsigned values
 * zero-extended, signed ones as their two's-complement bits of the wire width, f32 as its
 * bits. */
static inline uint32_t pz_proto_u8_to_word(uint8_t v) { return (uint32_t)v; }
static inline uint8_t pz_proto_word_to_u8(uint32_t w) { return (uint8_t)w; }
static inline uint32_t pz_proto_u16_to_word(uint16_t v) { return (uint32_t)v; }
static inline uint16_t pz_proto_word_to_u16(uint32_t w) { return (uint16_t)w; }
static inline uint32_t pz_proto_u32_to_word(uint32_t v) { return v; }
static inline uint32_t pz_proto_word_to_u32(uint32_t w) { return w; }
static inline uint32_t pz_proto_i16_to_word(int16_t v) { return (uint32_t)(uint16_t)v; }
static inline int16_t pz_proto_word_to_i16(uint32_t w) { return (int16_t)(uint16_t)w; }
static inline uint32_t pz_proto_i32_to_word(int32_t v) { return (uint32_t)v; }
static inline int32_t pz_proto_word_to_i32(uint32_t w) { return (int32_t)w; }
static inline uint32_t pz_proto_f32_to_word(float v) { return pz_proto_f32_to_bits(v); }
static inline float pz_proto_word_to_f32(uint32_t w) { return pz_proto_f32_from_bits(w); }

/* One field (X(wire type, member, offset)) in each direction. */
#define PZ_PROTO_PUT(t, n, o) pz_proto_put_##t(&buf[o], m->n);
#define PZ_PROTO_GET(t, n, o) m->n = pz_proto_get_##t(&buf[o]);
#define PZ_PROTO_FROM_WORD(t, n, o) m.n = pz_proto_word_to_##t(w[k++]);
#define PZ_PROTO_TO_WORD(t, n, o) w[k++] = pz_proto_##t##_to_word(m.n);

/* A message's encode and decode (pz/pz_protocol.h) from its field list PZ_MSG_<M>_FIELDS. */
#define PZ_PROTO_CODEC(s, M, n_fields)                                                      \
    size_t pz_msg_##s##_encode(const pz_msg_##s##_t *m, uint8_t *buf, size_t cap)          \
    {                                                                                       \
        if (m == NULL || buf == NULL || cap < PZ_MSG_##M##_LEN) return 0u;                  \
        PZ_MSG_##M##_FIELDS(PZ_PROTO_PUT)                                                  \
        return PZ_MSG_##M##_LEN;                                                            \
    }                                                                                       \
    pz_err_t pz_msg_##s##_decode(pz_msg_##s##_t *m, const uint8_t *buf, size_t len)        \
    {                                                                                       \
        if (m == NULL || buf == NULL || len != PZ_MSG_##M##_LEN) return -PZ_ERR_BAD_LENGTH; \
        PZ_MSG_##M##_FIELDS(PZ_PROTO_GET)                                                  \
        return PZ_ERR_OK;                                                                   \
    }
PZ_MESSAGES(PZ_PROTO_CODEC)

pz_err_t pz_msg_payload_len(uint8_t msg_id)
{
#define PZ_PROTO_CASE_LEN(s, M, n_fields) case PZ_MSG_##M: return (int)PZ_MSG_##M##_LEN;
    switch (msg_id) {
    PZ_MESSAGES(PZ_PROTO_CASE_LEN)
    default: return -PZ_ERR_UNKNOWN_MSG;
    }
}

pz_err_t pz_msg_field_count(uint8_t msg_id)
{
#define PZ_PROTO_CASE_COUNT(s, M, n_fields) case PZ_MSG_##M: return n_fields;
    switch (msg_id) {
    PZ_MESSAGES(PZ_PROTO_CASE_COUNT)
    default: return -PZ_ERR_UNKNOWN_MSG;
    }
}

/* The start of a message's case in the word codecs: its struct m, the word index k, and
 * `short_words` returned when the caller's n_words cannot hold its fields. */
#define PZ_PROTO_WORDS_CASE(s, M, n_fields, short_words)                                    \
    case PZ_MSG_##M:                                                                        \
        if (n_words < n_fields##u) return short_words;                                      \
        {                                                                                   \
            pz_msg_##s##_t m;                                                               \
            size_t k = 0;                                                                   \
            (void)k;

size_t pz_msg_encode_words(uint8_t msg_id, const uint32_t *w, size_t n_words, uint8_t *buf,
                           size_t cap)
{
    if (w == NULL) return 0u;
#define PZ_PROTO_CASE_ENCODE_WORDS(s, M, n_fields)                                          \
    PZ_PROTO_WORDS_CASE(s, M, n_fields, 0u)                                                 \
        PZ_MSG_##M##_FIELDS(PZ_PROTO_FROM_WORD)                                            \
        return pz_msg_##s##_encode(&m, buf, cap);                                           \
    }
    switch (msg_id) {
    PZ_MESSAGES(PZ_PROTO_CASE_ENCODE_WORDS)
    default: return 0u;
    }
}

pz_err_t pz_msg_decode_words(uint8_t msg_id, const uint8_t *buf, size_t len, uint32_t *w,
                             size_t n_words)
{
    if (w == NULL) return -PZ_ERR_BAD_LENGTH;
#define PZ_PROTO_CASE_DECODE_WORDS(s, M, n_fields)                                          \
    PZ_PROTO_WORDS_CASE(s, M, n_fields, -PZ_ERR_BAD_LENGTH)                                 \
        const int rc = pz_msg_##s##_decode(&m, buf, len);                                   \
        if (rc != PZ_ERR_OK) return rc;                                                     \
        PZ_MSG_##M##_FIELDS(PZ_PROTO_TO_WORD)                                              \
        return PZ_ERR_OK;                                                                   \
    }
    switch (msg_id) {
    PZ_MESSAGES(PZ_PROTO_CASE_DECODE_WORDS)
    default: return -PZ_ERR_UNKNOWN_MSG;
    }
}

#endif /* PZ_PROTOCOL_CODEC_H */
