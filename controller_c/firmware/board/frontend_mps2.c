/* Analog front end of QEMU's mps2-an386: the emulator, over UART1 (docs/firmware.md
 * "Front end in QEMU"). The piezoctl_emulator front-end bridge is the sampling hardware:
 * each FrontendSample frame it sends is one tick of the sample clock, carrying the three
 * ADC codes (flags bit0 = the conversion completed, bit 1+i = channel i invalid); its
 * arrival is the sample completion.
 * Every tick is answered with one FrontendCommand (the DAC code) with the same seq, which
 * the bridge applies through its amplifier model before it advances the plant. Nothing here
 * depends on the wall clock: the same bridge stream gives the same run, bit for bit.
 *
 * CMSDK UART1 at 0x40005000, RX interrupt = IRQ 2 (QEMU hw/arm/mps2.c); frames are protocol
 * v1 (COBS + CRC-16). */
#include <stdint.h>

#include "board.h"
#include "cm4_regs.h"
#include "frontend.h"
#include "pz/pz_frame.h"
#include "pz/pz_protocol.h"

#define UART1_BASE 0x40005000u
#define U1_DATA PZ_REG32(UART1_BASE + 0x00u)
#define U1_STATE PZ_REG32(UART1_BASE + 0x04u) /* bit0 TX full, bit1 RX full */
#define U1_CTRL PZ_REG32(UART1_BASE + 0x08u)  /* bit0 TX en, bit1 RX en, bit3 RX int */
#define U1_INTCLR PZ_REG32(UART1_BASE + 0x0Cu)
#define U1_BAUDDIV PZ_REG32(UART1_BASE + 0x10u)
#define NVIC_ISER0 PZ_REG32(0xE000E100u)
#define UART1_RX_IRQ 2u

volatile float board_fe_volts;
static pz_frame_decoder_t fe_dec;
static pz_frame_t fe_frame;
static uint16_t fe_seq;
static uint32_t fe_inited;

static void fe_send(uint8_t msg_id, uint16_t seq, const uint8_t *pl, size_t len)
{
    uint8_t buf[PZ_FRAME_WIRE_MAX];
    const size_t n = pz_frame_encode(msg_id, seq, pl, len, buf, sizeof buf);
    for (size_t i = 0; i < n; ++i) {
        while (U1_STATE & 0x1u) {
        }
        U1_DATA = buf[i];
    }
}

static void fe_control(uint8_t command, uint32_t rate_hz)
{
    const pz_msg_frontend_control_t m = {command, rate_hz};
    uint8_t pl[PZ_MSG_FRONTEND_CONTROL_LEN];
    (void)pz_msg_frontend_control_encode(&m, pl, sizeof pl);
    fe_send(PZ_MSG_FRONTEND_CONTROL, 0u, pl, sizeof pl);
}

int board_fe_start(uint32_t rate_hz)
{
    if (!fe_inited) {
        pz_frame_decoder_init(&fe_dec);
        U1_CTRL = 0;
        U1_BAUDDIV = 16u;
        U1_CTRL = 0x3u | 0x8u;
        NVIC_ISER0 = 1u << UART1_RX_IRQ;
        fe_inited = 1u;
    }
    fe_control(1u, rate_hz);
    return 0;
}

void board_fe_stop(void) { fe_control(0u, 0u); }

void board_fe_write(float volts, uint32_t status)
{
    const uint32_t code = fe_volts_to_dac(volts);
    board_fe_volts = (float)((int32_t)code - FE_DAC_MID) * FE_DAC_LSB;
    const pz_msg_frontend_command_t m = {(uint16_t)code, (uint16_t)status};
    uint8_t pl[PZ_MSG_FRONTEND_COMMAND_LEN];
    (void)pz_msg_frontend_command_encode(&m, pl, sizeof pl);
    fe_send(PZ_MSG_FRONTEND_COMMAND, fe_seq, pl, sizeof pl);
}

/* UART1 RX: bytes of the bridge's stream; a complete FrontendSample is a sample tick. */
void Irq2_Handler(void)
{
    U1_INTCLR = 0x2u;
    while (U1_STATE & 0x2u) {
        const uint8_t c = (uint8_t)(U1_DATA & 0xFFu);
        if (pz_frame_decoder_feed(&fe_dec, c, &fe_frame) != PZ_FRAME_READY) continue;
        if (fe_frame.msg_id != PZ_MSG_FRONTEND_SAMPLE) continue;
        pz_msg_frontend_sample_t m;
        if (pz_msg_frontend_sample_decode(&m, fe_frame.payload, fe_frame.len) != PZ_ERR_OK)
            continue;
        fe_seq = fe_frame.seq;
        if (m.flags & 1u) {
            /* flags bit 1 + i: channel i's conversion is invalid (NaN) */
            const uint32_t bad = (uint32_t)m.flags;
            const fe_sample_t s = {fe_code_to_si(bad & 2u ? 0xFFFFFFFFu : m.tip, FE_TIP_LSB),
                                   fe_code_to_si(bad & 4u ? 0xFFFFFFFFu : m.charge, FE_CHARGE_LSB),
                                   fe_code_to_si(bad & 8u ? 0xFFFFFFFFu : m.current,
                                                 FE_CURRENT_LSB)};
            servo_fe_complete(&s);
        } else {
            servo_fe_tick_missed();
        }
    }
}
