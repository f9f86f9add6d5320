/**
 * @file link.h
 * @brief The host link: requests (state + reference) in, replies (command + status) out.
 *
 * Split in two so the wire format can be swapped without touching the control loop:
 *   - the codec, link_codec_feed() / link_codec_encode_reply(): bytes <-> structs. This is
 *     the ONE place to replace with the COBS + CRC-16 frame codec of the protocol issue;
 *   - the plumbing (link_poll / link_take_request / link_send_reply): a double-buffered
 *     request mailbox written by the main loop and read by the SysTick ISR, and a TX ring
 *     filled by the ISR and drained by the main loop. Neither side ever blocks.
 *
 * Interim wire format (little-endian, fixed size):
 *   request  23 B: 0xA5, seq u8, x[0..3] f32, r f32, sum8
 *   reply    13 B: 0x5A, seq u8, u f32, status u16, tick u32, sum8
 * sum8 = 0xFF - (sum of the bytes between the sync byte and the checksum) mod 256.
 */
#ifndef PZ_LINK_H
#define PZ_LINK_H

#include <stdint.h>

#include "pz/pz_icsmc.h"

#ifdef __cplusplus
extern "C" {
#endif

#define LINK_REQ_SYNC 0xA5u
#define LINK_REP_SYNC 0x5Au
#define LINK_REQ_SIZE 23u
#define LINK_REP_SIZE 13u
#define LINK_REP_MAX 32u /* room for a future framed reply (COBS + CRC adds bytes) */

/* Firmware status bits in the reply, above the controller's PZ_* bits (0x0000-0x0FFF). */
#define FW_STATUS_WATCHDOG 0x1000u /* no request for the watchdog period: output is 0 V */
#define FW_STATUS_RESYNC 0x2000u   /* the controller was reset after a watchdog trip */
#define FW_STATUS_LINK_ERR 0x4000u /* bad frames or TX overflow since the last reply */

typedef struct {
    uint8_t seq;
    pz_icsmc_input_t in;
} link_request_t;

typedef struct {
    uint8_t seq;
    float u;
    uint16_t status;
    uint32_t tick;
} link_reply_t;

/* --- codec: the part to swap for COBS + CRC-16 ------------------------------------ */
typedef struct {
    uint8_t buf[LINK_REQ_SIZE];
    uint32_t n;
} link_codec_t;
/** Feed one received byte; returns 1 and fills *req when it completed a valid request,
 *  -1 on a rejected frame, 0 otherwise. */
int link_codec_feed(link_codec_t *c, uint8_t byte, link_request_t *req);
/** Encode a reply into buf (>= LINK_REP_MAX bytes); returns its length. */
uint32_t link_codec_encode_reply(const link_reply_t *rep, uint8_t *buf);

/* --- plumbing ---------------------------------------------------------------------- */
void link_init(void);
/** Main loop: move received bytes through the codec, drain the TX ring. Non-blocking. */
void link_poll(void);
/** ISR: the latest complete request, if one arrived since the last call (1), else 0. */
int link_take_request(link_request_t *req);
/** ISR: queue a reply; a full ring drops it and flags FW_STATUS_LINK_ERR next time. */
void link_send_reply(const link_reply_t *rep);
/** Counters for diagnostics. */
uint32_t link_bad_frames(void);
uint32_t link_tx_dropped(void);
/** Consume the "errors since the last reply" flag. */
int link_take_error_flag(void);

#ifdef __cplusplus
}
#endif
#endif /* PZ_LINK_H */
