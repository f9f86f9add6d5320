/**
 * @file pz_filter.h
 * @brief A chain of biquads (notch, low-pass, lead-lag, ...) on one signal, for the
 *        measurements or the command (issue 22, filters in the loop).
 *
 * Each section is a normalized second-order section (a0 = 1),
 *     H_i(z) = (b0 + b1 z^-1 + b2 z^-2) / (1 + a1 z^-1 + a2 z^-2),
 * run in transposed direct form II:
 *     y = b0 x + z1;   z1 = b1 x - a1 y + z2;   z2 = b2 x - a2 y,
 * the sections in series (section 0 first). The host designs the coefficients
 * (piezoctl.laws.filters: bilinear transform with prewarping) and checks them again here.
 *
 * Bounded time (n_sections x 5 multiply-adds), no heap, no libm, caller-owned structs,
 * pz_real (float32 on the MCU). Contract: init / reset / step like the laws (pz_status_t).
 * A non-finite input gives PZ_FAULT_INPUT and y = 0 with the state untouched; a state that
 * turns non-finite for a finite input gives PZ_FAULT_NUMERIC, y = 0 and the state reset.
 */
#ifndef PZ_FILTER_H
#define PZ_FILTER_H

#include "pz/pz_types.h"

#ifdef __cplusplus
extern "C" {
#endif

/** Most biquad sections in one chain. */
#define PZ_FILTER_MAX_SECTIONS 8u

/** One normalized second-order section (a0 = 1). */
typedef struct {
    pz_real b0; /**< numerator, z^0 */
    pz_real b1; /**< numerator, z^-1 */
    pz_real b2; /**< numerator, z^-2 */
    pz_real a1; /**< denominator, z^-1 */
    pz_real a2; /**< denominator, z^-2 */
} pz_biquad_t;

/** A chain of sections (n_sections = 0: the identity). */
typedef struct {
    uint32_t n_sections;                         /**< 0..PZ_FILTER_MAX_SECTIONS */
    pz_biquad_t s[PZ_FILTER_MAX_SECTIONS];       /**< the sections, applied in order */
} pz_filter_params_t;

/** Filter instance (caller-owned). */
typedef struct {
    pz_filter_params_t p;                  /**< copy taken at init */
    pz_real z1[PZ_FILTER_MAX_SECTIONS];    /**< first state of each section */
    pz_real z2[PZ_FILTER_MAX_SECTIONS];    /**< second state of each section */
    uint32_t ready;                        /**< 1 after a successful init */
} pz_filter_t;

/**
 * @brief Check a chain: n_sections in range, every coefficient finite, every section
 *        stable (|a2| < 1 and |a1| < 1 + a2: both poles inside the unit circle).
 * @param p the parameters
 * @return PZ_OK or PZ_FAULT_PARAM
 */
pz_status_t pz_filter_check_params(const pz_filter_params_t *p);

/**
 * @brief Copy and check the parameters, zero the state.
 * @param f the instance
 * @param p the parameters
 * @return PZ_OK, PZ_FAULT_UNINIT (f NULL) or PZ_FAULT_PARAM (the instance is then not
 *         ready: step gives PZ_FAULT_UNINIT and y = 0)
 */
pz_status_t pz_filter_init(pz_filter_t *f, const pz_filter_params_t *p);

/**
 * @brief Zero the state (the parameters stay).
 * @param f the instance
 * @return PZ_OK or PZ_FAULT_UNINIT
 */
pz_status_t pz_filter_reset(pz_filter_t *f);

/**
 * @brief Filter one sample.
 * @param f the instance
 * @param x the input
 * @param y the output (0 on a fault)
 * @return PZ_OK, PZ_FAULT_UNINIT, PZ_FAULT_INPUT or PZ_FAULT_NUMERIC
 */
pz_status_t pz_filter_step(pz_filter_t *f, pz_real x, pz_real *y);

#ifdef __cplusplus
}
#endif
#endif /* PZ_FILTER_H */
