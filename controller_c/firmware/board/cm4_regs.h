/* Cortex-M4 core registers shared by every board (ARMv7-M ARM, B3.2). */
#ifndef PZ_CM4_REGS_H
#define PZ_CM4_REGS_H

#include <stdint.h>

#ifdef PZ_HOST_MOCK /* the host build of a board driver: registers are a test's memory */
volatile uint32_t *pz_mock_reg(uint32_t addr);
#define PZ_REG32(addr) (*pz_mock_reg((uint32_t)(addr)))
#else
#define PZ_REG32(addr) (*(volatile uint32_t *)(uintptr_t)(addr))
#endif

#define SYST_CSR PZ_REG32(0xE000E010u)   /* bit0 ENABLE, bit1 TICKINT, bit2 CLKSOURCE */
#define SYST_RVR PZ_REG32(0xE000E014u)
#define SYST_CVR PZ_REG32(0xE000E018u)
#define SCB_CPACR PZ_REG32(0xE000ED88u)
#define SCB_SHPR3 PZ_REG32(0xE000ED20u)  /* [31:24] SysTick priority */
#define DEMCR PZ_REG32(0xE000EDFCu)      /* bit24 TRCENA */
#define DWT_CTRL PZ_REG32(0xE0001000u)   /* bit0 CYCCNTENA */
#define DWT_CYCCNT PZ_REG32(0xE0001004u)

static inline int cm4_systick_start(uint32_t core_hz, uint32_t rate_hz)
{
    if (rate_hz == 0) return -1;
    uint32_t reload = core_hz / rate_hz;
    if (reload < 2u || reload - 1u > 0x00FFFFFFu) return -1;
    SYST_CSR = 0;
    SYST_RVR = reload - 1u;
    SYST_CVR = 0;
    SCB_SHPR3 = (SCB_SHPR3 & 0x00FFFFFFu); /* highest priority: the control loop */
    SYST_CSR = 0x7u;                        /* core clock, interrupt, enable */
    return 0;
}

#endif
