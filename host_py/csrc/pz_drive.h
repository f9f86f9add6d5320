/**
 * @file pz_drive.h
 * @brief The command's last steps, shared by the batch engine and the real-time loop: the
 *        open-loop drive's clip, and the law's filter stage.
 */
#ifndef PZ_DRIVE_H
#define PZ_DRIVE_H

#include "pz/pz_control.h"
#include "pz/pz_filter.h"

/**
 * @brief The drive sample @p w clipped to ±@p u_limit, in double, as
 *        piezoctl.open_loop.OpenLoop.step computes it: min(max(w, -lim), lim).
 * @param w        The drive waveform's value at this sample [V].
 * @param u_limit  The voltage limit [V] (> 0).
 * @return The command [V].
 */
static inline double pz_drive_command(double w, double u_limit)
{
    double u = w;
    if (-u_limit > u) u = -u_limit;
    if (u_limit < u) u = u_limit;
    return u;
}

/**
 * @brief The law's filter stage on its command: @p out->u through the chain @p filt, then
 *        clipped to ±@p limit in double; u_unsat becomes the chain's output and the chain's
 *        status is ORed into out->status.
 * @param filt   The filter chain (initialised; its state advances by one sample).
 * @param limit  The clip [V] (> 0, the law's u_limit).
 * @param out    The law's output, updated in place.
 */
static inline void pz_filter_stage(pz_filter_t *filt, double limit, pz_ctrl_output_t *out)
{
    pz_real yf;
    out->status |= pz_filter_step(filt, out->u, &yf);
    double v = (double)yf;
    if (v > limit) v = limit;
    if (v < -limit) v = -limit;
    out->u_unsat = yf;
    out->u = (pz_real)v;
}

#endif /* PZ_DRIVE_H */
