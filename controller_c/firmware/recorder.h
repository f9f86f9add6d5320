/**
 * @file recorder.h
 * @brief Data recorder of the servo: selected channels into a RAM ring, streamed to the
 * host as RecorderRecord frames with a gap-free record index.
 *
 * Channels (bit i of REC_CHANNELS): 0 r, 1 y (measured tip), 2 u, 3 u_unsat, 4 q, 5 qdot,
 * 6 Q, 7 Qdot (the state the controller used: the observer's estimate), 8 s, 9 z, 10 fhat,
 * 11 status (status word | servo flags << 16, exact in the float), 12 Q measured,
 * 13 dQ/dt measured. Records are the selected channels in channel order.
 *
 * The ISR writes (recorder_sample), the main loop reads (recorder_poll): single producer,
 * single consumer, no lock. A full ring drops the new record and counts it
 * (REC_DROPPED); its index is still used, so the host sees the gap.
 */
#ifndef PZ_RECORDER_H
#define PZ_RECORDER_H

#include <stdint.h>

#define REC_NCH 14u
#ifndef REC_WORDS
#define REC_WORDS 16384u /**< ring size in 32-bit words (board Makefile: sized to RAM) */
#endif

enum { REC_TRIG_WAVE = 0, REC_TRIG_THRESHOLD = 1, REC_TRIG_HOST = 2 };

typedef struct {
    uint32_t channels, rate_div, trigger, thresh_channel, length;
    float threshold;
} rec_cfg_t;

extern rec_cfg_t rec_cfg; /**< written by the main loop while the servo is idle */

void recorder_defaults(void);
/** Empty the ring and wait for the trigger again (servo idle). */
void recorder_arm(void);
/** Trigger now (host command, or the wave start with REC_TRIG_WAVE). */
void recorder_trigger(void);
/** ISR: one sample of all REC_NCH channels. */
void recorder_sample(const float v[REC_NCH]);
/** Main loop: send at most one record if the link has room. @return 1 if one was sent */
int recorder_poll(void);
/** @return records the ring holds at the current channel count */
uint32_t recorder_capacity(void);
uint32_t recorder_count(void);
/** 1 when REC_LENGTH records were taken (REC_LENGTH 0: never): the servo ends the run. */
int recorder_done(void);
uint32_t recorder_dropped(void);
/** @return 1 if cfg is valid (1..14 channels, rate_div 1..65535, trigger known) */
int recorder_check(const rec_cfg_t *cfg);

#endif /* PZ_RECORDER_H */
