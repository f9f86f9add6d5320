/* Analog front end of the STM32F407 board kit (docs/board.md): an AD7606-class 16-bit
 * simultaneous-sampling ADC and an AD5781-class 18-bit DAC on SPI + DMA, behind the
 * front-end API of frontend.h (build: make BOARD=stm32f407 FRONTEND=spi). Register
 * addresses and bits from RM0090 rev 19; device framing from the AD7606 (Rev. C) and AD5781
 * (Rev. D) data sheets. Builds here and is tested on the host against a transaction-level
 * model (tests/firmware/test_board_spi.py); not yet run on hardware.
 *
 *   sample clock  TIM2 (84 MHz), one period = 1/rate. CH1 PWM on PA0 = CONVST A+B of the
 *                 ADC: high for FE_CONVST_HIGH_NS from the update, its rising edge at the
 *                 update starts the simultaneous conversion of V1..V3. CH2 PWM on PA1 =
 *                 LDAC of the DAC: high for FE_LDAC_HIGH_NS from the update, its falling
 *                 edge loads the DAC register written during the last period into the
 *                 output (the output changes FE_LDAC_HIGH_NS after the sample instant,
 *                 after the ADC's track-and-hold has held).
 *   conversion    AD7606 BUSY on PB0 -> EXTI0 falling edge (IRQ 6, priority 0): CS (PA15)
 *                 low and a 3-frame SPI1 read (16-bit frames, mode 3, SCLK = 84 MHz / 8 =
 *                 10.5 MHz, <= the data sheet's serial clock at VDRIVE 3.3 V) by DMA2:
 *                 stream 0 channel 3 (SPI1_RX) into fe_spi_adc_buf, stream 3 channel 3
 *                 (SPI1_TX) clocking out a constant 0 word. DOUTA carries V1, V2, V3 in
 *                 that order, two's complement.
 *   completion    DMA2 stream 0 transfer complete (IRQ 56, priority 0): CS high, codes ->
 *                 SI (frontend.h scaling), servo_fe_complete().
 *   output        board_fe_write(): one 24-bit AD5781 write (R/W 0, address 001, code in
 *                 bits 19..2, offset binary) on SPI2 (8-bit frames, mode 1, SCLK = 42 MHz /
 *                 2 = 21 MHz <= 35 MHz), SYNC = PB12, by DMA1 stream 4 channel 0 (SPI2_TX);
 *                 its transfer complete (IRQ 15, priority 1) raises SYNC once SPI2 is idle.
 *                 A write while the previous one is still on the wire is dropped and
 *                 counted (fe_spi_dac_busy).
 *   watchdog      TIM2 update IRQ (28, priority 1): a period whose conversion did not
 *                 complete -> servo_fe_tick_missed().
 * Pins: SPI1 SCK PB3, MISO PB4 (AF5); SPI2 SCK PB13, MOSI PB15 (AF5); PA0/PA1 TIM2 CH1/CH2
 * (AF1); PB0 input (BUSY); PA15, PB12 outputs (CS, SYNC). */
#include <stdint.h>

#include "board.h"
#include "cm4_regs.h"
#include "frontend.h"

#if FE_ADC_BITS != 16u
#error "the SPI front end is a 16-bit ADC (AD7606-class): FE_BITS=16 (make FRONTEND=spi)"
#endif
#if FE_DAC_BITS > 18u
#error "the SPI front end's DAC has at most 18 bits (AD5781-class)"
#endif

#define RCC_BASE 0x40023800u
#define RCC_AHB1ENR PZ_REG32(RCC_BASE + 0x30u)
#define RCC_APB1ENR PZ_REG32(RCC_BASE + 0x40u)
#define RCC_APB2ENR PZ_REG32(RCC_BASE + 0x44u)
#define GPIOA_BASE 0x40020000u
#define GPIOB_BASE 0x40020400u
#define GPIO_MODER(b) PZ_REG32((b) + 0x00u)
#define GPIO_OSPEEDR(b) PZ_REG32((b) + 0x08u)
#define GPIO_BSRR(b) PZ_REG32((b) + 0x18u)
#define GPIO_AFRL(b) PZ_REG32((b) + 0x20u)
#define GPIO_AFRH(b) PZ_REG32((b) + 0x24u)
#define CS_HIGH() (GPIO_BSRR(GPIOA_BASE) = 1u << 15)
#define CS_LOW() (GPIO_BSRR(GPIOA_BASE) = 1u << (15 + 16))
#define SYNC_HIGH() (GPIO_BSRR(GPIOB_BASE) = 1u << 12)
#define SYNC_LOW() (GPIO_BSRR(GPIOB_BASE) = 1u << (12 + 16))

#define TIM2_BASE 0x40000000u
#define TIM2_CR1 PZ_REG32(TIM2_BASE + 0x00u)
#define TIM2_DIER PZ_REG32(TIM2_BASE + 0x0Cu)
#define TIM2_SR PZ_REG32(TIM2_BASE + 0x10u)
#define TIM2_EGR PZ_REG32(TIM2_BASE + 0x14u)
#define TIM2_CCMR1 PZ_REG32(TIM2_BASE + 0x18u)
#define TIM2_CCER PZ_REG32(TIM2_BASE + 0x20u)
#define TIM2_PSC PZ_REG32(TIM2_BASE + 0x28u)
#define TIM2_ARR PZ_REG32(TIM2_BASE + 0x2Cu)
#define TIM2_CCR1 PZ_REG32(TIM2_BASE + 0x34u)
#define TIM2_CCR2 PZ_REG32(TIM2_BASE + 0x38u)
#define TIM2_CLK_HZ 84000000u

#define SPI1_BASE 0x40013000u
#define SPI2_BASE 0x40003800u
#define SPI_CR1(b) PZ_REG32((b) + 0x00u)
#define SPI_CR2(b) PZ_REG32((b) + 0x04u)
#define SPI_SR(b) PZ_REG32((b) + 0x08u)
#define SPI_DR(b) PZ_REG32((b) + 0x0Cu)
#define SPI_SR_TXE (1u << 1)
#define SPI_SR_BSY (1u << 7)

#define DMA1_BASE 0x40026000u
#define DMA2_BASE 0x40026400u
#define DMA_LISR(d) PZ_REG32((d) + 0x00u)
#define DMA_HISR(d) PZ_REG32((d) + 0x04u)
#define DMA_LIFCR(d) PZ_REG32((d) + 0x08u)
#define DMA_HIFCR(d) PZ_REG32((d) + 0x0Cu)
#define DMA_SCR(d, s) PZ_REG32((d) + 0x10u + 0x18u * (s))
#define DMA_SNDTR(d, s) PZ_REG32((d) + 0x14u + 0x18u * (s))
#define DMA_SPAR(d, s) PZ_REG32((d) + 0x18u + 0x18u * (s))
#define DMA_SM0AR(d, s) PZ_REG32((d) + 0x1Cu + 0x18u * (s))
#define DMA_CHSEL(c) ((uint32_t)(c) << 25)
#define DMA_MINC (1u << 10)
#define DMA_SIZE16 ((1u << 11) | (1u << 13)) /* PSIZE = MSIZE = half-word */
#define DMA_M2P (1u << 6)
#define DMA_TCIE (1u << 4)
#define DMA_PL_HIGH (2u << 16)

#define EXTI_IMR PZ_REG32(0x40013C00u)
#define EXTI_FTSR PZ_REG32(0x40013C0Cu)
#define EXTI_PR PZ_REG32(0x40013C14u)
#define SYSCFG_EXTICR1 PZ_REG32(0x40013808u)

#define NVIC_ISER(n) PZ_REG32(0xE000E100u + 4u * ((n) >> 5))
#define NVIC_IPR_WORD(n) PZ_REG32(0xE000E400u + ((n) & ~3u))
#define IRQ_EXTI0 6u
#define IRQ_DMA1_S4 15u
#define IRQ_TIM2 28u
#define IRQ_DMA2_S0 56u

/* SPI1 (AD7606): mode 3 (CPOL 1, CPHA 1), master, BR = /8, 16-bit, software NSS */
#define FE_SPI1_CR1 ((1u << 0) | (1u << 1) | (1u << 2) | (2u << 3) | (1u << 8) | (1u << 9) | (1u << 11))
/* SPI2 (AD5781): mode 1 (CPOL 0, CPHA 1), master, BR = /2, 8-bit, software NSS */
#define FE_SPI2_CR1 ((1u << 0) | (1u << 2) | (0u << 3) | (1u << 8) | (1u << 9))
#define FE_CONVST_HIGH_NS 500u /* AD7606 t2 (CONVST high) >= 25 ns */
#define FE_LDAC_HIGH_NS 1000u  /* AD5781 LDAC pulse >= 20 ns; output update at its fall */
#define FE_MIN_PERIOD_TICKS 924u /* 11 us at 84 MHz: the period budget (docs/board.md) */
#define AD5781_DAC_REG (1u << 20)
#define AD5781_CTRL_REG (2u << 20)
/* control: RBUF 1 (external output buffer), OPGND 0, DACTRI 0 (output on), BIN/2sC 1
 * (offset binary), SDODIS 1 */
#define AD5781_CTRL_VALUE ((1u << 1) | (1u << 4) | (1u << 5))

volatile float board_fe_volts;
volatile uint16_t fe_spi_adc_buf[3];      /* DMA target: V1, V2, V3 (two's complement) */
static const uint16_t fe_spi_zero = 0u;   /* clocked out while reading */
volatile uint8_t fe_spi_dac_frame[3];     /* DMA source: the 24-bit DAC write, MSB first */
volatile uint32_t fe_spi_dac_busy;        /* writes dropped: the previous one on the wire */
static volatile uint32_t conv_done = 1u;

/* The 24-bit AD5781 frame of a DAC register write of code (FE_DAC_BITS, offset binary),
 * left-aligned in the 18-bit field (a narrower build's LSBs are 0). */
static inline uint32_t fe_spi_dac_word(uint32_t code)
{
    return AD5781_DAC_REG | ((code << (18u - FE_DAC_BITS)) << 2);
}

static void spi2_write24_blocking(uint32_t w) /* start-up only (DMA not yet armed) */
{
    SYNC_LOW();
    for (int i = 2; i >= 0; --i) {
        while (!(SPI_SR(SPI2_BASE) & SPI_SR_TXE)) {
        }
        SPI_DR(SPI2_BASE) = (w >> (8 * i)) & 0xFFu;
    }
    while (SPI_SR(SPI2_BASE) & SPI_SR_BSY) {
    }
    SYNC_HIGH();
}

static void nvic_enable(uint32_t irq, uint32_t prio)
{
    const uint32_t sh = 8u * (irq & 3u);
    NVIC_IPR_WORD(irq) = (NVIC_IPR_WORD(irq) & ~(0xFFu << sh)) | (prio << sh);
    NVIC_ISER(irq) = 1u << (irq & 31u);
}

int board_fe_start(uint32_t rate_hz)
{
    /* the period must hold t_CONV (4.15 us max) + the 48-bit read (4.57 us) + the DAC write
     * (1.14 us) + 1 us of interrupt latency: >= 11 us (924 timer ticks), <= ~90 kHz */
    if (rate_hz == 0u || TIM2_CLK_HZ / rate_hz < FE_MIN_PERIOD_TICKS) return -1;
    RCC_AHB1ENR |= (1u << 0) | (1u << 1) | (1u << 21) | (1u << 22); /* GPIOA/B, DMA1/2 */
    RCC_APB1ENR |= (1u << 0) | (1u << 14);                         /* TIM2, SPI2 */
    RCC_APB2ENR |= (1u << 12) | (1u << 14);                        /* SPI1, SYSCFG */
    /* PA0/PA1 AF1 (TIM2), PA15 out; PB3/PB4/PB13/PB15 AF5 (SPI), PB12 out, PB0 in */
    GPIO_MODER(GPIOA_BASE) = (GPIO_MODER(GPIOA_BASE) & ~0xC000000Fu) | 0x0Au | (1u << 30);
    GPIO_AFRL(GPIOA_BASE) = (GPIO_AFRL(GPIOA_BASE) & ~0xFFu) | 0x11u;
    GPIO_MODER(GPIOB_BASE) = (GPIO_MODER(GPIOB_BASE) & ~0xCF0003C3u) | (2u << 6) | (2u << 8) |
                             (1u << 24) | (2u << 26) | (2u << 30);
    GPIO_AFRL(GPIOB_BASE) = (GPIO_AFRL(GPIOB_BASE) & ~0xFF000u) | 0x55000u;
    GPIO_AFRH(GPIOB_BASE) = (GPIO_AFRH(GPIOB_BASE) & ~0xF0F00000u) | 0x50500000u;
    GPIO_OSPEEDR(GPIOA_BASE) |= 0xC000000Fu;
    GPIO_OSPEEDR(GPIOB_BASE) |= 0xCF0003C0u;
    CS_HIGH();
    SYNC_HIGH();
    /* SPI2 + the DAC: output on, offset binary, then mid-scale (0 V) */
    SPI_CR1(SPI2_BASE) = FE_SPI2_CR1;
    SPI_CR1(SPI2_BASE) = FE_SPI2_CR1 | (1u << 6);
    spi2_write24_blocking(AD5781_CTRL_REG | AD5781_CTRL_VALUE);
    spi2_write24_blocking(fe_spi_dac_word((uint32_t)FE_DAC_MID));
    board_fe_volts = 0.0f;
    SPI_CR2(SPI2_BASE) = 1u << 1; /* TXDMAEN */
    /* DMA1 stream 4 ch 0: fe_spi_dac_frame -> SPI2 DR, 8-bit, TC IRQ (armed per write) */
    DMA_SCR(DMA1_BASE, 4u) = 0u;
    DMA_SPAR(DMA1_BASE, 4u) = SPI2_BASE + 0x0Cu;
    DMA_SM0AR(DMA1_BASE, 4u) = (uint32_t)(uintptr_t)fe_spi_dac_frame;
    /* SPI1 + DMA2: stream 0 ch 3 RX into fe_spi_adc_buf, stream 3 ch 3 TX of a 0 word */
    SPI_CR1(SPI1_BASE) = FE_SPI1_CR1;
    SPI_CR2(SPI1_BASE) = (1u << 0) | (1u << 1); /* RXDMAEN, TXDMAEN */
    SPI_CR1(SPI1_BASE) = FE_SPI1_CR1 | (1u << 6);
    DMA_SCR(DMA2_BASE, 0u) = 0u;
    DMA_SCR(DMA2_BASE, 3u) = 0u;
    DMA_SPAR(DMA2_BASE, 0u) = SPI1_BASE + 0x0Cu;
    DMA_SM0AR(DMA2_BASE, 0u) = (uint32_t)(uintptr_t)fe_spi_adc_buf;
    DMA_SPAR(DMA2_BASE, 3u) = SPI1_BASE + 0x0Cu;
    DMA_SM0AR(DMA2_BASE, 3u) = (uint32_t)(uintptr_t)&fe_spi_zero;
    /* BUSY: PB0 -> EXTI0 falling edge */
    SYSCFG_EXTICR1 = (SYSCFG_EXTICR1 & ~0xFu) | 0x1u;
    EXTI_FTSR |= 1u;
    EXTI_IMR |= 1u;
    /* TIM2: period 1/rate; CH1 = CONVST, CH2 = LDAC: PWM mode 1 (high while CNT < CCR) */
    TIM2_CR1 = 0u;
    TIM2_PSC = 0u;
    TIM2_ARR = TIM2_CLK_HZ / rate_hz - 1u;
    TIM2_CCR1 = (TIM2_CLK_HZ / 1000000u) * FE_CONVST_HIGH_NS / 1000u;
    TIM2_CCR2 = (TIM2_CLK_HZ / 1000000u) * FE_LDAC_HIGH_NS / 1000u;
    TIM2_CCMR1 = (6u << 4) | (1u << 3) | (6u << 12) | (1u << 11); /* OC1M/OC2M PWM1, preload */
    TIM2_CCER = (1u << 0) | (1u << 4);                            /* CC1E, CC2E */
    TIM2_EGR = 1u;
    TIM2_SR = 0u;
    TIM2_DIER = 1u; /* update IRQ: the front-end watchdog */
    nvic_enable(IRQ_EXTI0, 0x00u);
    nvic_enable(IRQ_DMA2_S0, 0x00u);
    nvic_enable(IRQ_DMA1_S4, 0x10u);
    nvic_enable(IRQ_TIM2, 0x10u);
    conv_done = 1u;
    TIM2_CR1 = 1u;
    return 0;
}

void board_fe_stop(void)
{
    TIM2_CR1 = 0u;
    TIM2_DIER = 0u;
    EXTI_IMR &= ~1u;
}

void board_fe_write(float volts, uint32_t status)
{
    (void)status;
    if (DMA_SCR(DMA1_BASE, 4u) & 1u) { /* the previous write is still on the wire */
        fe_spi_dac_busy = fe_spi_dac_busy + 1u;
        return;
    }
    const uint32_t code = fe_volts_to_dac(volts);
    const uint32_t w = fe_spi_dac_word(code);
    fe_spi_dac_frame[0] = (uint8_t)(w >> 16);
    fe_spi_dac_frame[1] = (uint8_t)(w >> 8);
    fe_spi_dac_frame[2] = (uint8_t)w;
    board_fe_volts = (float)((int32_t)code - FE_DAC_MID) * FE_DAC_LSB; /* at the next LDAC */
    SYNC_LOW();
    DMA_HIFCR(DMA1_BASE) = 0x3Du; /* stream 4 flags */
    DMA_SNDTR(DMA1_BASE, 4u) = 3u;
    DMA_SCR(DMA1_BASE, 4u) = DMA_CHSEL(0) | DMA_PL_HIGH | DMA_MINC | DMA_M2P | DMA_TCIE | 1u;
}

/* BUSY fell: the conversion of V1..V3 is done; read it. */
void Irq6_Handler(void)
{
    EXTI_PR = 1u;
    DMA_LIFCR(DMA2_BASE) = 0x3Du | (0x3Du << 22); /* streams 0 and 3 flags */
    DMA_SNDTR(DMA2_BASE, 0u) = 3u;
    DMA_SNDTR(DMA2_BASE, 3u) = 3u;
    CS_LOW();
    DMA_SCR(DMA2_BASE, 0u) = DMA_CHSEL(3) | DMA_PL_HIGH | DMA_SIZE16 | DMA_MINC | DMA_TCIE | 1u;
    DMA_SCR(DMA2_BASE, 3u) = DMA_CHSEL(3) | DMA_PL_HIGH | DMA_SIZE16 | DMA_M2P | 1u;
}

/* A two's complement AD7606 code as the offset-binary code of frontend.h's scaling. */
static inline uint32_t fe_spi_code(uint16_t raw) { return (uint32_t)(raw ^ 0x8000u); }

/* The three words are in: the sample is complete. */
void Irq56_Handler(void)
{
    DMA_LIFCR(DMA2_BASE) = 0x3Du;
    CS_HIGH();
    conv_done = 1u;
    const fe_sample_t s = {fe_code_to_si(fe_spi_code(fe_spi_adc_buf[0]), FE_TIP_LSB),
                           fe_code_to_si(fe_spi_code(fe_spi_adc_buf[1]), FE_CHARGE_LSB),
                           fe_code_to_si(fe_spi_code(fe_spi_adc_buf[2]), FE_CURRENT_LSB)};
    servo_fe_complete(&s);
}

/* The DAC frame left the DMA: SYNC high once the last byte has left the shift register. */
void Irq15_Handler(void)
{
    DMA_HIFCR(DMA1_BASE) = 0x3Du;
    while (SPI_SR(SPI2_BASE) & SPI_SR_BSY) {
    }
    SYNC_HIGH();
}

/* TIM2 update = the conversion start of a new period: did the last one complete? */
void Irq28_Handler(void)
{
    TIM2_SR = 0u;
    if (!conv_done) servo_fe_tick_missed();
    conv_done = 0u;
}
