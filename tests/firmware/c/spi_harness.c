/* Host build of the STM32F407 SPI front end (controller_c/firmware/board/frontend_stm32f4_spi.c)
 * with its registers in memory (PZ_HOST_MOCK): this harness plays the peripherals at the
 * transaction level (a DMA transfer completes, BUSY falls, a timer update) and prints what
 * the driver did, for tests/firmware/test_board_spi.py, which checks it against a model of
 * the AD7606 and AD5781 written from their data sheets.
 *
 * Script lines:  start RATE | sample C1 C2 C3 (two's complement codes) | write VOLTS
 *                | write_pending VOLTS | complete_write | tick | reg ADDR
 * Output:        W name value   every write to a watched register (SPI DRs, GPIO BSRRs),
 *                               in order
 *                REG addr value | SAMPLE tip charge current | MISSED | DROPPED n */
#include <stdint.h>
#include <stdio.h>
#include <string.h>

#include "board/cm4_regs.h"
#include "board/frontend.h"

extern volatile uint16_t fe_spi_adc_buf[3];
extern volatile uint8_t fe_spi_dac_frame[3];
extern volatile uint32_t fe_spi_dac_busy;
void Irq6_Handler(void);
void Irq15_Handler(void);
void Irq28_Handler(void);
void Irq56_Handler(void);

#define SENTINEL 0xDEADBEEFu
static struct {
    uint32_t addr;
    uint32_t value;
} regs[512];
static unsigned nregs;
static const struct {
    uint32_t addr;
    const char *name;
} watched[] = {{0x4001300Cu, "SPI1_DR"}, {0x4000380Cu, "SPI2_DR"},
               {0x40020018u, "GPIOA_BSRR"}, {0x40020418u, "GPIOB_BSRR"}};
#define NWATCH (sizeof watched / sizeof watched[0])

static volatile uint32_t *slot(uint32_t addr)
{
    for (unsigned i = 0; i < nregs; ++i)
        if (regs[i].addr == addr) return &regs[i].value;
    regs[nregs].addr = addr;
    regs[nregs].value = 0u;
    for (unsigned w = 0; w < NWATCH; ++w)
        if (watched[w].addr == addr) regs[nregs].value = SENTINEL;
    if (addr == 0x40013008u || addr == 0x40003808u) regs[nregs].value = 0x2u; /* SPI SR: TXE */
    return &regs[nregs++].value;
}

static void flush_watched(void)
{
    for (unsigned w = 0; w < NWATCH; ++w) {
        volatile uint32_t *p = slot(watched[w].addr);
        if (*p != SENTINEL) {
            printf("W %s 0x%X\n", watched[w].name, (unsigned)*p);
            *p = SENTINEL;
        }
    }
}

volatile uint32_t *pz_mock_reg(uint32_t addr)
{
    flush_watched(); /* a write to a watched register is logged at the next access */
    return slot(addr);
}

void servo_fe_complete(const fe_sample_t *s)
{
    flush_watched();
    printf("SAMPLE %.17g %.17g %.17g\n", (double)s->tip, (double)s->charge, (double)s->current);
}
void servo_fe_tick_missed(void) { printf("MISSED\n"); }

static uint32_t reg(uint32_t addr) { return *slot(addr); }

int main(void)
{
    char line[128];
    while (fgets(line, sizeof line, stdin)) {
        char op[24] = {0};
        double a = 0.0, b = 0.0, c = 0.0;
        if (sscanf(line, "%23s %lf %lf %lf", op, &a, &b, &c) < 1) continue;
        if (!strcmp(op, "start")) {
            printf("START %d\n", board_fe_start((uint32_t)a));
        } else if (!strcmp(op, "tick")) {
            Irq28_Handler();
        } else if (!strcmp(op, "sample")) {
            Irq28_Handler();      /* the period starts: CONVST rises (TIM2 CH1) */
            *slot(0x40013C14u) = 1u; /* BUSY fell: EXTI0 pending */
            Irq6_Handler();
            flush_watched();
            /* the DMA streams as the driver armed them: RX (DMA2 S0) and TX (DMA2 S3) */
            printf("RX %X %u %X %s\n", (unsigned)reg(0x40026410u), (unsigned)reg(0x40026414u),
                   (unsigned)reg(0x40026418u),
                   reg(0x4002641Cu) == (uint32_t)(uintptr_t)fe_spi_adc_buf ? "buf" : "other");
            printf("TX %X %u %X\n", (unsigned)reg(0x40026410u + 3u * 0x18u),
                   (unsigned)reg(0x40026414u + 3u * 0x18u), (unsigned)reg(0x40026418u + 3u * 0x18u));
            const int16_t codes[3] = {(int16_t)a, (int16_t)b, (int16_t)c};
            for (int i = 0; i < 3; ++i) fe_spi_adc_buf[i] = (uint16_t)codes[i];
            *slot(0x40026410u) &= ~1u;               /* transfer complete: EN cleared */
            *slot(0x40026410u + 3u * 0x18u) &= ~1u;
            *slot(0x40026400u) |= 1u << 5;          /* LISR TCIF0 */
            Irq56_Handler();
            flush_watched();
        } else if (!strcmp(op, "write") || !strcmp(op, "write_pending")) {
            board_fe_write((float)a, 0u);
            flush_watched();
            printf("DACDMA %X %u %X %s %02X %02X %02X %.17g\n", (unsigned)reg(0x40026070u),
                   (unsigned)reg(0x40026074u), (unsigned)reg(0x40026078u),
                   reg(0x4002607Cu) == (uint32_t)(uintptr_t)fe_spi_dac_frame ? "frame" : "other",
                   fe_spi_dac_frame[0], fe_spi_dac_frame[1], fe_spi_dac_frame[2],
                   (double)board_fe_volts);
            if (op[5] == '\0') { /* the DMA sends the 3 bytes, then its TC interrupt */
                *slot(0x40026070u) &= ~1u;
                Irq15_Handler();
                flush_watched();
            }
        } else if (!strcmp(op, "complete_write")) {
            *slot(0x40026070u) &= ~1u;
            Irq15_Handler();
            flush_watched();
        } else if (!strcmp(op, "dropped")) {
            printf("DROPPED %u\n", (unsigned)fe_spi_dac_busy);
        } else if (!strcmp(op, "reg")) {
            printf("REG %X %X\n", (unsigned)a, (unsigned)reg((uint32_t)a));
        }
        fflush(stdout);
    }
    return 0;
}
