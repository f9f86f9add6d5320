/* What the two measuring images (selftest.c, servobench.c) share: blocking text output
 * over the board UART, the counter calibration and their one-line report format. Not
 * linked into the control firmware (blocking output has no place beside the ISR). */
#ifndef PZ_BENCHIO_H
#define PZ_BENCHIO_H

#include <stdint.h>

/** @brief One character to the UART, waiting while its FIFO is full. @param c the byte */
void pz_bench_putc(char c);
/** @brief A NUL-terminated string. @param s the text */
void pz_bench_puts(const char *s);
/** @brief v in decimal. @param v the value */
void pz_bench_put_dec(uint32_t v);
/** @brief v as 8 lower-case hex digits. @param v the value */
void pz_bench_put_hex(uint32_t v);

/**
 * @brief A report line "tag[ name] v[0] .. v[n-1]\n", values in decimal.
 * @param tag  first word (BENCH, PART, CAL)
 * @param name second word, or NULL for none
 * @param v    the values
 * @param n    how many
 */
void pz_bench_line(const char *tag, const char *name, const uint32_t *v, uint32_t n);

/**
 * @brief Counter ticks of a loop of n iterations of 2 instructions (subs + bne): under
 *        QEMU -icount shift=0 the instructions per tick. Prints "CAL 2n ticks hz" unless
 *        the counter did not move.
 * @param n iterations (> 0)
 * @return the ticks (0: the counter does not run)
 */
uint32_t pz_bench_calibrate(uint32_t n);

#endif /* PZ_BENCHIO_H */
