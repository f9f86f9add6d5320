/**
 * @file pz_batch.c
 * @brief Closed-loop experiment in C, controller_c against the emulator's plant
 *        (see pz_batch.h).
 */
#include "pz_batch.h"
#include "pz_drive.h"

#include <math.h>
#include <stddef.h>
#include <time.h>

static double pz_batch_clock(void)
{
    struct timespec ts;
    (void)clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

/* The law's step through the table (pz/pz_laws.h); an FF law gets row k of rd, the
 * learning's correction *c (NULL: none) added to its r_f (in.r already has it). */
static uint32_t pz_batch_control(const pz_batch_t *b, const pz_ctrl_input_t *in,
                                 const pz_real *c, pz_ctrl_output_t *out)
{
    pz_real ff[5];
    const pz_real *row = NULL;
    if (b->rd != NULL) {
        const double *rf = b->rd + 5u * (size_t)b->k;
        for (int i = 0; i < 5; ++i) ff[i] = (pz_real)rf[i];
        if (c != NULL) ff[0] = ff[0] + *c;
        row = ff;
    }
    return pz_law_step(b->kind, b->ctrl, in, row, out);
}

/* piezoctl_emulator.devices.quantise: r * round(v / r), half to even (the default
 * rounding mode); v itself for r <= 0 or a non-finite v */
static double pz_batch_quantise(double v, double r)
{
    if (!(r > 0.0) || !isfinite(v)) return v;
    return r * nearbyint(v / r);
}

/* The sensors' readings of x at sample k (DisplacementSensor, ChargeAmplifier,
 * CurrentMonitor .read); returns 0 when the tip reading is out of range. */
static int pz_batch_read(const pz_batch_devices_t *d, const double *x, double phi_l, double t,
                         uint32_t k, double y[3])
{
    const double *w = d->noise + 3u * (size_t)k;
    int ok = 1;
    double tip = phi_l * x[0] + w[0];
    const double r = d->tip_range;
    if (!isfinite(tip)) {
        tip = isfinite(r) ? copysign(r, tip) : 0.0;
        ok = 0;
    } else if (fabs(tip) > r) {
        tip = copysign(r, tip);
        ok = 0;
    } else {
        tip = pz_batch_quantise(tip, d->tip_res);
    }
    y[0] = tip;
    y[1] = pz_batch_quantise(d->charge_gain * x[2] + d->charge_offset + d->charge_drift * t +
                             w[1], d->charge_res);
    y[2] = pz_batch_quantise(x[3] + w[2], d->current_res);
    return ok;
}

/* Amplifier.apply: gain, limit, first-order bandwidth, slew rate, rails */
static double pz_batch_amplify(pz_batch_devices_t *d, double command)
{
    double u = isfinite(command) ? command : 0.0;
    const double lim = d->amp_limit;
    double target = d->amp_gain * u;
    if (-lim > target) target = -lim;
    if (lim < target) target = lim;
    const double prev = d->amp_v;
    double v = d->amp_a != 0.0 ? d->amp_a * prev + (1.0 - d->amp_a) * target : target;
    const double dv = v - prev;
    if (dv > d->amp_dv_max) {
        v = prev + d->amp_dv_max;
    } else if (dv < -d->amp_dv_max) {
        v = prev - d->amp_dv_max;
    }
    if (-d->amp_rail > v) v = -d->amp_rail;
    if (d->amp_rail < v) v = d->amp_rail;
    d->amp_v = v;
    return v;
}

uint32_t pz_batch_run(pz_batch_t *b, uint32_t max_steps)
{
    if (b == NULL || b->plant == NULL || b->r == NULL || b->f_m == NULL || b->rec == NULL ||
        (b->kind != PZ_LAW_NONE && (b->ctrl == NULL || !pz_law_known(b->kind))) ||
        (b->obs != NULL && b->x_true == NULL) || b->delay > PZ_BATCH_DELAY_MAX ||
        (b->dev != NULL && (b->obs == NULL || b->dev->noise == NULL || b->dev->meas == NULL)) ||
        (b->drive != NULL && (b->kind != PZ_LAW_NONE || !(b->u_limit > 0.0))) ||
        (b->filt_u != NULL && (b->kind == PZ_LAW_NONE || !(b->filt_limit > 0.0))) ||
        (b->ilc != NULL && (b->kind == PZ_LAW_NONE || b->drive != NULL))) {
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
        pz_ctrl_input_t in;
        pz_ctrl_output_t out;
        double xc[4];
        double tip = phi_l * x[0]; /* the tip the learning's error is measured from */
        int tip_ok = 1;
        if (b->obs != NULL) {
            pz_observer_meas_t meas;
            pz_observer_output_t est;
            double y[3] = {phi_l * x[0], x[2], x[3]};
            if (b->dev != NULL && !pz_batch_read(b->dev, x, phi_l, t, k, y)) {
                ++b->dev->range_samples;
                tip_ok = 0;
            }
            if (b->perturb != NULL) {
                for (int i = 0; i < 3; ++i) y[i] = y[i] + b->perturb[3u * k + (uint32_t)i];
            }
            for (int i = 0; i < 3; ++i) meas.y[i] = (pz_real)y[i];
            tip = y[0];
            if (b->dev != NULL) {
                for (int i = 0; i < 3; ++i) b->dev->meas[4u * (size_t)k + (uint32_t)i] = y[i];
            }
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
        pz_real c = (pz_real)0;
        const int learn = b->ilc != NULL && k >= b->ilc_from;
        if (learn) {
            if (!tip_ok) (void)pz_ilc_freeze(b->ilc, PZ_ILC_FROZEN_CALLER);
            const pz_real e = (pz_real)b->r[k] - (pz_real)tip;
            (void)pz_ilc_step(b->ilc, e, b->ilc_held, &c);
            in.r = in.r + c;
        }
        (void)pz_batch_control(b, &in, learn ? &c : NULL, &out);
        if (b->filt_u != NULL) pz_filter_stage(b->filt_u, b->filt_limit, &out);
        if (b->ilc != NULL) {
            b->ilc_held = (out.status & PZ_STATUS_SATURATED) != 0u;
            if ((out.status & PZ_FAULT_MASK) != 0u) {
                (void)pz_ilc_freeze(b->ilc, PZ_ILC_FROZEN_CALLER);
            }
            if (b->c_rec != NULL) b->c_rec[k] = (double)c;
            if (b->ilc->frozen != 0u && b->ilc_frozen_k == UINT32_MAX) b->ilc_frozen_k = k;
        }
        double u = (double)out.u;
        double u_unsat = (double)out.u_unsat;
        if (b->drive != NULL) {
            u_unsat = b->drive[k];
            u = pz_drive_command(u_unsat, b->u_limit);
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
        if (b->dev != NULL) {
            u_a = pz_batch_amplify(b->dev, u_a);
            b->dev->meas[4u * (size_t)k + 3u] = u_a;
        }
        pz_emu_plant_step(plant, u_a, b->f_m[k]);
        b->k = k + 1u;
        ++done;
    }
    return done;
}
