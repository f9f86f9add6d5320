/* Board layer for QEMU's mps2-an386 (Cortex-M4F, AN386 FPGA image), see board.h.
 * Peripherals (CMSDK APB): UART0 at 0x40004000, TIMER0 at 0x40000000, both on the 25 MHz
 * system clock; SysTick runs from the same 25 MHz core clock. */
#include "board.h"

#include "cm4_regs.h"

#define MPS2_SYSCLK_HZ 25000000u

#define UART0_BASE 0x40004000u
#define UART_DATA PZ_REG32(UART0_BASE + 0x00u)
#define UART_STATE PZ_REG32(UART0_BASE + 0x04u)  /* bit0 TX full, bit1 RX full */
#define UART_CTRL PZ_REG32(UART0_BASE + 0x08u)   /* bit0 TX en, bit1 RX en */
#define UART_INTCLR PZ_REG32(UART0_BASE + 0x0Cu)  /* write 1: bit0 TX, bit1 RX */
#define UART_BAUDDIV PZ_REG32(UART0_BASE + 0x10u)
#define NVIC_ISER0 PZ_REG32(0xE000E100u)
#define UART0_RX_IRQ 0u /* mps2-an386: UART0 RX = external interrupt 0 */

#define TIMER0_BASE 0x40000000u
#define TIMER_CTRL PZ_REG32(TIMER0_BASE + 0x00u)   /* bit0 enable */
#define TIMER_VALUE PZ_REG32(TIMER0_BASE + 0x04u)  /* counts down */
#define TIMER_RELOAD PZ_REG32(TIMER0_BASE + 0x08u)

#ifndef PZ_UART_BAUD
#define PZ_UART_BAUD 115200u /* no meaning under QEMU; BAUDDIV must only be >= 16 */
#endif

const char board_name[] = "mps2-an386";
volatile float board_output_volts;

void board_init(void)
{
    UART_CTRL = 0;
    UART_BAUDDIV = MPS2_SYSCLK_HZ / PZ_UART_BAUD;
    UART_CTRL = 0x3u | 0x8u; /* TX, RX, RX interrupt (wakes board_idle) */
    NVIC_ISER0 = 1u << UART0_RX_IRQ;
    TIMER_CTRL = 0;
    TIMER_RELOAD = 0xFFFFFFFFu;
    TIMER_VALUE = 0xFFFFFFFFu;
    TIMER_CTRL = 0x1u;
    board_output_set(0.0f);
}

uint32_t board_core_hz(void) { return MPS2_SYSCLK_HZ; }
int board_systick_start(uint32_t rate_hz) { return cm4_systick_start(MPS2_SYSCLK_HZ, rate_hz); }
void board_systick_stop(void) { SYST_CSR = 0; }

int board_uart_putc(uint8_t c)
{
    if (UART_STATE & 0x1u) return 0;
    UART_DATA = c;
    return 1;
}

int board_uart_getc(void)
{
    if (!(UART_STATE & 0x2u)) return -1;
    return (int)(UART_DATA & 0xFFu);
}

/* UART0 RX: only wakes the core out of WFI; the main loop reads the data. */
void Irq0_Handler(void) { UART_INTCLR = 0x2u; }

void board_idle(void)
{
    board_irq_disable();
    /* WFI wakes on a pending interrupt even with PRIMASK set, so a byte that arrives
     * between the check and the WFI is not slept through. */
    if (!(UART_STATE & 0x2u)) __asm volatile("wfi" ::: "memory");
    board_irq_enable();
}

uint32_t board_counter_read(void) { return 0xFFFFFFFFu - TIMER_VALUE; }
uint32_t board_counter_hz(void) { return MPS2_SYSCLK_HZ; }

void board_output_set(float volts)
{
    if (!(volts >= -80.0f && volts <= 80.0f)) volts = volts > 0.0f ? 80.0f : (volts < 0.0f ? -80.0f : 0.0f);
    board_output_volts = volts;
}
