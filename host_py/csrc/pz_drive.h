/**
 * @file pz_drive.h
 * @brief The open-loop drive's command, shared by the batch engine and the real-time loop.
 */
#ifndef PZ_DRIVE_H
#define PZ_DRIVE_H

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

#endif /* PZ_DRIVE_H */
