/**
 * @file pz_pid.h
 * @brief PI/PID baseline on the tip error, the law every commercial piezo controller offers.
 *
 *   e_k = r_k - phi_l x1_k                                    (tip error [m])
 *   z_k = z_k-1 + Ts e_k                                      (as eq. 11: forward rectangle,
 *                                                              compensated sum)
 *   d_k = a d_k-1 + b (e_k - e_k-1),  a = tau_d / (tau_d + Ts),  b = kd / (tau_d + Ts)
 *                                                             (first-order filtered
 *                                                              derivative, backward Euler;
 *                                                              e_-1 = e_0: no kick at start)
 *   u_k = kp e_k + ki z_k + d_k [+ fhat(x3)],  clipped to +-min(u_limit, PZ_U_ABS_MAX)
 * Anti-windup (antiwindup = 1): clamping, i.e. conditional integration, as the integral
 * laws: z_k is not committed when it deepens the saturation (PZ_STATUS_INT_HELD).
 * kd = 0 is a PI law; tau_d = 0 a raw backward difference. Faults as every law
 * (pz/pz_control.h): nothing is committed on a fault; a non-finite stored d latches
 * PZ_FAULT_STATE. Input/output: the neutral structs; out->s is the filtered derivative
 * term d_k [V], out->z the integral z_k [m s].
 */
#ifndef PZ_PID_H
#define PZ_PID_H

#include "pz/pz_control.h"
#include "pz/pz_mrc.h"
#include "pz/pz_types.h"

typedef struct {
    PZ_CTRL_PARAMS_HEAD    /* Ts, phi_l */
    pz_real kp;            /**< proportional gain [V/m] */
    pz_real ki;            /**< integral gain [V/(m s)] */
    pz_real kd;            /**< derivative gain [V s/m] */
    pz_real tau_d;         /**< derivative filter time constant [s], >= 0 */
    PZ_CTRL_IPARAMS_TAIL   /* u_limit, use_fhat (0 by default), antiwindup, mrc */
} pz_pid_params_t;

typedef struct {
    pz_pid_params_t p;
    PZ_CTRL_ISTATE         /* mrc, z_hi, z_lo */
    pz_real d_a;           /**< tau_d / (tau_d + Ts) */
    pz_real d_b;           /**< kd / (tau_d + Ts) */
    pz_real d;             /**< filtered derivative term of the last step [V] */
    pz_real e_prev;        /**< tip error of the last step [m] */
    uint32_t started;      /**< 0 after reset: the first step has e_-1 = e_0 */
    PZ_CTRL_INSTANCE_TAIL  /* u_max, status, magic */
} pz_pid_t;

/** pz_pid_init, pz_pid_reset, pz_pid_step, pz_pid_check_params (the contract:
 *  PZ_CTRL_API in pz/pz_control.h). */
PZ_CTRL_API(pid)

#endif /* PZ_PID_H */
