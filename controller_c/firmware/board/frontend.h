/**
 * @file frontend.h
 * @brief Board API of the analog front end: the sampling hardware that paces the servo.
 *
 * Three channels are converted simultaneously once per sample period: tip displacement
 * (displacement sensor), patch charge (charge amplifier) and current (shunt monitor). A
 * completed conversion calls servo_fe_complete() from the board's interrupt; a tick of the
 * sample clock whose conversion did not complete calls servo_fe_tick_missed() (the
 * front-end watchdog counts those). The servo answers every call by writing the amplifier
 * input with board_fe_write(). No host message is involved.
 *
 * Scaling (docs/firmware.md "Analog front end"): FE_ADC_BITS-bit codes, mid-scale
 * FE_ADC_MID = 0; SI value = (code - FE_ADC_MID) * LSB in float32, LSB = full scale / MID
 * (a power-of-two division: exact). A code above FE_ADC_MAX (an ADC overrun on the
 * STM32F407, an invalid conversion flagged by the QEMU bridge) is NaN. The 12-bit DAC
 * drives the HV amplifier: volts = (code - FE_DAC_MID) * FE_DAC_LSB, -80 .. +79.96 V.
 */
#ifndef PZ_FRONTEND_H
#define PZ_FRONTEND_H

#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#ifndef FE_ADC_BITS
#define FE_ADC_BITS 12u /**< the STM32F407's ADC; build with FE_BITS=16 for a 16-bit front end */
#endif
#define FE_ADC_MAX ((1u << FE_ADC_BITS) - 1u)
#define FE_ADC_MID ((int32_t)(1u << (FE_ADC_BITS - 1u)))
#define FE_TIP_FS 25.6e-6f      /**< m: +-full scale of the tip channel */
#define FE_CHARGE_FS 10.24e-6f  /**< C: +-full scale of the charge channel */
#define FE_CURRENT_FS 102.4e-6f /**< A: +-full scale of the current channel */
#define FE_TIP_LSB (FE_TIP_FS / (float)FE_ADC_MID)         /**< m per code */
#define FE_CHARGE_LSB (FE_CHARGE_FS / (float)FE_ADC_MID)   /**< C per code */
#define FE_CURRENT_LSB (FE_CURRENT_FS / (float)FE_ADC_MID) /**< A per code */
#ifndef FE_DAC_BITS
#define FE_DAC_BITS 12u /**< 12: STM32F407 DAC1; 16 (QEMU DAQ image), 18 (AD5781 board kit) */
#endif
#define FE_DAC_MAX ((1u << FE_DAC_BITS) - 1u)
#define FE_DAC_MID ((int32_t)(1u << (FE_DAC_BITS - 1u)))
/** V (amplifier output) per DAC code: 80 V / FE_DAC_MID (12 bit: 0.0390625 V, exact) */
#define FE_DAC_LSB (80.0f / (float)FE_DAC_MID)

/** One completed conversion in SI units (NaN: invalid conversion of that channel). */
typedef struct {
    float tip;     /**< m */
    float charge;  /**< C */
    float current; /**< A */
} fe_sample_t;

/** An ADC code as its SI value (NaN above FE_ADC_MAX).
 * @param code ADC code
 * @param lsb SI units per code
 * @return (code - FE_ADC_MID) * lsb, or NaN */
static inline float fe_code_to_si(uint32_t code, float lsb)
{
    if (code > FE_ADC_MAX) return __builtin_nanf("");
    return (float)((int32_t)code - FE_ADC_MID) * lsb;
}

/** The DAC code for an amplifier output of volts (rounded half away from zero, clipped
 * to the DAC range; NaN -> mid-scale = 0 V).
 * @param volts amplifier output [V]
 * @return DAC code 0..FE_DAC_MAX */
static inline uint32_t fe_volts_to_dac(float volts)
{
    if (!(volts == volts)) return (uint32_t)FE_DAC_MID;
    const float c = volts / FE_DAC_LSB;
    if (c >= (float)(FE_DAC_MAX - FE_DAC_MID)) return FE_DAC_MAX;
    if (c <= (float)-FE_DAC_MID) return 0u;
    const int32_t n = (int32_t)(c + (c >= 0.0f ? 0.5f : -0.5f));
    return (uint32_t)(n + FE_DAC_MID);
}

/** Start the sample clock at rate_hz: from now on each sample period ends in
 * servo_fe_complete() or servo_fe_tick_missed() (interrupt context).
 * @param rate_hz sample rate [Hz]
 * @return 0, or -1 if the rate cannot be made */
int board_fe_start(uint32_t rate_hz);
/** Stop the sample clock (the DAC keeps its last value; write 0 V first). */
void board_fe_stop(void);
/** Drive the amplifier input: DAC code of volts (fe_volts_to_dac, +-80 V clip).
 * @param volts amplifier output [V]
 * @param status the servo status word of this sample (reported by the QEMU bridge) */
void board_fe_write(float volts, uint32_t status);
/** Volts of the last DAC code written (what the amplifier is driven to). */
extern volatile float board_fe_volts;

/** Implemented by the servo, called by the board in interrupt context. */
void servo_fe_complete(const fe_sample_t *s);
/** Implemented by the servo: a sample-clock tick without a completed conversion. */
void servo_fe_tick_missed(void);

#ifdef __cplusplus
}
#endif
#endif /* PZ_FRONTEND_H */
