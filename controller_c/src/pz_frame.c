/* Serial framing: see pz/pz_frame.h. */
#include "pz/pz_frame.h"

/* CRC-16/CCITT-FALSE (poly 0x1021, MSB first), one table lookup per byte: the bitwise
 * loop cost ~40 instructions per byte on a Cortex-M4 and dominated the firmware's step.
 * Table entry i = CRC of the byte i shifted through 8 rounds of the polynomial. */
static const uint16_t crc16_table[256] = {
    0x0000u, 0x1021u, 0x2042u, 0x3063u, 0x4084u, 0x50A5u, 0x60C6u, 0x70E7u,
    0x8108u, 0x9129u, 0xA14Au, 0xB16Bu, 0xC18Cu, 0xD1ADu, 0xE1CEu, 0xF1EFu,
    0x1231u, 0x0210u, 0x3273u, 0x2252u, 0x52B5u, 0x4294u, 0x72F7u, 0x62D6u,
    0x9339u, 0x8318u, 0xB37Bu, 0xA35Au, 0xD3BDu, 0xC39Cu, 0xF3FFu, 0xE3DEu,
    0x2462u, 0x3443u, 0x0420u, 0x1401u, 0x64E6u, 0x74C7u, 0x44A4u, 0x5485u,
    0xA56Au, 0xB54Bu, 0x8528u, 0x9509u, 0xE5EEu, 0xF5CFu, 0xC5ACu, 0xD58Du,
    0x3653u, 0x2672u, 0x1611u, 0x0630u, 0x76D7u, 0x66F6u, 0x5695u, 0x46B4u,
    0xB75Bu, 0xA77Au, 0x9719u, 0x8738u, 0xF7DFu, 0xE7FEu, 0xD79Du, 0xC7BCu,
    0x48C4u, 0x58E5u, 0x6886u, 0x78A7u, 0x0840u, 0x1861u, 0x2802u, 0x3823u,
    0xC9CCu, 0xD9EDu, 0xE98Eu, 0xF9AFu, 0x8948u, 0x9969u, 0xA90Au, 0xB92Bu,
    0x5AF5u, 0x4AD4u, 0x7AB7u, 0x6A96u, 0x1A71u, 0x0A50u, 0x3A33u, 0x2A12u,
    0xDBFDu, 0xCBDCu, 0xFBBFu, 0xEB9Eu, 0x9B79u, 0x8B58u, 0xBB3Bu, 0xAB1Au,
    0x6CA6u, 0x7C87u, 0x4CE4u, 0x5CC5u, 0x2C22u, 0x3C03u, 0x0C60u, 0x1C41u,
    0xEDAEu, 0xFD8Fu, 0xCDECu, 0xDDCDu, 0xAD2Au, 0xBD0Bu, 0x8D68u, 0x9D49u,
    0x7E97u, 0x6EB6u, 0x5ED5u, 0x4EF4u, 0x3E13u, 0x2E32u, 0x1E51u, 0x0E70u,
    0xFF9Fu, 0xEFBEu, 0xDFDDu, 0xCFFCu, 0xBF1Bu, 0xAF3Au, 0x9F59u, 0x8F78u,
    0x9188u, 0x81A9u, 0xB1CAu, 0xA1EBu, 0xD10Cu, 0xC12Du, 0xF14Eu, 0xE16Fu,
    0x1080u, 0x00A1u, 0x30C2u, 0x20E3u, 0x5004u, 0x4025u, 0x7046u, 0x6067u,
    0x83B9u, 0x9398u, 0xA3FBu, 0xB3DAu, 0xC33Du, 0xD31Cu, 0xE37Fu, 0xF35Eu,
    0x02B1u, 0x1290u, 0x22F3u, 0x32D2u, 0x4235u, 0x5214u, 0x6277u, 0x7256u,
    0xB5EAu, 0xA5CBu, 0x95A8u, 0x8589u, 0xF56Eu, 0xE54Fu, 0xD52Cu, 0xC50Du,
    0x34E2u, 0x24C3u, 0x14A0u, 0x0481u, 0x7466u, 0x6447u, 0x5424u, 0x4405u,
    0xA7DBu, 0xB7FAu, 0x8799u, 0x97B8u, 0xE75Fu, 0xF77Eu, 0xC71Du, 0xD73Cu,
    0x26D3u, 0x36F2u, 0x0691u, 0x16B0u, 0x6657u, 0x7676u, 0x4615u, 0x5634u,
    0xD94Cu, 0xC96Du, 0xF90Eu, 0xE92Fu, 0x99C8u, 0x89E9u, 0xB98Au, 0xA9ABu,
    0x5844u, 0x4865u, 0x7806u, 0x6827u, 0x18C0u, 0x08E1u, 0x3882u, 0x28A3u,
    0xCB7Du, 0xDB5Cu, 0xEB3Fu, 0xFB1Eu, 0x8BF9u, 0x9BD8u, 0xABBBu, 0xBB9Au,
    0x4A75u, 0x5A54u, 0x6A37u, 0x7A16u, 0x0AF1u, 0x1AD0u, 0x2AB3u, 0x3A92u,
    0xFD2Eu, 0xED0Fu, 0xDD6Cu, 0xCD4Du, 0xBDAAu, 0xAD8Bu, 0x9DE8u, 0x8DC9u,
    0x7C26u, 0x6C07u, 0x5C64u, 0x4C45u, 0x3CA2u, 0x2C83u, 0x1CE0u, 0x0CC1u,
    0xEF1Fu, 0xFF3Eu, 0xCF5Du, 0xDF7Cu, 0xAF9Bu, 0xBFBAu, 0x8FD9u, 0x9FF8u,
    0x6E17u, 0x7E36u, 0x4E55u, 0x5E74u, 0x2E93u, 0x3EB2u, 0x0ED1u, 0x1EF0u,
};

uint16_t pz_crc16_update(uint16_t crc, const uint8_t *data, size_t n)
{
    if (data == NULL) return crc;
    for (size_t i = 0; i < n; ++i) {
        crc = (uint16_t)((uint16_t)(crc << 8) ^ crc16_table[(uint8_t)((crc >> 8) ^ data[i])]);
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

pz_err_t pz_cobs_decode(const uint8_t *in, size_t n, uint8_t *out, size_t cap, size_t *out_len)
{
    if ((in == NULL && n > 0u) || out == NULL || out_len == NULL) return -PZ_ERR_GARBAGE;
    size_t i = 0u, o = 0u;
    while (i < n) {
        const uint8_t code = in[i++];
        if (code == 0u || (size_t)(code - 1u) > n - i) return -PZ_ERR_GARBAGE;
        for (uint8_t k = 1u; k < code; ++k) {
            const uint8_t b = in[i++];
            if (b == 0u || o >= cap) return -PZ_ERR_GARBAGE;
            out[o++] = b; /* o < i: safe in place */
        }
        if (code != 0xFFu && i < n) {
            if (o >= cap) return -PZ_ERR_GARBAGE;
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

pz_err_t pz_frame_decoder_feed(pz_frame_decoder_t *d, uint8_t byte, pz_frame_t *out)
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
