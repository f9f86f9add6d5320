/* Analog front end of the STM32F407 (RM0090 rev 19; docs/firmware.md "Analog front end").
 *
 *   sample clock  TIM2 (84 MHz timer clock), update event = TRGO every 1/rate
 *   conversion    ADC1/ADC2/ADC3 in triple regular simultaneous mode, triggered by
 *                 TIM2_TRGO (rising edge), ADCCLK = PCLK2/4 = 21 MHz, 15-cycle sampling:
 *                 12 + 15 = 27 ADC cycles = 1.29 us for all three channels at once
 *                   ADC1 IN10 = PC0: tip displacement (sensor output conditioned to 0..3.3 V)
 *                   ADC2 IN11 = PC1: charge (charge amplifier output)
 *                   ADC3 IN12 = PC2: current (shunt monitor output)
 *   transfer      DMA2 stream 0 channel 0, ADC common data register (DMA mode 1: ADC1,
 *                 ADC2, ADC3 half-words), 3 items, circular; transfer complete = sample
 *                 completion -> DMA2_Stream0 IRQ (56, priority 0) -> servo_fe_complete()
 *   output        DAC1 channel 1 = PA4 (12 bit, right aligned) -> HV amplifier input
 *   watchdog      TIM2 update IRQ (28, priority 1): a tick whose previous conversion did
 *                 not complete -> servo_fe_tick_missed(); an ADC overrun -> NaN channels.
 * Scaling: frontend.h (mid-scale 2048 = 0). Builds here; not yet run on hardware. */
#include <stdint.h>

#include "board.h"
#include "cm4_regs.h"
#include "frontend.h"

#if FE_ADC_BITS != 12u
#error "the STM32F407 front end is its 12-bit ADC: build with FE_BITS=12"
#endif

#define RCC_BASE 0x40023800u
#define RCC_AHB1ENR PZ_REG32(RCC_BASE + 0x30u)
#define RCC_APB1ENR PZ_REG32(RCC_BASE + 0x40u)
#define RCC_APB2ENR PZ_REG32(RCC_BASE + 0x44u)
#define GPIOC_MODER PZ_REG32(0x40020800u)

#define TIM2_BASE 0x40000000u
#define TIM2_CR1 PZ_REG32(TIM2_BASE + 0x00u)
#define TIM2_CR2 PZ_REG32(TIM2_BASE + 0x04u)
#define TIM2_DIER PZ_REG32(TIM2_BASE + 0x0Cu)
#define TIM2_SR PZ_REG32(TIM2_BASE + 0x10u)
#define TIM2_EGR PZ_REG32(TIM2_BASE + 0x14u)
#define TIM2_PSC PZ_REG32(TIM2_BASE + 0x28u)
#define TIM2_ARR PZ_REG32(TIM2_BASE + 0x2Cu)
#define TIM2_CLK_HZ 84000000u

#define ADC1_BASE 0x40012000u
#define ADC_SR(b) PZ_REG32((b) + 0x00u)    /* bit5 OVR */
#define ADC_CR1(b) PZ_REG32((b) + 0x04u)
#define ADC_CR2(b) PZ_REG32((b) + 0x08u)   /* bit0 ADON, EXTSEL 27:24, EXTEN 29:28 */
#define ADC_SMPR1(b) PZ_REG32((b) + 0x0Cu)
#define ADC_SQR1(b) PZ_REG32((b) + 0x2Cu)
#define ADC_SQR3(b) PZ_REG32((b) + 0x34u)
#define ADC_CCR PZ_REG32(0x40012304u)
#define ADC_CDR_ADDR 0x40012308u

#define DMA2_BASE 0x40026400u
#define DMA2_LISR PZ_REG32(DMA2_BASE + 0x00u)
#define DMA2_LIFCR PZ_REG32(DMA2_BASE + 0x08u)
#define DMA2_S0CR PZ_REG32(DMA2_BASE + 0x10u)
#define DMA2_S0NDTR PZ_REG32(DMA2_BASE + 0x14u)
#define DMA2_S0PAR PZ_REG32(DMA2_BASE + 0x18u)
#define DMA2_S0M0AR PZ_REG32(DMA2_BASE + 0x1Cu)

#define DAC_CR PZ_REG32(0x40007400u)
#define DAC_DHR12R1 PZ_REG32(0x40007408u)

#define NVIC_ISER0 PZ_REG32(0xE000E100u)
#define NVIC_ISER1 PZ_REG32(0xE000E104u)
#define NVIC_IPR(n) (*(volatile uint8_t *)(uintptr_t)(0xE000E400u + (n)))
#define IRQ_TIM2 28u
#define IRQ_DMA2_S0 56u

volatile float board_fe_volts;
static volatile uint16_t adc_buf[3];
static volatile uint32_t conv_done = 1u;

int board_fe_start(uint32_t rate_hz)
{
    if (rate_hz == 0u || TIM2_CLK_HZ / rate_hz < 2u) return -1;
    RCC_AHB1ENR |= (1u << 2) | (1u << 22);             /* GPIOC, DMA2 */
    RCC_APB1ENR |= 1u << 0;                            /* TIM2 */
    RCC_APB2ENR |= (1u << 8) | (1u << 9) | (1u << 10); /* ADC1..3 */
    (void)RCC_APB2ENR;
    GPIOC_MODER |= 0x3Fu; /* PC0..PC2 analog */
    /* DMA2 stream 0, channel 0: ADC common data -> adc_buf, 16 bit, circular, TC IRQ */
    DMA2_S0CR = 0u;
    while (DMA2_S0CR & 1u) {
    }
    DMA2_LIFCR = 0x3Du;
    DMA2_S0PAR = ADC_CDR_ADDR;
    DMA2_S0M0AR = (uint32_t)(uintptr_t)adc_buf;
    DMA2_S0NDTR = 3u;
    DMA2_S0CR = (1u << 13) | (1u << 11) | (1u << 10) | (1u << 8) | (1u << 4) | 1u;
    /* ADCs: one conversion each, channels 10/11/12, 15 cycles */
    static const uint32_t base[3] = {ADC1_BASE, ADC1_BASE + 0x100u, ADC1_BASE + 0x200u};
    for (uint32_t i = 0; i < 3u; ++i) {
        const uint32_t b = base[i];
        ADC_CR1(b) = 0u;
        ADC_SMPR1(b) = (1u << 0) | (1u << 3) | (1u << 6); /* SMP10..12 = 15 cycles */
        ADC_SQR1(b) = 0u;                                 /* L = 1 conversion */
        ADC_SQR3(b) = 10u + i;
        ADC_CR2(b) = 1u; /* ADON */
    }
    /* triple regular simultaneous, DMA mode 1 with DDS, ADCCLK = PCLK2 / 4 */
    ADC_CCR = 0x16u | (1u << 14) | (1u << 13) | (1u << 16);
    ADC_CR2(ADC1_BASE) = 1u | (1u << 28) | (0x6u << 24); /* EXTEN rising, EXTSEL TIM2_TRGO */
    /* TIM2: update every 1/rate, TRGO = update, update IRQ for the watchdog */
    TIM2_CR1 = 0u;
    TIM2_PSC = 0u;
    TIM2_ARR = TIM2_CLK_HZ / rate_hz - 1u;
    TIM2_CR2 = 0x2u << 4;
    TIM2_EGR = 1u;
    TIM2_SR = 0u;
    TIM2_DIER = 1u;
    NVIC_IPR(IRQ_DMA2_S0) = 0x00u;
    NVIC_IPR(IRQ_TIM2) = 0x10u;
    NVIC_ISER1 = 1u << (IRQ_DMA2_S0 - 32u);
    NVIC_ISER0 = 1u << IRQ_TIM2;
    conv_done = 1u;
    TIM2_CR1 = 1u;
    return 0;
}

void board_fe_stop(void)
{
    TIM2_CR1 = 0u;
    TIM2_DIER = 0u;
}

void board_fe_write(float volts, uint32_t status)
{
    (void)status;
    const uint32_t code = fe_volts_to_dac(volts);
    board_fe_volts = (float)((int32_t)code - FE_DAC_MID) * FE_DAC_LSB;
    DAC_DHR12R1 = code;
}

/* DMA2 stream 0 transfer complete: the three simultaneous conversions are in adc_buf. */
void Irq56_Handler(void)
{
    DMA2_LIFCR = 0x3Du;
    uint32_t ovr = 0u;
    for (uint32_t i = 0; i < 3u; ++i) {
        const uint32_t b = ADC1_BASE + 0x100u * i;
        if (ADC_SR(b) & (1u << 5)) {
            ADC_SR(b) = 0u;
            ovr = 1u;
        }
    }
    conv_done = 1u;
    const uint32_t bad = ovr ? 0xFFFF0000u : 0u; /* overrun: the data are not this sample's */
    const fe_sample_t s = {fe_code_to_si(adc_buf[0] | bad, FE_TIP_LSB),
                           fe_code_to_si(adc_buf[1] | bad, FE_CHARGE_LSB),
                           fe_code_to_si(adc_buf[2] | bad, FE_CURRENT_LSB)};
    servo_fe_complete(&s);
}

/* TIM2 update = the conversion trigger of a new period: was the last one completed? */
void Irq28_Handler(void)
{
    TIM2_SR = 0u;
    if (!conv_done) servo_fe_tick_missed();
    conv_done = 0u;
}
