/* Cortex-M4F startup: vector table, reset handler (FPU on, .data copied, .bss zeroed),
 * default fault handlers. Linker-script symbols: _estack, _sidata, _sdata, _edata,
 * _sbss, _ebss. PZ_NUM_IRQ (board-specific, set by the Makefile) sizes the table. */
#include <stdint.h>

#ifndef PZ_NUM_IRQ
#define PZ_NUM_IRQ 32
#endif

extern uint32_t _estack, _sidata, _sdata, _edata, _sbss, _ebss;
int main(void);

void Reset_Handler(void);
void Default_Handler(void);

/* Every other handler, once: X(vector slot, name). Each is a weak alias of Default_Handler
 * that a board or the application overrides by defining it; slot 16 + n is external
 * interrupt n. Irq0: the mps2-an386 UART0 RX interrupt (board_idle wake-up), the
 * STM32F407's WWDG (never enabled there). Front-end interrupts: mps2-an386 UART1 RX
 * (IRQ 2, the QEMU front-end bridge); STM32F407 TIM2 (IRQ 28, the sample clock) and DMA2
 * stream 0 (IRQ 56, conversion done; only on a table that long). */
#if PZ_NUM_IRQ > 56
#define PZ_IRQ56(X) X(16 + 56, Irq56_Handler)
#else
#define PZ_IRQ56(X)
#endif
#define PZ_HANDLERS(X)                                                                      \
    X(2, NMI_Handler) X(3, HardFault_Handler) X(4, MemManage_Handler)                      \
    X(5, BusFault_Handler) X(6, UsageFault_Handler) X(11, SVC_Handler)                     \
    X(12, DebugMon_Handler) X(14, PendSV_Handler) X(15, SysTick_Handler)                   \
    X(16 + 0, Irq0_Handler) X(16 + 2, Irq2_Handler) X(16 + 28, Irq28_Handler) PZ_IRQ56(X)

#define PZ_WEAK_HANDLER(slot, name) void name(void) __attribute__((weak, alias("Default_Handler")));
PZ_HANDLERS(PZ_WEAK_HANDLER)

typedef void (*vector_t)(void);

/* Reserved slots (7-10, 13) stay 0; every external interrupt defaults to Default_Handler
 * and the named ones then take their slots (the deliberate override -Woverride-init
 * warns of). */
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Woverride-init"
__attribute__((section(".isr_vector"), used)) const vector_t pz_vectors[16 + PZ_NUM_IRQ] = {
    [0] = (vector_t)(uintptr_t)&_estack,
    [1] = Reset_Handler,
    [16 ... 16 + PZ_NUM_IRQ - 1] = Default_Handler,
#define PZ_VECTOR(slot, name) [slot] = name,
    PZ_HANDLERS(PZ_VECTOR)
};
#pragma GCC diagnostic pop

/* No floating-point instruction may execute before CPACR grants CP10/CP11, so this
 * function touches only integer registers (checked in the disassembly: no v* ops). */
__attribute__((noreturn)) void Reset_Handler(void)
{
    *(volatile uint32_t *)0xE000ED88u |= 0xFu << 20; /* CPACR: CP10, CP11 full access */
    __asm volatile("dsb\n\tisb" ::: "memory");
    const uint32_t *src = &_sidata;
    for (uint32_t *dst = &_sdata; dst < &_edata;) *dst++ = *src++;
    for (uint32_t *dst = &_sbss; dst < &_ebss;) *dst++ = 0;
    (void)main();
    for (;;) {
    }
}

/* Unexpected exception or fault: park with interrupts off. The output stage was left
 * at its last value; a real board's amplifier enable should be dropped here. */
void Default_Handler(void)
{
    __asm volatile("cpsid i");
    for (;;) {
    }
}
