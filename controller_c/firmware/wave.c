/* Wave generator, see wave.h. */
#include "wave.h"

#include <math.h>

wave_cfg_t wave_cfg;
float wave_table[WAVE_TABLE_MAX];

static uint32_t started, since, div_cnt, step_n, cycle_n, done;

void wave_defaults(void)
{
    wave_cfg = (wave_cfg_t){WAVE_ZERO, 0u, 1u, 0u, 0u, 1u, 0.0f, 0.0f, 2.0f, 0.0f, 0.0f, 0.0f};
}

void wave_reset(void)
{
    started = since = div_cnt = step_n = cycle_n = done = 0u;
}

void wave_trigger(void)
{
    wave_reset();
    started = 1u;
}

int wave_started(void) { return (int)started; }

static int finite(float v) { return v == v && v - v == 0.0f; }

int wave_check(const wave_cfg_t *c)
{
    if (c->kind >= (uint32_t)WAVE_KINDS || c->rate_div < 1u || c->rate_div > 65535u) return 0;
    if (!finite(c->amplitude) || !finite(c->offset) || !finite(c->phase) || !finite(c->f0) ||
        !finite(c->f1) || !finite(c->period))
        return 0;
    if ((c->kind == WAVE_SQUARE || c->kind == WAVE_SINE || c->kind == WAVE_CHIRP) &&
        !(c->period >= 2.0f && c->period <= 16777216.0f))
        return 0;
    if (c->kind == WAVE_SQUARE && (float)(uint32_t)c->period != c->period) return 0;
    if (c->table_len < 1u || c->table_len > WAVE_TABLE_MAX) return 0;
    return 1;
}

#define TWO_PI 6.28318530717958647692f

float wave_next(void)
{
    const wave_cfg_t *c = &wave_cfg;
    if (!started || done || c->kind == WAVE_ZERO) return c->kind == WAVE_ZERO ? 0.0f : c->offset;
    if (since < c->delay) {
        ++since;
        return c->offset;
    }
    const uint32_t n = step_n;
    if (++div_cnt >= c->rate_div) {
        div_cnt = 0u;
        ++step_n;
    }
    float v;
    uint32_t cycle_len;
    switch (c->kind) {
    case WAVE_STEP:
        return c->offset + c->amplitude;
    case WAVE_SQUARE: {
        const uint32_t p = (uint32_t)c->period;
        cycle_len = p;
        v = (2u * (n % p) < p) ? c->amplitude : -c->amplitude;
        break;
    }
    case WAVE_SINE: {
        const uint32_t p = (uint32_t)c->period;
        const float m = (float)(n % p);
        cycle_len = p;
        v = c->amplitude * sinf(TWO_PI * (m / c->period) + c->phase);
        break;
    }
    case WAVE_CHIRP: {
        const uint32_t p = (uint32_t)c->period;
        const float m = (float)(n % p);
        cycle_len = p;
        const float cyc = c->f0 * m + (c->f1 - c->f0) * m * m / (2.0f * c->period);
        v = c->amplitude * sinf(TWO_PI * (cyc - floorf(cyc)));
        break;
    }
    default: /* WAVE_TABLE */
        cycle_len = c->table_len;
        v = c->amplitude * wave_table[n % c->table_len];
        break;
    }
    /* the last step of the last cycle ends the wave after this sample's hold */
    if (c->repeat && div_cnt == 0u && (n + 1u) % cycle_len == 0u) {
        if (++cycle_n >= c->repeat) done = 1u;
    }
    return c->offset + v;
}
