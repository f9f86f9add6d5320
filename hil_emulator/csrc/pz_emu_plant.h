/**
 * @file pz_emu_plant.h
 * @brief The emulator's plant of eq. (8) in C: RK4 with a zero-order hold on the inputs
 *        and its own Maxwell resistive capacitor (MRC) hysteresis model.
 *
 * Written for the emulator (hil_emulator), independently of controller_c: the plant is
 * always double precision (it stands in for physics, not for the MCU). The maths and the
 * order of the floating-point operations follow piezoctl_emulator.plant.Plant and
 * piezoctl_emulator.hysteresis.MRCModel, which stay the reference:
 *
 *     m q'' + g q' + k q + k1 Q           = F_m      (8a)
 *     L Q'' + R Q' + k2 Q + k3 q + f(Q)   = V        (8b)
 *
 * State x = [q, q', Q, Q']. One pz_emu_plant_step advances one control period Ts with V
 * and F_m held, in `substeps` classic RK4 sub-steps; inside a sub-step f(Q) is evaluated
 * with the slider memory frozen, and the memory is committed at the end of the sub-step.
 * No heap, no recursion, bounded time (substeps x 4 stages x (n_elements + modes)).
 *
 * A multi-mode beam (n_higher > 0): mode 1 is (m, g, k, k1, k3, phi_l), modes 2.. are the
 * mode_* arrays; each mode i has its own (8a) m_i q_i'' + g_i q_i' + k_i q_i + k1_i Q = F_i
 * with F_i = F_m phi_i / phi_1 (a tip force), and (8b) has sum_i k3_i q_i. The state x[4]
 * is then what the sensors see of the beam: x[0] = tip / phi_1 (tip = sum_i phi_i q_i),
 * x[1] = tip' / phi_1, x[2] = Q, x[3] = Q' (phi_l x[0] is the tip, as for one mode); the
 * modal states are mq[], mv[]. With n_higher == 0 the single-mode code runs unchanged.
 */
#ifndef PZ_EMU_PLANT_H
#define PZ_EMU_PLANT_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

/** Most elasto-slide elements of the hysteresis model. */
#define PZ_EMU_MRC_MAX 8
/** Most bending modes in all (mode 1 + PZ_EMU_MODES_MAX - 1 higher modes). */
#define PZ_EMU_MODES_MAX 8
/** Most RK4 sub-steps per control period. */
#define PZ_EMU_SUBSTEPS_MAX 64

/** pz_emu_plant_init result: parameters accepted. */
#define PZ_EMU_OK 0u
/** pz_emu_plant_init result: a parameter is out of range (see pz_emu_plant_check). */
#define PZ_EMU_BAD_PARAM 1u

/** Plant coefficients (SI units), the control period and the hysteresis. */
typedef struct {
    double m;      /**< modal mass [kg], > 0 */
    double g;      /**< damping [N s / m], >= 0 */
    double k;      /**< stiffness [N / m], > 0 */
    double k1;     /**< charge coupling into (8a) [N / C] */
    double k2;     /**< inverse capacitance [V / C], >= 0 */
    double k3;     /**< displacement coupling into (8b) [V / m] */
    double L;      /**< shunt inductance [H], > 0 */
    double R;      /**< shunt resistance [ohm], >= 0 */
    double phi_l;  /**< mode shape at the tip, y = phi_l q, != 0 */
    double Ts;     /**< control period [s], > 0 */
    uint32_t substeps;       /**< RK4 sub-steps per period, 1..PZ_EMU_SUBSTEPS_MAX */
    uint32_t n_elements;     /**< hysteresis elements, 0 (linear plant) .. PZ_EMU_MRC_MAX */
    double beta[PZ_EMU_MRC_MAX];  /**< element stiffness [V m / C], > 0 */
    double e_rc[PZ_EMU_MRC_MAX];  /**< slip field [V / m], > 0 or +inf (linear element) */
    double gamma;  /**< reversible nonlinearity [m^2 / C] */
    double h_p;    /**< patch thickness [m], > 0 (if n_elements > 0) */
    double area;   /**< electrode area w_p l_p [m^2], > 0 (if n_elements > 0) */
    uint32_t n_higher;  /**< higher bending modes, 0 (single mode) .. PZ_EMU_MODES_MAX - 1 */
    double mode_m[PZ_EMU_MODES_MAX - 1];     /**< modal mass of mode 2.. [kg], > 0 */
    double mode_g[PZ_EMU_MODES_MAX - 1];     /**< modal damping [N s / m], >= 0 */
    double mode_k[PZ_EMU_MODES_MAX - 1];     /**< modal stiffness [N / m], > 0 */
    double mode_k1[PZ_EMU_MODES_MAX - 1];    /**< charge coupling into its (8a) [N / C] */
    double mode_k3[PZ_EMU_MODES_MAX - 1];    /**< its coupling into (8b) [V / m] */
    double mode_phi_l[PZ_EMU_MODES_MAX - 1]; /**< its shape at the tip, finite */
} pz_emu_plant_params_t;

/** Plant instance (caller-owned). */
typedef struct {
    pz_emu_plant_params_t p;      /**< copy taken at init */
    double x[4];                  /**< state [q, q', Q, Q'] */
    double d_b[PZ_EMU_MRC_MAX];   /**< slider positions [C / m^2] */
    double slip_pos[PZ_EMU_MRC_MAX]; /**< D - D_b at +e_rc (precomputed) */
    double slip_neg[PZ_EMU_MRC_MAX]; /**< D - D_b at -e_rc (precomputed) */
    double beta_gamma[PZ_EMU_MRC_MAX]; /**< beta_i * gamma */
    double inv_area;              /**< 1 / area */
    double coef[6];               /**< -k/m, -g/m, -k1/m, -k3/L, -k2/L, -R/L */
    double inv_m;                 /**< 1 / m */
    double inv_L;                 /**< 1 / L */
    double h;                     /**< Ts / substeps */
    uint32_t n_modes;             /**< 1 + n_higher */
    double mq[PZ_EMU_MODES_MAX];  /**< modal displacements q_i (multi-mode) */
    double mv[PZ_EMU_MODES_MAX];  /**< modal velocities q_i' (multi-mode) */
    double mcoef[PZ_EMU_MODES_MAX][3]; /**< -k_i/m_i, -g_i/m_i, -k1_i/m_i */
    double mfd[PZ_EMU_MODES_MAX];  /**< F_i / F_m / m_i: 1/m_1, (phi_i/phi_1)(1/m_i) */
    double mcq[PZ_EMU_MODES_MAX];  /**< -k3_i/L */
    double mphi[PZ_EMU_MODES_MAX]; /**< phi_i at the tip */
    uint64_t steps;               /**< pz_emu_plant_step calls since the last reset */
    uint32_t nonfinite_inputs;    /**< V or F_m that were NaN/inf and replaced by 0 */
} pz_emu_plant_t;

/**
 * @brief Check a parameter set.
 * @param params the parameters
 * @return PZ_EMU_OK or PZ_EMU_BAD_PARAM
 */
uint32_t pz_emu_plant_check(const pz_emu_plant_params_t *params);

/**
 * @brief Validate and copy the parameters, precompute, reset to the zero state.
 * @param inst the instance
 * @param params the parameters (copied)
 * @return PZ_EMU_OK or PZ_EMU_BAD_PARAM (the instance is then unusable)
 */
uint32_t pz_emu_plant_init(pz_emu_plant_t *inst, const pz_emu_plant_params_t *params);

/**
 * @brief State to x0 (zeros if NULL), step count and the nonfinite counter to 0; the
 *        hysteresis to its virgin state, then committed at x0[2].
 * @param inst the instance
 * @param x0 initial [q, q', Q, Q'] or NULL
 */
void pz_emu_plant_reset(pz_emu_plant_t *inst, const double *x0);

/**
 * @brief Advance one control period with V and F_m held (NaN/inf -> 0, counted).
 * @param inst the instance
 * @param V shunt input voltage [V]
 * @param F_m generalized disturbance force [N]
 */
void pz_emu_plant_step(pz_emu_plant_t *inst, double V, double F_m);

/**
 * @brief Many periods in one call (tests, benchmarks).
 * @param inst the instance
 * @param V n voltages
 * @param F_m n forces, or NULL for none
 * @param n number of periods
 * @param x_out n x 4 states after each period (row-major), or NULL
 */
void pz_emu_plant_run(pz_emu_plant_t *inst, const double *V, const double *F_m, size_t n,
                      double *x_out);

/**
 * @brief Hysteresis voltage f(Q) with the current slider memory (no state change).
 * @param inst the instance
 * @param Q charge [C]
 * @return f(Q) [V] (0 for the linear plant)
 */
double pz_emu_mrc_voltage(const pz_emu_plant_t *inst, double Q);

/**
 * @brief Evaluate f(Q) and commit the slider positions (NaN leaves them untouched).
 * @param inst the instance
 * @param Q charge [C]
 * @return f(Q) [V] after the update
 */
double pz_emu_mrc_update(pz_emu_plant_t *inst, double Q);

#ifdef __cplusplus
}
#endif
#endif /* PZ_EMU_PLANT_H */
