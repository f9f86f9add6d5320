/**
 * @file pz_batch.c
 * @brief Closed-loop experiment in C, controller_c against the emulator's plant
 *        (see pz_batch.h).
 */
#include "pz_batch.h"

#include <math.h>
#include <stddef.h>
#include <time.h>

static double pz_batch_clock(void)
{
    struct timespec ts;
    (void)clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

static uint32_t pz_batch_control(const pz_batch_t *b, const pz_icsmc_input_t *in,
                                 pz_icsmc_output_t *out)
{
    switch (b->kind) {
    case PZ_BATCH_ICSMC_FF: {
        pz_icsmc_ff_input_t fin;
        for (int i = 0; i < 4; ++i) fin.x[i] = in->x[i];
        fin.r = in->r;
        for (int i = 0; i < 4; ++i) fin.rd[i] = 0;
        if (b->rd != NULL) {
            const double *rf = b->rd + 5u * (size_t)b->k;
            fin.r = (pz_real)rf[0];
            for (int i = 0; i < 4; ++i) fin.rd[i] = (pz_real)rf[1 + i];
        }
        return pz_icsmc_ff_step((pz_icsmc_ff_t *)b->ctrl, &fin, out);
    }
    case PZ_BATCH_ICSMC: return pz_icsmc_step((pz_icsmc_t *)b->ctrl, in, out);
    case PZ_BATCH_CSMC: return pz_csmc_step((pz_csmc_t *)b->ctrl, in, out);
    case PZ_BATCH_IVSC: return pz_ivsc_step((pz_ivsc_t *)b->ctrl, in, out);
    case PZ_BATCH_LQR: return pz_lqr_step((pz_lqr_t *)b->ctrl, in, out);
    default:
        out->u = 0;
        out->u_unsat = 0;
        out->s = 0;
        out->z = 0;
        out->fhat = 0;
        out->status = 0u;
        return 0u;
    }
}

uint32_t pz_batch_run(pz_batch_t *b, uint32_t max_steps)
{
    if (b == NULL || b->plant == NULL || b->r == NULL || b->f_m == NULL || b->rec == NULL ||
        (b->kind != PZ_BATCH_OPEN_LOOP && b->ctrl == NULL) || b->kind > PZ_BATCH_ICSMC_FF ||
        (b->obs != NULL && b->x_true == NULL) || b->delay > PZ_BATCH_DELAY_MAX ||
        (b->drive != NULL && (b->kind != PZ_BATCH_OPEN_LOOP || !(b->u_limit > 0.0)))) {
        return 0u;
    }
    if (b->k == 0u) b->t_start = b->timing ? pz_batch_clock() : 0.0;
    pz_emu_plant_t *plant = b->plant;
    const double phi_l = plant->p.phi_l;
    uint32_t done = 0u;
    while (done < max_steps && b->k < b->n) {
        const uint32_t k = b->k;
        const double *x = plant->x;
        const double t = (double)k * b->Ts;
        const double t0 = b->timing ? pz_batch_clock() : (double)NAN;
        pz_icsmc_input_t in;
        pz_icsmc_output_t out;
        double xc[4];
        if (b->obs != NULL) {
            pz_observer_meas_t meas;
            pz_observer_output_t est;
            double y[3] = {phi_l * x[0], x[2], x[3]};
            if (b->perturb != NULL) {
                for (int i = 0; i < 3; ++i) y[i] = y[i] + b->perturb[3u * k + (uint32_t)i];
            }
            for (int i = 0; i < 3; ++i) meas.y[i] = (pz_real)y[i];
            (void)pz_observer_correct(b->obs, &meas, &est);
            for (int i = 0; i < 4; ++i) {
                in.x[i] = est.x[i];
                xc[i] = (double)est.x[i];
                b->x_true[4u * k + (uint32_t)i] = x[i];
            }
        } else {
            for (int i = 0; i < 4; ++i) {
                in.x[i] = (pz_real)x[i];
                xc[i] = x[i];
            }
        }
        in.r = (pz_real)b->r[k];
        (void)pz_batch_control(b, &in, &out);
        double u = (double)out.u;
        double u_unsat = (double)out.u_unsat;
        if (b->drive != NULL) {
            /* piezoctl.open_loop.OpenLoop.step: min(max(w, -lim), lim), in double */
            u_unsat = b->drive[k];
            u = u_unsat;
            if (-b->u_limit > u) u = -b->u_limit;
            if (b->u_limit < u) u = b->u_limit;
        }
        if (b->obs != NULL) (void)pz_observer_predict(b->obs, (pz_real)u);
        double *row = b->rec + (size_t)PZ_BATCH_NCOL * k;
        row[0] = t;
        row[1] = b->r[k];
        row[2] = phi_l * x[0];
        row[3] = u;
        row[4] = u_unsat;
        row[5] = xc[0];
        row[6] = xc[1];
        row[7] = xc[2];
        row[8] = xc[3];
        row[9] = (double)out.s;
        row[10] = (double)out.z;
        row[11] = (double)out.fhat;
        row[12] = b->f_m[k];
        row[13] = (double)out.status;
        row[14] = t0 - b->t_start;
        row[15] = b->timing ? pz_batch_clock() - t0 : (double)NAN;
        double u_a = u;
        if (b->delay > 0u) {
            double *slot = &b->u_queue[k % b->delay];
            u_a = *slot;
            *slot = u;
        }
        pz_emu_plant_step(plant, u_a, b->f_m[k]);
        b->k = k + 1u;
        ++done;
    }
    return done;
}
