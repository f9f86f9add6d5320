/**
 * @file pz_types.h
 * @brief Scalar type, status word and hard limits shared by every piezoctl controller.
 *
 * The status bits are part of the protocol: the Python host reads them through cffi
 * (``lib.PZ_FAULT_*``), so there is one definition for both ends.
 */
#ifndef PZ_TYPES_H
#define PZ_TYPES_H

#include <stddef.h> /* NULL: every pointer check is `p == NULL` */
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

/** float on the MCU (single-precision FPU); define PZ_REAL_DOUBLE for a double build. */
#ifdef PZ_REAL_DOUBLE
typedef double pz_real;
#else
typedef float pz_real;
#endif

/** Absolute output limit in volts. A lower limit is configurable, a higher one never. */
#define PZ_U_ABS_MAX 80.0

/** Maximum number of MRC elasto-slide elements. */
#define PZ_MRC_MAX_ELEMENTS 8

/* Status word: faults force 0 V out; the other bits are informative. */
#define PZ_OK 0u
#define PZ_FAULT_INPUT 0x0001u     /**< a non-finite input (state, reference): 0 V this step */
#define PZ_FAULT_PARAM 0x0002u     /**< parameters invalid at init: 0 V until a valid init */
#define PZ_FAULT_STATE 0x0004u     /**< internal state corrupted: 0 V until reset */
#define PZ_FAULT_NUMERIC 0x0008u   /**< the law overflowed for finite inputs: 0 V this step */
#define PZ_FAULT_UNINIT 0x0010u    /**< step called before a successful init */
#define PZ_STATUS_SATURATED 0x0100u   /**< output clipped at the voltage limit */
#define PZ_STATUS_INT_HELD 0x0200u    /**< anti-windup held the integrator this step */
#define PZ_FAULT_MASK 0x00FFu

/*
 * Return conventions: one type per convention (pz/pz_control.h tells which function has which).
 *  - pz_status_t: the status word of the control functions (init, reset, step, check_params,
 *    correct, predict, update): PZ_OK, or PZ_* bits above. pz_status_str() names it.
 *  - pz_err_t: the int result of the codec functions (pz/pz_frame.h, pz/pz_protocol.h):
 *    >= 0 is success (PZ_ERR_OK, a size or count, PZ_FRAME_NONE / PZ_FRAME_READY), < 0 is
 *    -PZ_ERR_<reason> (the wire error codes of pz/pz_protocol.h). pz_err_str() names it.
 *  - size_t: a size written (the encoders), 0 on failure.
 * NULL checks (every public function of controller_c/src): each pointer argument is tested
 * first, with `if (p == NULL)` (or `p == NULL ||` joined in one test), before anything is
 * read or written, and gives the convention's failure: PZ_FAULT_UNINIT for a NULL instance,
 * input or output, PZ_FAULT_PARAM for NULL parameters, -PZ_ERR_<reason> or a 0 size from a
 * codec function; a void function returns without effect. Nothing dereferences NULL.
 * A pointer may instead go straight to a function that tests it the same way (a public
 * pz_* function, the steps' pz_step_guard). Exceptions, documented in their headers: the
 * hot-path pz_mrc_evaluate / pz_mrc_commit test nothing. tests/controller/test_null_checks.py
 * greps controller_c/src for both rules.
 */
/** Status word of a control function: PZ_OK or PZ_* bits. */
typedef uint32_t pz_status_t;
/** Result of a codec function: >= 0 success, -PZ_ERR_<reason> on failure. */
typedef int pz_err_t;

/**
 * @brief A short English name for a status word (like osqp_error_message).
 * @param status PZ_* bits as returned by an init, reset or step.
 * @return a static string: the most severe fault bit set (UNINIT, PARAM, STATE, NUMERIC,
 *         INPUT, in that order), else "saturated" / "integrator held" / "ok";
 *         "unknown fault" for a fault bit this version does not define. Never NULL.
 */
const char *pz_status_str(pz_status_t status);

/**
 * @brief The words of a wire error code (like osqp_error_message): the doc of its row in
 *        config/protocol/piezoctl_protocol.toml's errors table (PZ_ERRORS, pz/pz_protocol.h).
 * @param err a PZ_ERR_* code, or a codec function's negative result -PZ_ERR_*.
 * @return a static string, e.g. "frame CRC-16 mismatch" for PZ_ERR_BAD_CRC; "unknown error
 *         code" for a code this protocol version does not define. Never NULL.
 */
const char *pz_err_str(pz_err_t err);

#ifdef __cplusplus
}
#endif
#endif /* PZ_TYPES_H */
