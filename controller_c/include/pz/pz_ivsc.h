/**
 * @file pz_ivsc.h
 * @brief Integral variable-structure controller (IVSC), Appendix C, eqs. (C.1)-(C.5).
 *
 *   z    = integral of (r - phi_l x1) dt                                (11)
 *   s    = c1 x1 + c2 x2 + c3 x3 + c4 x4 + c5 z                         (12)
 *   u_eq = -(C^T Bbar)^-1 [(C^T Abar - A_phi) x + c5 r] + fhat(x3)
 *        = -alpha_eq . x - (c5 / CB) r + fhat(x3)                       (C.3, C.1 corrected)
 *   u_s  = -eta M_xi(s),  M_xi(s) = s / (|s| + xi0 + xi1 |phi_l x1 - r|)  (C.4), (C.5)
 *   u    = u_eq + u_s                                                   (C.2)
 * alpha_eq = (C^T Bbar)^-1 (C^T Abar - A_phi) is computed on the host from the nominal
 * plant (it is the nominal alpha of eq. 16a); CB = C^T Bbar = c4 / Lbar.
 * Erratum: (C.1) prints "c5 r_d z"; the term is c5 r_d.
 * Discretisation, anti-windup and faults as for the ICSMC (docs/decisions/003-discretisation-and-safety.md): the
 * integral is advanced by forward rectangle before s is formed, held in a compensated sum,
 * and kept at its old value when integrating would deepen saturation.
 * Input/output structs are the neutral ones of pz/pz_control.h (one output shape for every controller).
 */
#ifndef PZ_IVSC_H
#define PZ_IVSC_H

#include "pz/pz_control.h"
#include "pz/pz_mrc.h"
#include "pz/pz_types.h"

typedef struct {
    PZ_CTRL_PARAMS_HEAD    /* Ts, phi_l */
    pz_real c[5];          /**< sliding manifold c1..c5 of (12) */
    pz_real cb_bar;        /**< C^T Bbar = c4 / Lbar [1/H], != 0 */
    pz_real alpha_eq[4];   /**< (C^T Bbar)^-1 (C^T Abar - A_phi), nominal plant */
    pz_real eta;           /**< switching gain [V], > 0 */
    pz_real xi0;           /**< > 0 */
    pz_real xi1;           /**< >= 0 [1/m] */
    PZ_CTRL_IPARAMS_TAIL   /* u_limit, use_fhat, antiwindup, mrc */
} pz_ivsc_params_t;

typedef struct {
    pz_ivsc_params_t p;
    PZ_CTRL_ISTATE         /* mrc, z_hi, z_lo */
    pz_real k_ref;         /**< c5 / CB */
    PZ_CTRL_INSTANCE_TAIL  /* u_max, status, magic */
} pz_ivsc_t;

/** pz_ivsc_init, pz_ivsc_reset, pz_ivsc_step, pz_ivsc_check_params (the contract:
 *  PZ_CTRL_API in pz/pz_control.h). */
PZ_CTRL_API(ivsc)

#endif /* PZ_IVSC_H */
