/* Host link: the protocol v1 frame codec on the UART, see link.h. */
#include "link.h"

#include <string.h>

#include "board/board.h"
#include "pz/pz_protocol.h"

static pz_frame_decoder_t dec;
static pz_frame_t rx_frame;
static link_service_fn on_service;

/* Mailbox: the main loop fills mbox[!pub], then flips pub. The ISR preempts the main
 * loop (never the reverse), so its read of mbox[pub] is never torn. */
static link_request_t mbox[2];
static volatile uint32_t mbox_pub;
static volatile uint32_t mbox_seq; /* incremented per published request */
static uint32_t isr_seen;          /* ISR-private: last mbox_seq consumed */

#define TX_RING 256u /* power of two; > 3 largest frames */
static uint8_t tx_ring[TX_RING];
static volatile uint32_t tx_head; /* written by the producers */
static volatile uint32_t tx_tail; /* written by the main loop */

static volatile uint32_t tx_dropped, err_flag;
volatile uint32_t link_host_activity; /* set per valid frame, cleared by the servo ISR */

void link_init(link_service_fn service)
{
    pz_frame_decoder_init(&dec);
    on_service = service;
    mbox_pub = 0;
    mbox_seq = 0;
    isr_seen = 0;
    tx_head = tx_tail = 0;
    tx_dropped = err_flag = 0;
}

static void publish(const pz_frame_t *f)
{
    const uint32_t w = mbox_pub ^ 1u;
    link_request_t *r = &mbox[w];
    r->seq = f->seq;
    float v[5] = {0}; /* the request's values in link_request_t.v order */
    if (f->msg_id == PZ_MSG_CONTROL_REQUEST) {
        pz_msg_control_request_t m;
        if (pz_msg_control_request_decode(&m, f->payload, f->len) != PZ_ERR_OK) return;
        r->kind = LINK_REQ_CONTROL;
        v[0] = m.tip_displacement; v[1] = m.charge; v[2] = m.current; v[3] = m.reference;
    } else {
        pz_msg_state_command_t m;
        if (pz_msg_state_command_decode(&m, f->payload, f->len) != PZ_ERR_OK) return;
        r->kind = LINK_REQ_STATE;
        v[0] = m.q; v[1] = m.dq; v[2] = m.charge; v[3] = m.dcharge; v[4] = m.reference;
    }
    for (int i = 0; i < 5; ++i) r->v[i] = (pz_real)v[i];
    mbox_pub = w;
    mbox_seq = mbox_seq + 1u;
}

int link_poll(void)
{
    int busy = 0;
    for (int budget = 64; budget > 0; --budget) {
        const int c = board_uart_getc();
        if (c < 0) break;
        busy = 1;
        const int r = pz_frame_decoder_feed(&dec, (uint8_t)c, &rx_frame);
        if (r == PZ_FRAME_READY) {
            link_host_activity = 1u;
            if (rx_frame.msg_id == PZ_MSG_CONTROL_REQUEST || rx_frame.msg_id == PZ_MSG_STATE_COMMAND) {
                publish(&rx_frame);
            } else if (on_service) {
                on_service(&rx_frame);
            }
        } else if (r < 0) {
            err_flag = 1u;
        }
    }
    while (tx_tail != tx_head) {
        busy = 1; /* bytes still to send: do not sleep */
        if (!board_uart_putc(tx_ring[tx_tail & (TX_RING - 1u)])) break;
        tx_tail = tx_tail + 1u;
    }
    return busy;
}

int link_take_request(link_request_t *req)
{
    const uint32_t seq = mbox_seq;
    if (seq == isr_seen) return 0;
    isr_seen = seq;
    *req = mbox[mbox_pub];
    return 1;
}

static int ring_put(const uint8_t *buf, uint32_t n)
{
    const uint32_t head = tx_head;
    if (n == 0u || TX_RING - (head - tx_tail) < n) {
        tx_dropped = tx_dropped + 1u;
        err_flag = 1u;
        return 0;
    }
    for (uint32_t i = 0; i < n; ++i) tx_ring[(head + i) & (TX_RING - 1u)] = buf[i];
    tx_head = head + n;
    return 1;
}

int link_send_isr(uint8_t msg_id, uint16_t seq, const uint8_t *payload, size_t len)
{
    uint8_t buf[PZ_FRAME_WIRE_MAX];
    const size_t n = pz_frame_encode(msg_id, seq, payload, len, buf, sizeof buf);
    return ring_put(buf, (uint32_t)n);
}

int link_send_main(uint8_t msg_id, uint16_t seq, const uint8_t *payload, size_t len)
{
    uint8_t buf[PZ_FRAME_WIRE_MAX];
    const size_t n = pz_frame_encode(msg_id, seq, payload, len, buf, sizeof buf);
    board_irq_disable();
    const int ok = ring_put(buf, (uint32_t)n);
    board_irq_enable();
    return ok;
}

int link_send_main_if_room(uint8_t msg_id, uint16_t seq, const uint8_t *payload, size_t len)
{
    uint8_t buf[PZ_FRAME_WIRE_MAX];
    const size_t n = pz_frame_encode(msg_id, seq, payload, len, buf, sizeof buf);
    board_irq_disable();
    int ok = 0;
    if (n > 0u && TX_RING - (tx_head - tx_tail) >= n) ok = ring_put(buf, (uint32_t)n);
    board_irq_enable();
    return ok;
}

int link_take_error_flag(void)
{
    const int f = (int)err_flag;
    err_flag = 0;
    return f;
}

const pz_frame_counters_t *link_rx_counters(void) { return &dec.counters; }
uint32_t link_tx_dropped(void) { return tx_dropped; }
