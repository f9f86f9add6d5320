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
void HardFault_Handler(void) __attribute__((weak, alias("Default_Handler")));
void NMI_Handler(void) __attribute__((weak, alias("Default_Handler")));
void MemManage_Handler(void) __attribute__((weak, alias("Default_Handler")));
void BusFault_Handler(void) __attribute__((weak, alias("Default_Handler")));
void UsageFault_Handler(void) __attribute__((weak, alias("Default_Handler")));
void SVC_Handler(void) __attribute__((weak, alias("Default_Handler")));
void DebugMon_Handler(void) __attribute__((weak, alias("Default_Handler")));
void PendSV_Handler(void) __attribute__((weak, alias("Default_Handler")));
void SysTick_Handler(void) __attribute__((weak, alias("Default_Handler")));
/* External interrupt 0: the mps2-an386 UART0 RX interrupt (board_idle wake-up); the
 * STM32F407's WWDG, never enabled there. */
void Irq0_Handler(void) __attribute__((weak, alias("Default_Handler")));
/* Front-end interrupts: mps2-an386 UART1 RX (IRQ 2, the QEMU front-end bridge);
 * STM32F407 TIM2 (IRQ 28, the sample clock) and DMA2 stream 0 (IRQ 56, conversion done). */
void Irq2_Handler(void) __attribute__((weak, alias("Default_Handler")));
void Irq28_Handler(void) __attribute__((weak, alias("Default_Handler")));
void Irq56_Handler(void) __attribute__((weak, alias("Default_Handler")));

typedef void (*vector_t)(void);

__attribute__((section(".isr_vector"), used)) const vector_t pz_vectors[16 + PZ_NUM_IRQ] = {
    [0] = (vector_t)(uintptr_t)&_estack,
    [1] = Reset_Handler,
    [2] = NMI_Handler,
    [3] = HardFault_Handler,
    [4] = MemManage_Handler,
    [5] = BusFault_Handler,
    [6] = UsageFault_Handler,
    [11] = SVC_Handler,
    [12] = DebugMon_Handler,
    [14] = PendSV_Handler,
    [15] = SysTick_Handler,
    [16] = Irq0_Handler,
    [17] = Default_Handler,
    [18] = Irq2_Handler,
    [19 ... 16 + 27] = Default_Handler,
    [16 + 28] = Irq28_Handler,
#if PZ_NUM_IRQ > 57
    [16 + 29 ... 16 + 55] = Default_Handler,
    [16 + 56] = Irq56_Handler,
    [16 + 57 ... 16 + PZ_NUM_IRQ - 1] = Default_Handler,
#else
    [16 + 29 ... 16 + PZ_NUM_IRQ - 1] = Default_Handler,
#endif
};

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
