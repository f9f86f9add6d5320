/**
 * @file pz_emu_plant.c
 * @brief Plant of eq. (8): RK4 + zero-order hold + MRC hysteresis (see pz_emu_plant.h).
 *
 * The expressions keep the evaluation order of the Python reference
 * (piezoctl_emulator/plant.py, hysteresis.py) so that the two agree to rounding; build
 * with -ffp-contract=off (no fused multiply-add) for that.
 */
#include "pz_emu_plant.h"

#include <math.h>
#include <string.h>

static int pz_emu_finite(double v) { return isfinite(v) != 0; }

uint32_t pz_emu_plant_check(const pz_emu_plant_params_t *p)
{
    if (p == NULL) return PZ_EMU_BAD_PARAM;
    if (!(pz_emu_finite(p->m) && p->m > 0.0)) return PZ_EMU_BAD_PARAM;
    if (!(pz_emu_finite(p->g) && p->g >= 0.0)) return PZ_EMU_BAD_PARAM;
    if (!(pz_emu_finite(p->k) && p->k > 0.0)) return PZ_EMU_BAD_PARAM;
    if (!pz_emu_finite(p->k1) || !pz_emu_finite(p->k3)) return PZ_EMU_BAD_PARAM;
    if (!(pz_emu_finite(p->k2) && p->k2 >= 0.0)) return PZ_EMU_BAD_PARAM;
    if (!(pz_emu_finite(p->L) && p->L > 0.0)) return PZ_EMU_BAD_PARAM;
    if (!(pz_emu_finite(p->R) && p->R >= 0.0)) return PZ_EMU_BAD_PARAM;
    if (!(pz_emu_finite(p->phi_l) && p->phi_l != 0.0)) return PZ_EMU_BAD_PARAM;
    if (!(pz_emu_finite(p->Ts) && p->Ts > 0.0)) return PZ_EMU_BAD_PARAM;
    if (p->substeps < 1u || p->substeps > PZ_EMU_SUBSTEPS_MAX) return PZ_EMU_BAD_PARAM;
    if (p->n_elements > PZ_EMU_MRC_MAX) return PZ_EMU_BAD_PARAM;
    if (p->n_higher > PZ_EMU_MODES_MAX - 1u) return PZ_EMU_BAD_PARAM;
    for (uint32_t i = 0; i < p->n_higher; ++i) {
        if (!(pz_emu_finite(p->mode_m[i]) && p->mode_m[i] > 0.0)) return PZ_EMU_BAD_PARAM;
        if (!(pz_emu_finite(p->mode_g[i]) && p->mode_g[i] >= 0.0)) return PZ_EMU_BAD_PARAM;
        if (!(pz_emu_finite(p->mode_k[i]) && p->mode_k[i] > 0.0)) return PZ_EMU_BAD_PARAM;
        if (!pz_emu_finite(p->mode_k1[i]) || !pz_emu_finite(p->mode_k3[i]) ||
            !pz_emu_finite(p->mode_phi_l[i])) {
            return PZ_EMU_BAD_PARAM;
        }
    }
    if (p->n_elements > 0u) {
        if (!(pz_emu_finite(p->h_p) && p->h_p > 0.0)) return PZ_EMU_BAD_PARAM;
        if (!(pz_emu_finite(p->area) && p->area > 0.0)) return PZ_EMU_BAD_PARAM;
        if (!pz_emu_finite(p->gamma)) return PZ_EMU_BAD_PARAM;
        for (uint32_t i = 0; i < p->n_elements; ++i) {
            const double b = p->beta[i], e = p->e_rc[i];
            if (!(pz_emu_finite(b) && b > 0.0)) return PZ_EMU_BAD_PARAM;
            if (!(e > 0.0)) return PZ_EMU_BAD_PARAM; /* also NaN; +inf allowed */
            /* the slip field must be reachable on the monotone branch */
            if (pz_emu_finite(e) && 4.0 * fabs(p->gamma) * e > b) return PZ_EMU_BAD_PARAM;
        }
    }
    return PZ_EMU_OK;
}

uint32_t pz_emu_plant_init(pz_emu_plant_t *inst, const pz_emu_plant_params_t *params)
{
    if (inst == NULL) return PZ_EMU_BAD_PARAM;
    memset(inst, 0, sizeof(*inst));
    if (pz_emu_plant_check(params) != PZ_EMU_OK) return PZ_EMU_BAD_PARAM;
    inst->p = *params;
    const pz_emu_plant_params_t *p = &inst->p;
    inst->inv_m = 1.0 / p->m;
    inst->inv_L = 1.0 / p->L;
    inst->coef[0] = -p->k / p->m;
    inst->coef[1] = -p->g / p->m;
    inst->coef[2] = -p->k1 / p->m;
    inst->coef[3] = -p->k3 / p->L;
    inst->coef[4] = -p->k2 / p->L;
    inst->coef[5] = -p->R / p->L;
    inst->h = p->Ts / (double)p->substeps;
    inst->n_modes = 1u + p->n_higher;
    inst->mcoef[0][0] = inst->coef[0];
    inst->mcoef[0][1] = inst->coef[1];
    inst->mcoef[0][2] = inst->coef[2];
    inst->mfd[0] = inst->inv_m;
    inst->mcq[0] = inst->coef[3];
    inst->mphi[0] = p->phi_l;
    for (uint32_t i = 0; i < p->n_higher; ++i) {
        const double m = p->mode_m[i];
        inst->mcoef[i + 1u][0] = -p->mode_k[i] / m;
        inst->mcoef[i + 1u][1] = -p->mode_g[i] / m;
        inst->mcoef[i + 1u][2] = -p->mode_k1[i] / m;
        inst->mfd[i + 1u] = (p->mode_phi_l[i] / p->phi_l) * (1.0 / m);
        inst->mcq[i + 1u] = -p->mode_k3[i] / p->L;
        inst->mphi[i + 1u] = p->mode_phi_l[i];
    }
    inst->inv_area = p->n_elements > 0u ? 1.0 / p->area : 0.0;
    for (uint32_t i = 0; i < p->n_elements; ++i) {
        const double b = p->beta[i], e = p->e_rc[i], g = p->gamma;
        if (isinf(e)) {
            inst->slip_pos[i] = INFINITY;
            inst->slip_neg[i] = -INFINITY;
        } else {
            /* stable roots of beta*gamma*d^2 + beta*d -+ e = 0 */
            const double rp = b * b + 4.0 * b * g * e;
            const double rn = b * b - 4.0 * b * g * e;
            inst->slip_pos[i] = 2.0 * e / (b + sqrt(rp > 0.0 ? rp : 0.0));
            inst->slip_neg[i] = -2.0 * e / (b + sqrt(rn > 0.0 ? rn : 0.0));
        }
        inst->beta_gamma[i] = b * g;
    }
    pz_emu_plant_reset(inst, NULL);
    return PZ_EMU_OK;
}

/* The elements' sum of the MRC voltage at charge Q (before h_p). d_b_commit: NULL to only
 * evaluate, or inst->d_b: a slipping element's d_b is then dragged along at the slip value. */
static double pz_emu_mrc_sum(const pz_emu_plant_t *inst, double Q, double *d_b_commit)
{
    const uint32_t n = inst->p.n_elements;
    const double D = Q * inst->inv_area;
    double s = 0.0;
    for (uint32_t i = 0; i < n; ++i) {
        const double d = D - inst->d_b[i];
        if (d >= inst->slip_pos[i]) {
            if (d_b_commit != NULL) d_b_commit[i] = D - inst->slip_pos[i];
            s += inst->p.e_rc[i];
        } else if (d <= inst->slip_neg[i]) {
            if (d_b_commit != NULL) d_b_commit[i] = D - inst->slip_neg[i];
            s += -inst->p.e_rc[i];
        } else {
            s += d * (inst->p.beta[i] + inst->beta_gamma[i] * d);
        }
    }
    return s;
}

double pz_emu_mrc_voltage(const pz_emu_plant_t *inst, double Q)
{
    if (inst->p.n_elements == 0u) return 0.0;
    return inst->p.h_p * pz_emu_mrc_sum(inst, Q, NULL);
}

double pz_emu_mrc_update(pz_emu_plant_t *inst, double Q)
{
    if (inst->p.n_elements == 0u) return 0.0;
    return inst->p.h_p * pz_emu_mrc_sum(inst, Q, inst->d_b);
}

/* The sensors' view of a multi-mode beam: x[0] = tip / phi_1, x[1] = tip' / phi_1. */
static void pz_emu_modes_output(pz_emu_plant_t *inst)
{
    double s = inst->mphi[0] * inst->mq[0];
    double sv = inst->mphi[0] * inst->mv[0];
    for (uint32_t i = 1; i < inst->n_modes; ++i) {
        s = s + inst->mphi[i] * inst->mq[i];
        sv = sv + inst->mphi[i] * inst->mv[i];
    }
    inst->x[0] = s / inst->mphi[0];
    inst->x[1] = sv / inst->mphi[0];
}

void pz_emu_plant_reset(pz_emu_plant_t *inst, const double *x0)
{
    for (int i = 0; i < 4; ++i) inst->x[i] = x0 != NULL ? x0[i] : 0.0;
    for (uint32_t i = 0; i < PZ_EMU_MODES_MAX; ++i) {
        inst->mq[i] = 0.0;
        inst->mv[i] = 0.0;
    }
    if (inst->p.n_higher > 0u) { /* x0 is mode 1's [q, q'] (the others at rest) */
        inst->mq[0] = inst->x[0];
        inst->mv[0] = inst->x[1];
        pz_emu_modes_output(inst);
    }
    for (uint32_t i = 0; i < PZ_EMU_MRC_MAX; ++i) inst->d_b[i] = 0.0;
    inst->steps = 0u;
    inst->nonfinite_inputs = 0u;
    (void)pz_emu_mrc_update(inst, inst->x[2]);
}

/* One RK4 stage at the state (q, v, Q, I): the accelerations ab = (dv/dt, dI/dt) of eq. (8)
 * (dq/dt = v and dQ/dt = I need no work); fa = F_m/m, fb = V/L. */
static void pz_emu_stage(const pz_emu_plant_t *inst, double fa, double fb, double q, double v,
                         double Q, double I, double ab[2])
{
    const double *c = inst->coef; /* -k/m, -g/m, -k1/m, -k3/L, -k2/L, -R/L */
    const double fq = pz_emu_mrc_voltage(inst, Q); /* 0 without hysteresis */
    ab[0] = c[0] * q + c[1] * v + c[2] * Q + fa;
    ab[1] = c[3] * q + c[4] * Q + c[5] * I + fb - fq * inst->inv_L;
}

/* One RK4 stage of the multi-mode beam: a[i] = q_i'' of each mode, *b = Q''; fa[i] is
 * mode i's F_i / m_i, fb = V/L. Same order of operations as plant.py (_deriv_modes). */
static void pz_emu_stage_modes(const pz_emu_plant_t *inst, const double *fa, double fb,
                               const double *q, const double *v, double Q, double I,
                               double *a, double *b)
{
    const double *c = inst->coef; /* c[4] = -k2/L, c[5] = -R/L */
    const double fq = pz_emu_mrc_voltage(inst, Q);
    double s = 0.0;
    for (uint32_t i = 0; i < inst->n_modes; ++i) {
        const double *mc = inst->mcoef[i];
        a[i] = mc[0] * q[i] + mc[1] * v[i] + mc[2] * Q + fa[i];
        s = s + inst->mcq[i] * q[i];
    }
    *b = s + c[4] * Q + c[5] * I + fb - fq * inst->inv_L;
}

static void pz_emu_step_modes(pz_emu_plant_t *inst, double V, double F_m)
{
    const uint32_t n = inst->n_modes;
    const double fb = V * inst->inv_L;
    const double h = inst->h;
    const double hh = 0.5 * h;
    const double h6 = h / 6.0;
    const int hyst = inst->p.n_elements > 0u;
    double fa[PZ_EMU_MODES_MAX];
    double a1[PZ_EMU_MODES_MAX], a2[PZ_EMU_MODES_MAX], a3[PZ_EMU_MODES_MAX], a4[PZ_EMU_MODES_MAX];
    double q2[PZ_EMU_MODES_MAX], q3[PZ_EMU_MODES_MAX], q4[PZ_EMU_MODES_MAX];
    double v2[PZ_EMU_MODES_MAX], v3[PZ_EMU_MODES_MAX], v4[PZ_EMU_MODES_MAX];
    double *q = inst->mq, *v = inst->mv;
    double Q = inst->x[2], I = inst->x[3];
    for (uint32_t i = 0; i < n; ++i) fa[i] = F_m * inst->mfd[i];
    for (uint32_t sub = 0; sub < inst->p.substeps; ++sub) {
        double b1, b2, b3, b4;
        pz_emu_stage_modes(inst, fa, fb, q, v, Q, I, a1, &b1);
        for (uint32_t i = 0; i < n; ++i) {
            q2[i] = q[i] + hh * v[i];
            v2[i] = v[i] + hh * a1[i];
        }
        const double Q2 = Q + hh * I, I2 = I + hh * b1;
        pz_emu_stage_modes(inst, fa, fb, q2, v2, Q2, I2, a2, &b2);
        for (uint32_t i = 0; i < n; ++i) {
            q3[i] = q[i] + hh * v2[i];
            v3[i] = v[i] + hh * a2[i];
        }
        const double Q3 = Q + hh * I2, I3 = I + hh * b2;
        pz_emu_stage_modes(inst, fa, fb, q3, v3, Q3, I3, a3, &b3);
        for (uint32_t i = 0; i < n; ++i) {
            q4[i] = q[i] + h * v3[i];
            v4[i] = v[i] + h * a3[i];
        }
        const double Q4 = Q + h * I3, I4 = I + h * b3;
        pz_emu_stage_modes(inst, fa, fb, q4, v4, Q4, I4, a4, &b4);
        for (uint32_t i = 0; i < n; ++i) {
            q[i] += h6 * (v[i] + 2.0 * (v2[i] + v3[i]) + v4[i]);
            v[i] += h6 * (a1[i] + 2.0 * (a2[i] + a3[i]) + a4[i]);
        }
        Q += h6 * (I + 2.0 * (I2 + I3) + I4);
        I += h6 * (b1 + 2.0 * (b2 + b3) + b4);
        if (hyst) (void)pz_emu_mrc_update(inst, Q); /* commit once per sub-step */
    }
    inst->x[2] = Q;
    inst->x[3] = I;
    pz_emu_modes_output(inst);
    inst->steps++;
}

void pz_emu_plant_step(pz_emu_plant_t *inst, double V, double F_m)
{
    if (!pz_emu_finite(V)) {
        V = 0.0;
        inst->nonfinite_inputs++;
    }
    if (!pz_emu_finite(F_m)) {
        F_m = 0.0;
        inst->nonfinite_inputs++;
    }
    if (inst->p.n_higher > 0u) {
        pz_emu_step_modes(inst, V, F_m);
        return;
    }
    const double fa = F_m * inst->inv_m;
    const double fb = V * inst->inv_L;
    const double h = inst->h;
    const double hh = 0.5 * h;
    const double h6 = h / 6.0;
    const int hyst = inst->p.n_elements > 0u;
    double q = inst->x[0], v = inst->x[1], Q = inst->x[2], I = inst->x[3];
    for (uint32_t sub = 0; sub < inst->p.substeps; ++sub) {
        double k1[2], k2[2], k3[2], k4[2];
        pz_emu_stage(inst, fa, fb, q, v, Q, I, k1);
        const double q2 = q + hh * v, v2 = v + hh * k1[0], Q2 = Q + hh * I, I2 = I + hh * k1[1];
        pz_emu_stage(inst, fa, fb, q2, v2, Q2, I2, k2);
        const double q3 = q + hh * v2, v3 = v + hh * k2[0], Q3 = Q + hh * I2, I3 = I + hh * k2[1];
        pz_emu_stage(inst, fa, fb, q3, v3, Q3, I3, k3);
        const double q4 = q + h * v3, v4 = v + h * k3[0], Q4 = Q + h * I3, I4 = I + h * k3[1];
        pz_emu_stage(inst, fa, fb, q4, v4, Q4, I4, k4);
        q += h6 * (v + 2.0 * (v2 + v3) + v4);
        v += h6 * (k1[0] + 2.0 * (k2[0] + k3[0]) + k4[0]);
        Q += h6 * (I + 2.0 * (I2 + I3) + I4);
        I += h6 * (k1[1] + 2.0 * (k2[1] + k3[1]) + k4[1]);
        if (hyst) (void)pz_emu_mrc_update(inst, Q); /* commit once per sub-step */
    }
    inst->x[0] = q;
    inst->x[1] = v;
    inst->x[2] = Q;
    inst->x[3] = I;
    inst->steps++;
}

void pz_emu_plant_run(pz_emu_plant_t *inst, const double *V, const double *F_m, size_t n,
                      double *x_out)
{
    for (size_t i = 0; i < n; ++i) {
        pz_emu_plant_step(inst, V[i], F_m != NULL ? F_m[i] : 0.0);
        if (x_out != NULL) {
            for (int j = 0; j < 4; ++j) x_out[4 * i + j] = inst->x[j];
        }
    }
}
