/* Board layer for an STM32F407 (e.g. STM32F4DISCOVERY), see board.h.
 *   - 8 MHz HSE -> PLL (M=8, N=336, P=2, Q=7) -> SYSCLK 168 MHz; AHB 168, APB1 42, APB2 84;
 *     flash 5 wait states with prefetch + I/D caches (RM0090 3.5.1, 2.7-3.6 V).
 *   - USART2 on PA2 (TX) / PA3 (RX), AF7, 8N1, polled (no interrupts, no DMA).
 *   - DWT->CYCCNT as the cycle counter; DAC1 channel 1 on PA4 as the amplifier input.
 * Register addresses and bits from RM0090 (rev 19). Builds here; runs only on hardware. */
#include "board.h"

#include "cm4_regs.h"

#define CORE_HZ 168000000u
#define APB1_HZ 42000000u

/* USART2 baud. At 10 kHz a 23-byte request + 13-byte reply need 230 kB/s each way, i.e.
 * >= 2.3 Mbaud: 2.625 Mbaud is BRR = 16 (the fastest with 16x oversampling at 42 MHz). */
#ifndef PZ_UART_BAUD
#define PZ_UART_BAUD 2625000u
#endif

#define RCC_BASE 0x40023800u
#define RCC_CR PZ_REG32(RCC_BASE + 0x00u)
#define RCC_PLLCFGR PZ_REG32(RCC_BASE + 0x04u)
#define RCC_CFGR PZ_REG32(RCC_BASE + 0x08u)
#define RCC_AHB1ENR PZ_REG32(RCC_BASE + 0x30u)
#define RCC_APB1ENR PZ_REG32(RCC_BASE + 0x40u)
#define FLASH_ACR PZ_REG32(0x40023C00u)
#define PWR_CR PZ_REG32(0x40007000u)

#define GPIOA_BASE 0x40020000u
#define GPIOA_MODER PZ_REG32(GPIOA_BASE + 0x00u)
#define GPIOA_OSPEEDR PZ_REG32(GPIOA_BASE + 0x08u)
#define GPIOA_PUPDR PZ_REG32(GPIOA_BASE + 0x0Cu)
#define GPIOA_AFRL PZ_REG32(GPIOA_BASE + 0x20u)

#define USART2_BASE 0x40004400u
#define USART_SR PZ_REG32(USART2_BASE + 0x00u)   /* bit5 RXNE, bit7 TXE, bit3 ORE */
#define USART_DR PZ_REG32(USART2_BASE + 0x04u)
#define USART_BRR PZ_REG32(USART2_BASE + 0x08u)
#define USART_CR1 PZ_REG32(USART2_BASE + 0x0Cu)  /* bit13 UE, bit3 TE, bit2 RE */

#define DAC_BASE 0x40007400u
#define DAC_CR PZ_REG32(DAC_BASE + 0x00u)        /* bit0 EN1 */
#define DAC_DHR12R1 PZ_REG32(DAC_BASE + 0x08u)

const char board_name[] = "stm32f407";
volatile float board_output_volts;

static void clock_init(void)
{
    RCC_CR |= 1u << 16; /* HSEON */
    while (!(RCC_CR & (1u << 17))) {
    }
    RCC_APB1ENR |= 1u << 28; /* PWREN */
    PWR_CR |= 1u << 14;      /* VOS: scale 1 for 168 MHz */
    /* AHB /1, APB1 /4, APB2 /2 */
    RCC_CFGR = (RCC_CFGR & ~((0xFu << 4) | (0x7u << 10) | (0x7u << 13))) | (0x5u << 10) |
               (0x4u << 13);
    /* PLLM=8, PLLN=336, PLLP=2 (00), PLLSRC=HSE, PLLQ=7 */
    RCC_PLLCFGR = 8u | (336u << 6) | (0u << 16) | (1u << 22) | (7u << 24);
    RCC_CR |= 1u << 24; /* PLLON */
    while (!(RCC_CR & (1u << 25))) {
    }
    FLASH_ACR = 5u | (1u << 8) | (1u << 9) | (1u << 10); /* 5 WS, PRFTEN, ICEN, DCEN */
    RCC_CFGR = (RCC_CFGR & ~0x3u) | 0x2u;                  /* SW = PLL */
    while ((RCC_CFGR & (0x3u << 2)) != (0x2u << 2)) {
    }
}

void board_init(void)
{
    clock_init();
    RCC_AHB1ENR |= 1u << 0;                /* GPIOA */
    RCC_APB1ENR |= (1u << 17) | (1u << 29); /* USART2, DAC */
    (void)RCC_APB1ENR;
    /* PA2, PA3: alternate function 7; PA4: analog */
    GPIOA_MODER = (GPIOA_MODER & ~(0x3Fu << 4)) | (0x2u << 4) | (0x2u << 6) | (0x3u << 8);
    GPIOA_OSPEEDR |= (0x3u << 4) | (0x3u << 6);
    GPIOA_PUPDR = (GPIOA_PUPDR & ~(0x3u << 6)) | (0x1u << 6); /* RX pull-up */
    GPIOA_AFRL = (GPIOA_AFRL & ~(0xFFu << 8)) | (0x7u << 8) | (0x7u << 12);
    USART_CR1 = 0;
    USART_BRR = (APB1_HZ + PZ_UART_BAUD / 2u) / PZ_UART_BAUD; /* 16x oversampling */
    USART_CR1 = (1u << 13) | (1u << 3) | (1u << 2);
    DAC_CR = 1u;
    DEMCR |= 1u << 24; /* TRCENA */
    DWT_CYCCNT = 0;
    DWT_CTRL |= 1u;
    board_output_set(0.0f);
}

uint32_t board_core_hz(void) { return CORE_HZ; }
int board_systick_start(uint32_t rate_hz) { return cm4_systick_start(CORE_HZ, rate_hz); }
void board_systick_stop(void) { SYST_CSR = 0; }

int board_uart_putc(uint8_t c)
{
    if (!(USART_SR & (1u << 7))) return 0;
    USART_DR = c;
    return 1;
}

int board_uart_getc(void)
{
    uint32_t sr = USART_SR;
    if (!(sr & ((1u << 5) | (1u << 3)))) return -1;
    uint32_t d = USART_DR; /* reading SR then DR also clears an overrun */
    if (!(sr & (1u << 5))) return -1;
    return (int)(d & 0xFFu);
}

void board_idle(void) {}

uint32_t board_counter_read(void) { return DWT_CYCCNT; }
uint32_t board_counter_hz(void) { return CORE_HZ; }

void board_output_set(float volts)
{
    if (!(volts >= -80.0f && volts <= 80.0f)) volts = volts > 0.0f ? 80.0f : (volts < 0.0f ? -80.0f : 0.0f);
    board_output_volts = volts;
    DAC_DHR12R1 = (uint32_t)((volts + 80.0f) * (4095.0f / 160.0f) + 0.5f);
}
