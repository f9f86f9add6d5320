/* Host link, see link.h. */
#include "link.h"

#include <string.h>

#include "board/board.h"

/* ---- codec (swap this block for the COBS + CRC-16 frame codec) ---------------------- */

static uint8_t sum8(const uint8_t *p, uint32_t n)
{
    uint32_t s = 0;
    for (uint32_t i = 0; i < n; ++i) s += p[i];
    return (uint8_t)(0xFFu - (s & 0xFFu));
}

int link_codec_feed(link_codec_t *c, uint8_t byte, link_request_t *req)
{
    if (c->n == 0 && byte != LINK_REQ_SYNC) return 0; /* hunting for sync */
    c->buf[c->n++] = byte;
    if (c->n < LINK_REQ_SIZE) return 0;
    c->n = 0;
    if (sum8(&c->buf[1], LINK_REQ_SIZE - 2u) != c->buf[LINK_REQ_SIZE - 1u]) {
        /* Resynchronise on the next sync byte inside the rejected frame, if any. */
        for (uint32_t i = 1; i < LINK_REQ_SIZE; ++i) {
            if (c->buf[i] == LINK_REQ_SYNC) {
                c->n = LINK_REQ_SIZE - i;
                memmove(c->buf, &c->buf[i], c->n);
                break;
            }
        }
        return -1;
    }
    req->seq = c->buf[1];
    float v[5];
    memcpy(v, &c->buf[2], sizeof v); /* little-endian target: the wire order */
    for (int i = 0; i < 4; ++i) req->in.x[i] = (pz_real)v[i];
    req->in.r = (pz_real)v[4];
    return 1;
}

uint32_t link_codec_encode_reply(const link_reply_t *rep, uint8_t *buf)
{
    buf[0] = LINK_REP_SYNC;
    buf[1] = rep->seq;
    memcpy(&buf[2], &rep->u, 4);
    memcpy(&buf[6], &rep->status, 2);
    memcpy(&buf[8], &rep->tick, 4);
    buf[12] = sum8(&buf[1], LINK_REP_SIZE - 2u);
    return LINK_REP_SIZE;
}

/* ---- plumbing ------------------------------------------------------------------------ */

static link_codec_t codec;
/* Mailbox: the main loop fills mbox[!pub], then flips pub. The ISR preempts the main
 * loop (never the reverse), so its read of mbox[pub] is never torn. */
static link_request_t mbox[2];
static volatile uint32_t mbox_pub;
static volatile uint32_t mbox_seq; /* incremented per published request */
static uint32_t isr_seen;          /* ISR-private: last mbox_seq consumed */

#define TX_RING 256u /* power of two; > 8 replies */
static uint8_t tx_ring[TX_RING];
static volatile uint32_t tx_head; /* written by the ISR */
static volatile uint32_t tx_tail; /* written by the main loop */

static volatile uint32_t bad_frames, tx_dropped, err_flag;

void link_init(void)
{
    memset(&codec, 0, sizeof codec);
    mbox_pub = 0;
    mbox_seq = 0;
    isr_seen = 0;
    tx_head = tx_tail = 0;
    bad_frames = tx_dropped = err_flag = 0;
}

void link_poll(void)
{
    for (int budget = 64; budget > 0; --budget) {
        int c = board_uart_getc();
        if (c < 0) break;
        const uint32_t w = mbox_pub ^ 1u;
        int r = link_codec_feed(&codec, (uint8_t)c, &mbox[w]);
        if (r > 0) {
            mbox_pub = w;
            mbox_seq = mbox_seq + 1u;
        } else if (r < 0) {
            bad_frames = bad_frames + 1u;
            err_flag = 1u;
        }
    }
    while (tx_tail != tx_head) {
        if (!board_uart_putc(tx_ring[tx_tail & (TX_RING - 1u)])) break;
        tx_tail = tx_tail + 1u;
    }
}

int link_take_request(link_request_t *req)
{
    const uint32_t seq = mbox_seq;
    if (seq == isr_seen) return 0;
    isr_seen = seq;
    *req = mbox[mbox_pub];
    return 1;
}

void link_send_reply(const link_reply_t *rep)
{
    uint8_t buf[LINK_REP_MAX];
    const uint32_t n = link_codec_encode_reply(rep, buf);
    const uint32_t head = tx_head;
    if (TX_RING - (head - tx_tail) < n) {
        tx_dropped = tx_dropped + 1u;
        err_flag = 1u;
        return;
    }
    for (uint32_t i = 0; i < n; ++i) tx_ring[(head + i) & (TX_RING - 1u)] = buf[i];
    tx_head = head + n;
}

uint32_t link_bad_frames(void) { return bad_frames; }
uint32_t link_tx_dropped(void) { return tx_dropped; }

int link_take_error_flag(void)
{
    const int f = (int)err_flag;
    err_flag = 0;
    return f;
}
