/* Serial framing: see pz/pz_frame.h. */
#include "pz/pz_frame.h"

uint16_t pz_crc16_update(uint16_t crc, const uint8_t *data, size_t n)
{
    if (data == NULL) return crc;
    for (size_t i = 0; i < n; ++i) {
        crc = (uint16_t)(crc ^ (uint16_t)((uint16_t)data[i] << 8));
        for (unsigned b = 0; b < 8u; ++b) {
            if (crc & 0x8000u)
                crc = (uint16_t)((uint16_t)(crc << 1) ^ 0x1021u);
            else
                crc = (uint16_t)(crc << 1);
        }
    }
    return crc;
}

uint16_t pz_crc16(const uint8_t *data, size_t n) { return pz_crc16_update(0xFFFFu, data, n); }

size_t pz_cobs_encode(const uint8_t *in, size_t n, uint8_t *out, size_t cap)
{
    if ((in == NULL && n > 0u) || out == NULL || cap < PZ_COBS_MAX_ENCODED(n)) return 0u;
    size_t code_at = 0u; /* where the current block's code byte goes */
    size_t o = 1u;
    uint8_t code = 1u;
    for (size_t i = 0; i < n; ++i) {
        if (in[i] == 0u) {
            out[code_at] = code;
            code_at = o++;
            code = 1u;
        } else {
            out[o++] = in[i];
            ++code;
            if (code == 0xFFu) {
                out[code_at] = code;
                code_at = o++;
                code = 1u;
            }
        }
    }
    out[code_at] = code;
    return o;
}

int pz_cobs_decode(const uint8_t *in, size_t n, uint8_t *out, size_t cap, size_t *out_len)
{
    if ((in == NULL && n > 0u) || out == NULL || out_len == NULL) return PZ_ERR_GARBAGE;
    size_t i = 0u, o = 0u;
    while (i < n) {
        const uint8_t code = in[i++];
        if (code == 0u || (size_t)(code - 1u) > n - i) return PZ_ERR_GARBAGE;
        for (uint8_t k = 1u; k < code; ++k) {
            const uint8_t b = in[i++];
            if (b == 0u || o >= cap) return PZ_ERR_GARBAGE;
            out[o++] = b; /* o < i: safe in place */
        }
        if (code != 0xFFu && i < n) {
            if (o >= cap) return PZ_ERR_GARBAGE;
            out[o++] = 0u;
        }
    }
    *out_len = o;
    return PZ_ERR_OK;
}

size_t pz_frame_encode(uint8_t msg_id, uint16_t seq, const uint8_t *payload, size_t len,
                       uint8_t *out, size_t cap)
{
    uint8_t raw[PZ_FRAME_RAW_MAX];
    if (len > PZ_FRAME_PAYLOAD_MAX || out == NULL || (payload == NULL && len > 0u)) return 0u;
    raw[0] = msg_id;
    raw[1] = (uint8_t)(seq & 0xFFu);
    raw[2] = (uint8_t)(seq >> 8);
    raw[3] = (uint8_t)len;
    for (size_t i = 0; i < len; ++i) raw[4u + i] = payload[i];
    const uint16_t crc = pz_crc16(raw, 4u + len);
    raw[4u + len] = (uint8_t)(crc & 0xFFu);
    raw[5u + len] = (uint8_t)(crc >> 8);
    const size_t n = 6u + len;
    if (cap < PZ_COBS_MAX_ENCODED(n) + 1u) return 0u;
    const size_t e = pz_cobs_encode(raw, n, out, cap - 1u);
    if (e == 0u) return 0u;
    out[e] = 0u;
    return e + 1u;
}

void pz_frame_decoder_reset(pz_frame_decoder_t *d)
{
    if (d == NULL) return;
    d->n = 0u;
    d->overflow = 0u;
}

void pz_frame_decoder_init(pz_frame_decoder_t *d)
{
    if (d == NULL) return;
    pz_frame_decoder_reset(d);
    d->counters.frames_ok = 0u;
    d->counters.bad_crc = 0u;
    d->counters.bad_length = 0u;
    d->counters.overlong = 0u;
    d->counters.garbage = 0u;
    d->counters.unknown_msg = 0u;
}

static int pz_frame_drop(uint32_t *counter, int err)
{
    if (*counter != UINT32_MAX) ++*counter;
    return -err;
}

/* Validate the buffered frame (called at a delimiter with n > 0 or overflow). */
static int pz_frame_finish(pz_frame_decoder_t *d, pz_frame_t *out)
{
    pz_frame_counters_t *c = &d->counters;
    size_t n = 0u;
    if (d->overflow) return pz_frame_drop(&c->overlong, PZ_ERR_OVERLONG);
    if (pz_cobs_decode(d->buf, d->n, d->buf, sizeof d->buf, &n) != PZ_ERR_OK)
        return pz_frame_drop(&c->garbage, PZ_ERR_GARBAGE);
    if (n < PZ_FRAME_OVERHEAD) return pz_frame_drop(&c->garbage, PZ_ERR_GARBAGE);
    const uint8_t *raw = d->buf;
    const uint16_t crc = (uint16_t)((uint16_t)raw[n - 2u] | (uint16_t)((uint16_t)raw[n - 1u] << 8));
    if (pz_crc16(raw, n - 2u) != crc) return pz_frame_drop(&c->bad_crc, PZ_ERR_BAD_CRC);
    const size_t len = n - PZ_FRAME_OVERHEAD;
    if ((size_t)raw[3] != len) return pz_frame_drop(&c->bad_length, PZ_ERR_BAD_LENGTH);
    const int expected = pz_msg_payload_len(raw[0]);
    if (expected < 0) return pz_frame_drop(&c->unknown_msg, PZ_ERR_UNKNOWN_MSG);
    if ((size_t)expected != len || len > PZ_FRAME_PAYLOAD_MAX)
        return pz_frame_drop(&c->bad_length, PZ_ERR_BAD_LENGTH);
    out->msg_id = raw[0];
    out->seq = (uint16_t)((uint16_t)raw[1] | (uint16_t)((uint16_t)raw[2] << 8));
    out->len = (uint8_t)len;
    for (size_t i = 0; i < len; ++i) out->payload[i] = raw[4u + i];
    if (c->frames_ok != UINT32_MAX) ++c->frames_ok;
    return PZ_FRAME_READY;
}

int pz_frame_decoder_feed(pz_frame_decoder_t *d, uint8_t byte, pz_frame_t *out)
{
    if (d == NULL || out == NULL) return PZ_FRAME_NONE;
    if (byte != 0u) {
        if (d->n < sizeof d->buf)
            d->buf[d->n++] = byte;
        else
            d->overflow = 1u;
        return PZ_FRAME_NONE;
    }
    if (d->n == 0u && !d->overflow) return PZ_FRAME_NONE; /* idle delimiter */
    const int rc = pz_frame_finish(d, out);
    pz_frame_decoder_reset(d);
    return rc;
}
