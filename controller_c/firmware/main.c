/* piezoctl firmware: the ICSMC (+ MRC estimator) at a fixed rate in the SysTick ISR.
 *
 * Each period the ISR takes the latest request from the link (state x, reference r),
 * runs one pz_icsmc_step, drives the output and queues a reply. If no request arrived for
 * PZ_WATCHDOG_PERIODS periods in a row, the output is commanded to 0 V, one reply with
 * FW_STATUS_WATCHDOG is sent, and the controller is reset before the next request is used
 * (its integral and hysteresis memory no longer describe the plant). Between requests the
 * last command is held (zero-order hold). The main loop only moves bytes (link_poll).
 *
 * Build-time settings (Makefile): PZ_RATE_HZ, PZ_WATCHDOG_PERIODS; parameters from
 * params_gen.h (tools/gen_params.py). */
#include <stdint.h>

#include "board/board.h"
#include "link.h"
#include "params_gen.h"
#include "pz/pz_icsmc.h"

#ifndef PZ_RATE_HZ
#define PZ_RATE_HZ 10000u
#endif
#ifndef PZ_WATCHDOG_PERIODS
#define PZ_WATCHDOG_PERIODS 10u
#endif

static pz_icsmc_t ctl;
static volatile uint32_t tick;
static uint32_t missed = PZ_WATCHDOG_PERIODS; /* start tripped: 0 V until the first request */
static uint32_t tripped = 1;
static uint8_t last_seq;

void SysTick_Handler(void)
{
    const uint32_t t = tick + 1u;
    tick = t;
    link_request_t req;
    if (link_take_request(&req)) {
        uint16_t fw = 0;
        if (tripped) {
            pz_icsmc_reset(&ctl);
            tripped = 0;
            fw |= FW_STATUS_RESYNC;
        }
        missed = 0;
        pz_icsmc_output_t out;
        const uint32_t st = pz_icsmc_step(&ctl, &req.in, &out);
        board_output_set(out.u);
        if (link_take_error_flag()) fw |= FW_STATUS_LINK_ERR;
        last_seq = req.seq;
        const link_reply_t rep = {req.seq, out.u, (uint16_t)((st & 0x0FFFu) | fw), t};
        link_send_reply(&rep);
    } else if (!tripped && ++missed >= PZ_WATCHDOG_PERIODS) {
        tripped = 1;
        board_output_set(0.0f);
        const link_reply_t rep = {last_seq, 0.0f, FW_STATUS_WATCHDOG, t};
        link_send_reply(&rep);
    }
}

int main(void)
{
    board_init(); /* output at 0 V */
    link_init();
    if (pz_icsmc_init(&ctl, &pz_default_params) != PZ_OK) {
        /* Invalid generated parameters: never start the loop; the output stays at 0 V. */
        for (;;) {
        }
    }
    if (board_systick_start(PZ_RATE_HZ) != 0) {
        for (;;) {
        }
    }
    for (;;) link_poll();
}
