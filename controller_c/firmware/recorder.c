/* Data recorder, see recorder.h. Each ring entry is the record index (as raw bits)
 * followed by the selected channels. */
#include "recorder.h"

#include <string.h>

#include "link.h"
#include "pz/pz_protocol.h"

rec_cfg_t rec_cfg;

static uint32_t ring[REC_WORDS];
static uint32_t stride = 2u, cap = REC_WORDS / 2u, nsel, span;
static uint32_t first12; /* the selection is channels 0..11 in order (the log's default) */
static uint8_t sel[REC_NCH];        /* selected channel indices, in channel order */
static uint32_t wpos, rpos;         /* word offsets of the next write / read entry */
static volatile uint32_t head, tail; /* entries; head written by the ISR, tail by main */
static volatile uint32_t triggered, taken, dropped;
static uint32_t div_cnt, have_prev;
static float prev_level;

static uint32_t popcount(uint32_t m)
{
    uint32_t n = 0;
    for (; m; m &= m - 1u) ++n;
    return n;
}

void recorder_defaults(void)
{
    rec_cfg = (rec_cfg_t){0x0FFFu, 1u, REC_TRIG_WAVE, 1u, 0u, 0.0f};
}

int recorder_check(const rec_cfg_t *c)
{
    const uint32_t n = popcount(c->channels);
    return n >= 1u && (c->channels >> REC_NCH) == 0u && c->rate_div >= 1u &&
           c->rate_div <= 65535u && c->trigger <= REC_TRIG_HOST && c->thresh_channel < REC_NCH &&
           c->threshold == c->threshold;
}

void recorder_arm(void)
{
    nsel = 0u;
    for (uint32_t i = 0; i < REC_NCH; ++i)
        if (rec_cfg.channels & (1u << i)) sel[nsel++] = (uint8_t)i;
    stride = nsel + 1u;
    first12 = rec_cfg.channels == 0x0FFFu;
    cap = REC_WORDS / stride;
    span = cap * stride;
    head = tail = 0u;
    wpos = rpos = 0u;
    triggered = taken = dropped = 0u;
    div_cnt = have_prev = 0u;
}

void recorder_trigger(void) { triggered = 1u; }

void recorder_sample(const float v[REC_NCH])
{
    const rec_cfg_t *c = &rec_cfg;
    if (!triggered) {
        if (c->trigger != REC_TRIG_THRESHOLD) return;
        const float level = v[c->thresh_channel];
        const int cross = have_prev && prev_level < c->threshold && level >= c->threshold;
        prev_level = level;
        have_prev = 1u;
        if (!cross) return;
        triggered = 1u;
    }
    if (c->length && taken >= c->length) return;
    const uint32_t due = div_cnt == 0u;
    if (++div_cnt >= c->rate_div) div_cnt = 0u;
    if (!due) return;
    const uint32_t index = taken;
    taken = index + 1u;
    const uint32_t h = head;
    if (h - tail >= cap) { /* full: this record is lost, the host sees the gap */
        dropped = dropped + 1u;
        return;
    }
    uint32_t *dst = &ring[wpos];
    dst[0] = index;
    if (first12) { /* the default selection: one block copy of the 12 channels' bits */
        __builtin_memcpy(&dst[1], v, 12u * sizeof(float));
    } else {
        for (uint32_t i = 0; i < nsel; ++i) {
            union {
                float f;
                uint32_t u;
            } w = {v[sel[i]]}; /* raw bits (no memcpy call: -ffreestanding) */
            dst[1u + i] = w.u;
        }
    }
    wpos = wpos + stride >= span ? 0u : wpos + stride;
    head = h + 1u;
}

int recorder_poll(void)
{
    const uint32_t t = tail;
    if (t == head) return 0;
    const uint32_t *src = &ring[rpos];
    pz_msg_recorder_record_t m;
    memset(&m, 0, sizeof m);
    m.index = src[0];
    float v[REC_NCH] = {0};
    memcpy(v, &src[1], (stride - 1u) * 4u);
    m.v0 = v[0]; m.v1 = v[1]; m.v2 = v[2]; m.v3 = v[3]; m.v4 = v[4]; m.v5 = v[5];
    m.v6 = v[6]; m.v7 = v[7]; m.v8 = v[8]; m.v9 = v[9]; m.v10 = v[10]; m.v11 = v[11];
    m.v12 = v[12]; m.v13 = v[13];
    uint8_t pl[PZ_MSG_RECORDER_RECORD_LEN];
    (void)pz_msg_recorder_record_encode(&m, pl, sizeof pl);
    if (!link_send_main_if_room(PZ_MSG_RECORDER_RECORD, (uint16_t)(m.index & 0xFFFFu), pl,
                                sizeof pl))
        return 0;
    rpos = rpos + stride >= span ? 0u : rpos + stride;
    tail = t + 1u;
    return 1;
}

uint32_t recorder_capacity(void) { return REC_WORDS / (popcount(rec_cfg.channels) + 1u); }
uint32_t recorder_count(void) { return taken; }
int recorder_done(void) { return rec_cfg.length != 0u && taken >= rec_cfg.length; }
uint32_t recorder_dropped(void) { return dropped; }
