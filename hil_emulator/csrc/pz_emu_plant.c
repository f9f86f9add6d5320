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

double pz_emu_mrc_voltage(const pz_emu_plant_t *inst, double Q)
{
    const uint32_t n = inst->p.n_elements;
    if (n == 0u) return 0.0;
    const double D = Q * inst->inv_area;
    double s = 0.0;
    for (uint32_t i = 0; i < n; ++i) {
        const double d = D - inst->d_b[i];
        if (d >= inst->slip_pos[i]) {
            s += inst->p.e_rc[i];
        } else if (d <= inst->slip_neg[i]) {
            s += -inst->p.e_rc[i];
        } else {
            s += d * (inst->p.beta[i] + inst->beta_gamma[i] * d);
        }
    }
    return inst->p.h_p * s;
}

double pz_emu_mrc_update(pz_emu_plant_t *inst, double Q)
{
    const uint32_t n = inst->p.n_elements;
    if (n == 0u) return 0.0;
    const double D = Q * inst->inv_area;
    double s = 0.0;
    for (uint32_t i = 0; i < n; ++i) {
        const double d = D - inst->d_b[i];
        if (d >= inst->slip_pos[i]) {
            inst->d_b[i] = D - inst->slip_pos[i]; /* dragged along at the slip value */
            s += inst->p.e_rc[i];
        } else if (d <= inst->slip_neg[i]) {
            inst->d_b[i] = D - inst->slip_neg[i];
            s += -inst->p.e_rc[i];
        } else {
            s += d * (inst->p.beta[i] + inst->beta_gamma[i] * d);
        }
    }
    return inst->p.h_p * s;
}

void pz_emu_plant_reset(pz_emu_plant_t *inst, const double *x0)
{
    for (int i = 0; i < 4; ++i) inst->x[i] = x0 != NULL ? x0[i] : 0.0;
    for (uint32_t i = 0; i < PZ_EMU_MRC_MAX; ++i) inst->d_b[i] = 0.0;
    inst->steps = 0u;
    inst->nonfinite_inputs = 0u;
    (void)pz_emu_mrc_update(inst, inst->x[2]);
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
    const double aq = inst->coef[0], av = inst->coef[1], aQ = inst->coef[2];
    const double cq = inst->coef[3], cQ = inst->coef[4], cI = inst->coef[5];
    const double fa = F_m * inst->inv_m;
    const double fb = V * inst->inv_L;
    const double iL = inst->inv_L;
    const double h = inst->h;
    const double hh = 0.5 * h;
    const double h6 = h / 6.0;
    const int hyst = inst->p.n_elements > 0u;
    double q = inst->x[0], v = inst->x[1], Q = inst->x[2], I = inst->x[3];
    for (uint32_t sub = 0; sub < inst->p.substeps; ++sub) {
        double fq = hyst ? pz_emu_mrc_voltage(inst, Q) : 0.0;
        const double a1 = aq * q + av * v + aQ * Q + fa;
        const double b1 = cq * q + cQ * Q + cI * I + fb - fq * iL;
        const double q2 = q + hh * v, v2 = v + hh * a1, Q2 = Q + hh * I, I2 = I + hh * b1;
        fq = hyst ? pz_emu_mrc_voltage(inst, Q2) : 0.0;
        const double a2 = aq * q2 + av * v2 + aQ * Q2 + fa;
        const double b2 = cq * q2 + cQ * Q2 + cI * I2 + fb - fq * iL;
        const double q3 = q + hh * v2, v3 = v + hh * a2, Q3 = Q + hh * I2, I3 = I + hh * b2;
        fq = hyst ? pz_emu_mrc_voltage(inst, Q3) : 0.0;
        const double a3 = aq * q3 + av * v3 + aQ * Q3 + fa;
        const double b3 = cq * q3 + cQ * Q3 + cI * I3 + fb - fq * iL;
        const double q4 = q + h * v3, v4 = v + h * a3, Q4 = Q + h * I3, I4 = I + h * b3;
        fq = hyst ? pz_emu_mrc_voltage(inst, Q4) : 0.0;
        const double a4 = aq * q4 + av * v4 + aQ * Q4 + fa;
        const double b4 = cq * q4 + cQ * Q4 + cI * I4 + fb - fq * iL;
        q += h6 * (v + 2.0 * (v2 + v3) + v4);
        v += h6 * (a1 + 2.0 * (a2 + a3) + a4);
        Q += h6 * (I + 2.0 * (I2 + I3) + I4);
        I += h6 * (b1 + 2.0 * (b2 + b3) + b4);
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
