/**
 * @file link.h
 * @brief The host link over the UART: the piezoctl protocol v1 (docs/protocol.md).
 *
 * Frames are COBS( msg_id | seq u16 | len | payload | crc16 ) 0x00, decoded by
 * pz_frame_decoder_feed and built by pz_frame_encode (controller_c/src/pz_frame.c); the
 * payloads by the generated pz_msg_* codecs (pz_protocol.c). Two contexts share the link:
 *
 *   - the main loop (link_poll): moves received bytes through the frame decoder. A
 *     ControlRequest or StateCommand goes into a double-buffered mailbox for the SysTick
 *     ISR (a newer one overwrites an unconsumed one); every other valid frame is handed to
 *     the service callback (Heartbeat, ParamGet, ParamSet: main.c), which answers with
 *     link_send_main(). It also drains the TX ring into the UART.
 *   - the SysTick ISR: link_take_request(), then link_send_isr() for its ControlOutput.
 *
 * TX ring: the ISR writes without locking (it preempts the main loop, never the reverse);
 * the main loop's writes mask interrupts for the copy (< 80 bytes). Nothing ever blocks:
 * a full ring drops the frame and flags PZ_STATUS_LINK_ERR in the next ControlOutput, as
 * does any frame the decoder rejects (bad CRC, garbage, overlong, bad length, unknown id).
 */
#ifndef PZ_LINK_H
#define PZ_LINK_H

#include <stddef.h>
#include <stdint.h>

#include "pz/pz_frame.h"
#include "pz/pz_types.h"

#ifdef __cplusplus
extern "C" {
#endif

/** What the ISR runs for a request. */
#define LINK_REQ_CONTROL 1u /**< ControlRequest: v = tip, charge, current, reference */
#define LINK_REQ_STATE 2u   /**< StateCommand:   v = q, dq, Q, dQ, reference */

typedef struct {
    uint32_t kind; /**< LINK_REQ_* */
    uint16_t seq;
    pz_real v[5];
} link_request_t;

/** Service callback (main loop context) for every valid frame that is not a request. */
typedef void (*link_service_fn)(const pz_frame_t *frame);

void link_init(link_service_fn service);
/** Main loop: decode received bytes (at most 64 per call), drain the TX ring. Returns 1
 *  if it did anything (a byte moved), 0 if idle (then board_idle() may sleep). */
int link_poll(void);
/** ISR: the latest request, if one arrived since the last call (1), else 0. */
int link_take_request(link_request_t *req);
/** ISR: frame and queue a message (payload already encoded). 1 queued, 0 dropped. */
int link_send_isr(uint8_t msg_id, uint16_t seq, const uint8_t *payload, size_t len);
/** Main loop: the same, with interrupts masked around the ring update. */
int link_send_main(uint8_t msg_id, uint16_t seq, const uint8_t *payload, size_t len);
/** Consume the "bad frames or TX overflow since the last call" flag. */
/** Like link_send_main, but a full TX ring is not an error: returns 0 and sends nothing
 * (the caller retries later: the recorder stream). */
int link_send_main_if_room(uint8_t msg_id, uint16_t seq, const uint8_t *payload, size_t len);
/** Set to 1 by link_poll for every valid frame from the host (host-silence policy). */
extern volatile uint32_t link_host_activity;
int link_take_error_flag(void);
/** Diagnostics. */
const pz_frame_counters_t *link_rx_counters(void);
uint32_t link_tx_dropped(void);

#ifdef __cplusplus
}
#endif
#endif /* PZ_LINK_H */
