/**
 * @file pz_frame.h
 * @brief Serial framing: CRC-16/CCITT-FALSE, COBS, frame encode, streaming decoder.
 *
 * Wire format (docs/protocol.md):
 *
 *     COBS( msg_id u8 | seq u16 LE | len u8 | payload[len] | crc16 LE ) 0x00
 *
 * CRC-16/CCITT-FALSE: poly 0x1021, init 0xFFFF, not reflected, xorout 0, over msg_id ..
 * payload; check value pz_crc16("123456789") = 0x29B1. One lookup per byte in a 512-byte
 * table in flash (the bitwise loop cost ~40 instructions per byte on a Cortex-M4).
 *
 * Return convention (pz/pz_control.h): int results are >= 0 on success and -PZ_ERR_* on
 * failure; size results are 0 on failure. NULL pointers are a failure, never a crash.
 *
 * No heap, no recursion, every loop bounded by PZ_FRAME_ENCODED_MAX; the decoder holds
 * one fixed buffer and can be fed from an ISR (one byte per call, O(1) except at a
 * delimiter, where it is O(PZ_FRAME_ENCODED_MAX)). The Python twin is
 * piezoctl.protocol.framing.FrameDecoder: same checks, same order, same counters.
 */
#ifndef PZ_FRAME_H
#define PZ_FRAME_H

#include <stddef.h>
#include <stdint.h>

#include "pz/pz_protocol.h"

#ifdef __cplusplus
extern "C" {
#endif

/**
 * @brief CRC-16/CCITT-FALSE of n bytes.
 * @param data bytes (NULL: the CRC of nothing, 0xFFFF)
 * @param n    number of bytes
 * @return the CRC
 */
uint16_t pz_crc16(const uint8_t *data, size_t n);
/**
 * @brief Continue a CRC-16/CCITT-FALSE.
 * @param crc  the CRC so far (start with 0xFFFF)
 * @param data bytes (NULL: crc unchanged)
 * @param n    number of bytes
 * @return the updated CRC
 */
uint16_t pz_crc16_update(uint16_t crc, const uint8_t *data, size_t n);

/** Worst-case COBS output size for n input bytes (no delimiter). */
#define PZ_COBS_MAX_ENCODED(n) ((n) + (n) / 254u + 1u)

/**
 * @brief COBS-encode n bytes into out (no 0x00 in the output, no delimiter appended).
 * @param in  bytes to encode (may be NULL when n == 0)
 * @param n   number of bytes
 * @param out output buffer
 * @param cap its size
 * @return bytes written, or 0 if cap < PZ_COBS_MAX_ENCODED(n) or a pointer is NULL.
 */
size_t pz_cobs_encode(const uint8_t *in, size_t n, uint8_t *out, size_t cap);

/**
 * @brief COBS-decode n bytes (without the delimiter) into out; out == in is allowed.
 * @param in      encoded bytes (may be NULL when n == 0)
 * @param n       number of bytes
 * @param out     output buffer
 * @param cap     its size
 * @param out_len out: decoded length (on success)
 * @return PZ_ERR_OK, or -PZ_ERR_GARBAGE (a 0x00, a code past the end, cap too small or
 *         a NULL pointer).
 */
pz_err_t pz_cobs_decode(const uint8_t *in, size_t n, uint8_t *out, size_t cap, size_t *out_len);

/**
 * @brief Build one frame (with its trailing 0x00) into out.
 * @param msg_id  message id
 * @param seq     sequence number
 * @param payload payload bytes
 * @param len     payload length (<= PZ_FRAME_PAYLOAD_MAX)
 * @param out     output buffer
 * @param cap     its size (PZ_FRAME_WIRE_MAX always suffices)
 * @return bytes written (<= PZ_FRAME_WIRE_MAX), or 0 if len > PZ_FRAME_PAYLOAD_MAX, cap
 *         is too small or a pointer is NULL (payload may be NULL when len == 0).
 */
size_t pz_frame_encode(uint8_t msg_id, uint16_t seq, const uint8_t *payload, size_t len,
                       uint8_t *out, size_t cap);

/** A validated frame. */
typedef struct {
    uint8_t msg_id;
    uint16_t seq;
    uint8_t len;
    uint8_t payload[PZ_FRAME_PAYLOAD_MAX];
} pz_frame_t;

/** Decoder counters (saturate at UINT32_MAX; never wrap). */
typedef struct {
    uint32_t frames_ok;   /**< valid frames returned */
    uint32_t bad_crc;     /**< CRC mismatch */
    uint32_t bad_length;  /**< len field != frame, or wrong payload size for the msg id */
    uint32_t overlong;    /**< more than PZ_FRAME_ENCODED_MAX bytes before a delimiter */
    uint32_t garbage;     /**< invalid COBS, or shorter than header + CRC */
    uint32_t unknown_msg; /**< valid frame, unknown message id */
} pz_frame_counters_t;

/** Streaming decoder state (caller-owned; pz_frame_decoder_init before use). */
typedef struct {
    uint8_t buf[PZ_FRAME_ENCODED_MAX];
    uint16_t n;       /**< bytes in buf */
    uint8_t overflow; /**< the current frame exceeded buf: drop it at the delimiter */
    pz_frame_counters_t counters;
} pz_frame_decoder_t;

#define PZ_FRAME_NONE 0  /**< feed: nothing completed */
#define PZ_FRAME_READY 1 /**< feed: *out holds a valid frame */

/**
 * @brief Clear the buffer and the counters.
 * @param d decoder (NULL: nothing happens)
 */
void pz_frame_decoder_init(pz_frame_decoder_t *d);
/**
 * @brief Drop a partial frame (keep the counters), e.g. after a UART framing error.
 * @param d decoder (NULL: nothing happens)
 */
void pz_frame_decoder_reset(pz_frame_decoder_t *d);

/**
 * @brief Feed one received byte.
 *
 * At a 0x00 delimiter the buffered frame is checked in this order: empty -> ignored
 * (idle fill, PZ_FRAME_NONE); overflowed -> overlong; invalid COBS or < 6 bytes ->
 * garbage; CRC -> bad_crc; len != actual -> bad_length; unknown id -> unknown_msg;
 * payload size != the message's -> bad_length. Decoding restarts after every delimiter,
 * so the decoder resynchronises on the next one.
 *
 * @param d    decoder (initialised with pz_frame_decoder_init)
 * @param byte the received byte
 * @param out  where a completed frame goes
 * @return PZ_FRAME_READY (frame in *out), PZ_FRAME_NONE (also for a NULL pointer), or
 *         -PZ_ERR_<reason> when a frame was dropped (and counted).
 */
pz_err_t pz_frame_decoder_feed(pz_frame_decoder_t *d, uint8_t byte, pz_frame_t *out);

#ifdef __cplusplus
}
#endif
#endif /* PZ_FRAME_H */
