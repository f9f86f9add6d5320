/**
 * @file pz_icsmc.h
 * @brief Integral continuous sliding-mode controller (ICSMC), eqs. (11)-(13), (22)-(24).
 *
 *   z   = integral of (r - phi_l x1) dt                       (11)
 *   s   = c1 x1 + c2 x2 + c3 x3 + c4 x4 + c5 z                (12)
 *   K_i = abar_i + (asup_i - abar_i + delta_i) s CB x_i / lambda              (22)
 *   u_d = bbar + gbar c5 r + ((bsup - bbar) + (g~ - gbar) c5 r + delta_d) s CB / lambda (23)
 *   u   = -K x + fhat(x3) - u_d                                (13)
 * with CB = C^T Bbar = c4 / Lbar and g~ from (24). Output clipped to +-u_limit <= 80 V.
 * Discretisation (docs/decisions/003-discretisation-and-safety.md): z is advanced by forward
 * rectangle z_k = z_{k-1} + Ts e_k before s_k is formed, and held in a compensated
 * (Kahan) sum so that float32 keeps nm-level increments.
 *
 * Reference feedforward (issue 15, pz_icsmc_ff_*): the plant inverse of the nominal model
 * (8) along the reference. With q_d = r / phi_l and the caller's derivatives
 * rd = [r', r'', r''', r''''] (the C does not differentiate: deterministic, exact for an
 * analytic reference; docs/design.md):
 *   Q_d   = -(m q_d'' + g q_d' + k q_d) / k1                   (8a with F_m = 0)
 *   u_lin = L Q_d'' + R Q_d' + k2 Q_d + k3 q_d                 (8b without f)
 *   x_d   = [q_d, q_d', Q_d, Q_d']
 * and the ICSMC acts on the error e = x - x_d (z is unchanged: r - phi_l x1 = -phi_l e1):
 *   s = c . e + c5 z,  u = u_lin + fhat(x3) - abar . e - bbar - w(e) s,
 *   w(e) = sum kg_i e_i^2 + kbg + g_r r
 * i.e. u = u_ff + u_fb with u_ff = u_lin + fhat(Q_d) (the inverse, the MRC estimate for
 * the hysteresis part) and the feedback's own fhat(x3) - fhat(Q_d). At rd = 0 and a
 * constant r, u_lin + abar . x_d = -gbar c5 r: the static part of (23). Saturation,
 * anti-windup and the NaN rules are those of the ICSMC; a non-finite rd is an input fault.
 */
#ifndef PZ_ICSMC_H
#define PZ_ICSMC_H

#include "pz/pz_control.h"
#include "pz/pz_mrc.h"
#include "pz/pz_types.h"

typedef struct {
    PZ_CTRL_PARAMS_HEAD    /* Ts, phi_l */
    pz_real c[5];          /**< sliding manifold c1..c5 */
    pz_real cb_bar;        /**< C^T Bbar = c4 / Lbar [1/H] */
    PZ_CTRL_SMC_BOUNDS     /* alpha_bar[4], alpha_sup[4], delta[4], beta_*, gamma_* */
    pz_real delta_d;       /**< > 0 */
    pz_real lambda;        /**< boundary layer thickness, > 0 */
    PZ_CTRL_IPARAMS_TAIL   /* u_limit, use_fhat, antiwindup, mrc */
} pz_icsmc_params_t;

typedef struct {
    pz_icsmc_params_t p;
    PZ_CTRL_ISTATE         /* mrc, z_hi, z_lo */
    /* Precomputed at init (the step is then 4 + 8 + 4 multiply-adds and a few scalars):
     *   u = u0 - w_gain s,  s = c . x + c5 z,
     *   u0     = -abar . x + fhat - bbar - (gbar c5) r,
     *   w_gain = sum kg_i x_i^2 + kbg + g_r r,
     *   kg_i = (asup_i - abar_i + delta_i) CB/lambda,  kbg = (bsup - bbar + delta_d) CB/lambda,
     *   g_r  = (g~ - gbar) c5 CB/lambda, g~ from (24) by the sign of c5 r. */
    pz_real kg[4];
    pz_real kbg;
    pz_real g_rpos;        /**< g_r for r > 0 */
    pz_real g_rneg;        /**< g_r for r < 0 */
    pz_real gbar_c5;       /**< gamma_bar c5 */
    uint32_t has_ff;       /**< 1 after pz_icsmc_ff_init: the reference feedforward is on */
    pz_real ff_x[4][5];    /**< x_d = ff_x . [r, r', r'', r''', r''''] */
    pz_real ff_u[5];       /**< u_lin = ff_u . [r, r', r'', r''', r''''] */
    pz_real xd[4];         /**< x_d of the last step (diagnostic; 0 without feedforward) */
    pz_real u_ff;          /**< u_lin of the last step [V] (diagnostic) */
    PZ_CTRL_INSTANCE_TAIL  /* u_max, status, magic */
} pz_icsmc_t;

/** pz_icsmc_init, pz_icsmc_reset, pz_icsmc_step (with the controller's own MRC estimate
 *  fhat(x3)), pz_icsmc_check_params (the contract: PZ_CTRL_API in pz/pz_control.h). */
PZ_CTRL_API(icsmc)

/** Nominal model of eq. (8) for the reference feedforward, SI units. */
typedef struct {
    pz_real m;             /**< equivalent mass, > 0 */
    pz_real g;             /**< damping */
    pz_real k;             /**< stiffness */
    pz_real k1;            /**< coupling of Q into (8a), != 0 */
    pz_real k2;            /**< inverse capacitance */
    pz_real k3;            /**< coupling of q into (8b) */
    pz_real L;             /**< shunt inductance, > 0 */
    pz_real R;             /**< shunt resistance */
} pz_ff_model_t;

/** Parameters of the ICSMC with reference feedforward. */
typedef struct {
    pz_icsmc_params_t icsmc; /**< the feedback law */
    pz_ff_model_t model;     /**< nominal model the inverse is taken of */
} pz_icsmc_ff_params_t;

/** Input of the feedforward ICSMC: the neutral input and the reference's derivatives. */
typedef struct {
    pz_real x[4];          /**< [q, dq/dt, Q, dQ/dt] in SI units */
    pz_real r;             /**< tip reference [m] */
    pz_real rd[4];         /**< r', r'', r''', r'''' [m/s^j] */
} pz_icsmc_ff_input_t;

typedef pz_icsmc_t pz_icsmc_ff_t;            /**< the same instance, has_ff = 1 */
typedef pz_ctrl_output_t pz_icsmc_ff_output_t; /**< the neutral output */

PZ_EXTERN_C_BEGIN

/**
 * @brief One control period with the hysteresis estimate supplied by the caller.
 *
 * For a loop whose observer already runs the same MRC at the same corrected charge
 * (pz_observer_output_t.fhat): the MRC is evaluated once per period and shared. The
 * controller's own MRC is neither evaluated nor advanced. With use_fhat = 0 the
 * estimate is ignored (the law has no fhat term).
 * @param inst initialised instance
 * @param in   state estimate and reference
 * @param fhat hysteresis estimate [V]; non-finite -> PZ_FAULT_INPUT
 * @param out  as pz_icsmc_step
 * @return as pz_icsmc_step
 */
pz_status_t pz_icsmc_step_fhat(pz_icsmc_t *inst, const pz_icsmc_input_t *in, pz_real fhat,
                               pz_icsmc_output_t *out);

/**
 * @brief Initialise an ICSMC with the reference feedforward (pz_icsmc_init of
 *        params->icsmc, then the inverse's coefficients from params->model).
 * @param inst   instance (caller-owned)
 * @param params parameters; copied
 * @return PZ_OK; PZ_FAULT_PARAM (latched) for invalid ICSMC or model parameters (m, L > 0,
 *         k1 != 0, all finite, coefficients representable); PZ_FAULT_UNINIT for NULL inst.
 */
pz_status_t pz_icsmc_ff_init(pz_icsmc_ff_t *inst, const pz_icsmc_ff_params_t *params);

/**
 * @brief The checks of pz_icsmc_ff_init without an instance (NULL is invalid).
 * @param params parameters
 * @return PZ_OK or PZ_FAULT_PARAM
 */
pz_status_t pz_icsmc_ff_check_params(const pz_icsmc_ff_params_t *params);

/**
 * @brief As pz_icsmc_reset (the feedforward has no memory).
 * @param inst initialised instance
 * @return as pz_icsmc_reset
 */
pz_status_t pz_icsmc_ff_reset(pz_icsmc_ff_t *inst);

/**
 * @brief One control period with the reference feedforward (the law in the file header).
 *
 * On an instance without feedforward (pz_icsmc_init) rd is ignored: pz_icsmc_step.
 * @param inst initialised instance
 * @param in   state estimate, reference and its derivatives
 * @param out  as pz_icsmc_step
 * @return as pz_icsmc_step; a non-finite in->rd is PZ_FAULT_INPUT (0 V, nothing committed)
 */
pz_status_t pz_icsmc_ff_step(pz_icsmc_ff_t *inst, const pz_icsmc_ff_input_t *in,
                             pz_icsmc_ff_output_t *out);

/**
 * @brief pz_icsmc_ff_step with the hysteresis estimate supplied by the caller (as
 *        pz_icsmc_step_fhat).
 * @param inst initialised instance
 * @param in   state estimate, reference and its derivatives
 * @param fhat hysteresis estimate [V]; non-finite -> PZ_FAULT_INPUT
 * @param out  as pz_icsmc_step
 * @return as pz_icsmc_ff_step
 */
pz_status_t pz_icsmc_ff_step_fhat(pz_icsmc_ff_t *inst, const pz_icsmc_ff_input_t *in,
                                  pz_real fhat, pz_icsmc_ff_output_t *out);

PZ_EXTERN_C_END

#endif /* PZ_ICSMC_H */
