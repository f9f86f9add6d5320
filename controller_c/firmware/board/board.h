/**
 * @file board.h
 * @brief The board layer: everything the firmware needs from the hardware, nothing more.
 *
 * One implementation per board (board_mps2.c for QEMU's mps2-an386, board_stm32f4.c for
 * an STM32F407 at 168 MHz). The rest of the firmware never touches a register.
 */
#ifndef PZ_BOARD_H
#define PZ_BOARD_H

#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

/** Clocks, UART (8N1, non-blocking), the free-running counter and the output stage
 *  (which is left at 0 V). Call once, first, with interrupts still disabled. */
void board_init(void);

/** Name printed in banners, e.g. "mps2-an386". */
extern const char board_name[];

/** Core clock [Hz] (SysTick source). */
uint32_t board_core_hz(void);

/** Start SysTick at rate_hz (reload = core_hz / rate_hz - 1) with its interrupt enabled.
 *  Returns 0 on success, -1 if the rate cannot be represented in 24 bits. */
int board_systick_start(uint32_t rate_hz);
void board_systick_stop(void);

/** Queue one byte for transmission if the transmitter has room: 1 if taken, 0 if full. */
int board_uart_putc(uint8_t c);
/** One received byte (0..255), or -1 if none is waiting. Never blocks. */
int board_uart_getc(void);

/** Main loop idle hook, called with nothing to receive or transmit: may sleep until the
 *  next interrupt (UART RX or SysTick). mps2-an386: WFI with the UART0 RX interrupt
 *  enabled. Under QEMU -icount that matters: a guest that busy-polls the UART runs ~20x
 *  slower than real time (every MMIO access ends a translation block), a sleeping guest
 *  lets virtual time pass at real-time speed. STM32F4: returns at once (busy polling). */
void board_idle(void);

/** Free-running up-counter (wraps at 2^32; differences are modular). */
uint32_t board_counter_read(void);
/** Its rate [Hz]. On mps2-an386 it is the 25 MHz APB timer; under QEMU -icount shift=0
 *  one instruction is 1 ns of virtual time, so 1 tick = 1e9 / counter_hz instructions.
 *  On STM32F4 it is DWT->CYCCNT: 1 tick = 1 core cycle. */
uint32_t board_counter_hz(void);

/** Drive the actuator amplifier input for a command of `volts` (clipped to +-80 V by the
 *  board). mps2: stored in board_output_volts (no DAC). STM32F4: DAC1 on PA4, 0..4095 for
 *  -80..+80 V through the external amplifier. */
void board_output_set(float volts);
extern volatile float board_output_volts;

/** Interrupt mask helpers. */
#if defined(__arm__)
static inline void board_irq_disable(void) { __asm volatile("cpsid i" ::: "memory"); }
static inline void board_irq_enable(void) { __asm volatile("cpsie i" ::: "memory"); }
#else /* the host build of the DAQ and SPI drivers' tests (tests/firmware/test_daq_host.py) */
void board_irq_disable(void);
void board_irq_enable(void);
#endif

#ifdef __cplusplus
}
#endif
#endif /* PZ_BOARD_H */
