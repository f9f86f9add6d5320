/**
 * @file wave.h
 * @brief Wave generator of the servo: the reference, one value per sample.
 *
 * The reference changes only at sample boundaries: wave_next() is called once per sample
 * by the servo ISR. Before the trigger and during `delay` samples after it the output is
 * `offset`. Then wave step n = 0, 1, ... advances every `rate_div` samples:
 *   WAVE_STEP    offset + amplitude
 *   WAVE_SQUARE  offset + amplitude for (n mod P) < P/2, offset - amplitude otherwise
 *   WAVE_SINE    offset + amplitude * sinf(2 pi n / P + phase)
 *   WAVE_CHIRP   offset + amplitude * sinf(2 pi (f0 m + (f1 - f0) m^2 / (2 P))), m = n mod P
 *   WAVE_TABLE   offset + amplitude * table[n mod table_len]
 * with P = `period`. After `repeat` cycles (0 = forever; a cycle is P steps, or table_len
 * for the table) the output returns to `offset`. All float32.
 */
#ifndef PZ_WAVE_H
#define PZ_WAVE_H

#include <stdint.h>

#ifndef WAVE_TABLE_MAX
#define WAVE_TABLE_MAX 4096u
#endif

enum { WAVE_ZERO = 0, WAVE_STEP = 1, WAVE_SQUARE = 2, WAVE_SINE = 3, WAVE_CHIRP = 4,
       WAVE_TABLE = 5, WAVE_KINDS = 6 };

typedef struct {
    uint32_t kind, delay, rate_div, repeat, trigger, table_len;
    float amplitude, offset, period, phase, f0, f1;
} wave_cfg_t;

extern wave_cfg_t wave_cfg;          /**< written by the main loop while the servo is idle */
extern float wave_table[WAVE_TABLE_MAX];

/** Defaults: zero wave, rate_div 1, repeat 0, trigger 0, table_len 1. */
void wave_defaults(void);
/** Stop: output `offset` until the next wave_trigger(). */
void wave_reset(void);
/** Start the wave now (the next wave_next() is sample 0 after the trigger). */
void wave_trigger(void);
/** @return 1 once triggered */
int wave_started(void);
/** @return the reference of this sample; advances the generator by one sample */
float wave_next(void);
/** @return 1 if cfg is playable (kind known, rate_div >= 1, period >= 2 where used,
 * table_len in 1..WAVE_TABLE_MAX, finite numbers) */
int wave_check(const wave_cfg_t *cfg);

#endif /* PZ_WAVE_H */
