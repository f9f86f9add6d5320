/**
 * @file pz_lqr.h
 * @brief Linear-quadratic regulator with integral action (the paper's Section 4.1 baseline).
 *
 *   z = integral of (r - phi_l x1) dt                                   (as eq. 11)
 *   u = -(k1 x1 + k2 x2 + k3 x3 + k4 x4 + k5 z) [+ fhat(x3)]
 * The gains come from an LQR design on the nominal linear plant augmented with z (done on
 * the host, piezoctl.laws.baselines.lqr_design); the C side only gets numbers. The hysteresis
 * feedforward fhat is off by default: the paper's LQR treats f(Q) as a disturbance.
 * Discretisation, anti-windup and faults as for the ICSMC (docs/decisions/003-discretisation-and-safety.md).
 * Input/output structs are the neutral ones of pz/pz_control.h; out->s is 0 (no sliding variable).
 */
#ifndef PZ_LQR_H
#define PZ_LQR_H

#include "pz/pz_control.h"
#include "pz/pz_mrc.h"
#include "pz/pz_types.h"

typedef struct {
    PZ_CTRL_PARAMS_HEAD    /* Ts, phi_l */
    pz_real k[5];          /**< state gains on [x1, x2, x3, x4, z] */
    PZ_CTRL_IPARAMS_TAIL   /* u_limit, use_fhat (0 by default here), antiwindup, mrc */
} pz_lqr_params_t;

typedef struct {
    pz_lqr_params_t p;
    PZ_CTRL_ISTATE         /* mrc, z_hi, z_lo */
    PZ_CTRL_INSTANCE_TAIL  /* u_max, status, magic */
} pz_lqr_t;

/** pz_lqr_init, pz_lqr_reset, pz_lqr_step, pz_lqr_check_params (the contract:
 *  PZ_CTRL_API in pz/pz_control.h). */
PZ_CTRL_API(lqr)

#endif /* PZ_LQR_H */
