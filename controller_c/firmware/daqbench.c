/* DAQ ISR budget image: the DAQ role's per-sample work on 1000 synthetic samples, timed
 * with the board counter; exits through semihosting. Under QEMU -icount shift=0 one
 * instruction is 1 ns of virtual time (the CAL line converts ticks to instructions); on the
 * STM32F407 the counter is DWT->CYCCNT and the same lines are cycles.
 *
 * Output: "CAL instr ticks hz", then "PART name n ticks state" per part:
 *   isr        the sample interrupt of the DAQ: three codes -> SI (fe_code_to_si), plausibility,
 *              period bookkeeping, the sample into the queue to the main loop (daq_fe_complete)
 *   drain      the main loop's Measurement: payload encode, frame (CRC-16 + COBS) into the
 *              TX ring (daq_poll)
 *   codec      the Measurement payload + frame encode alone (most of drain)
 *   command    the main loop's share per sample: the VoltageCommand frame (10 bytes on the
 *              wire) through the frame decoder, payload decode, clamp, DAC write (stubbed:
 *              the code computation only) (daq_service)
 *   base       the loop with an empty call (subtracted by the script) */
#include <stdint.h>

#include "benchio.h"
#include "board/board.h"
#include "board/frontend.h"
#include "daq.h"
#include "link.h"
#include "pz/pz_frame.h"
#include "pz/pz_protocol.h"
#include "semihosting.h"
#include "servo.h"

#ifndef PZ_BENCH_N
#define PZ_BENCH_N 1000u
#endif

volatile float fw_u_lim = 80.0f;
volatile float board_fe_volts;
static volatile uint32_t dac_sink;

int board_fe_start(uint32_t rate_hz) { return rate_hz ? 0 : -1; }
void board_fe_stop(void) {}
void board_fe_write(float volts, uint32_t status)
{
    const uint32_t code = fe_volts_to_dac(volts);
    board_fe_volts = (float)((int32_t)code - FE_DAC_MID) * FE_DAC_LSB;
    dac_sink = code ^ status;
}
uint32_t servo_state(void) { return SERVO_IDLE; }

static uint32_t lcg = 12345u;
static uint32_t codes[PZ_BENCH_N][3];
static uint8_t cmd_wire[PZ_BENCH_N][PZ_FRAME_WIRE_MAX];
static uint32_t cmd_len[PZ_BENCH_N];
static pz_frame_decoder_t dec;
static pz_frame_t frame;

static void make_inputs(void)
{
    for (uint32_t k = 0; k < PZ_BENCH_N; ++k) {
        lcg = lcg * 1664525u + 1013904223u;
        const int32_t noise = (int32_t)(lcg >> 26) - 32;
        const int32_t tri = (int32_t)(k % 200u < 100u ? k % 200u : 200u - k % 200u) - 50;
        codes[k][0] = (uint32_t)(FE_ADC_MID + (FE_ADC_MID * 10) / 26 + tri * 8 + noise);
        codes[k][1] = (uint32_t)(FE_ADC_MID + FE_ADC_MID / 5 + tri * 4 + noise);
        codes[k][2] = (uint32_t)(FE_ADC_MID + tri * 16 + noise);
        const pz_msg_voltage_command_t c = {(float)tri * 0.5f};
        uint8_t pl[PZ_MSG_VOLTAGE_COMMAND_LEN];
        (void)pz_msg_voltage_command_encode(&c, pl, sizeof pl);
        cmd_len[k] = (uint32_t)pz_frame_encode(PZ_MSG_VOLTAGE_COMMAND, (uint16_t)k, pl, sizeof pl,
                                               cmd_wire[k], sizeof cmd_wire[k]);
    }
}

enum { P_ISR, P_DRAIN, P_CODEC, P_CMD, P_BASE, P_N };
static const char *const names[P_N] = {"isr", "drain", "codec", "command", "base"};

static void command(uint32_t k)
{
    for (uint32_t i = 0; i < cmd_len[k]; ++i)
        if (pz_frame_decoder_feed(&dec, cmd_wire[k][i], &frame) == PZ_FRAME_READY)
            (void)daq_service(&frame);
}

__attribute__((noinline)) static void part(uint32_t which, uint32_t k)
{
    switch (which) {
    case P_ISR: {
        const fe_sample_t s = {fe_code_to_si(codes[k][0], FE_TIP_LSB),
                               fe_code_to_si(codes[k][1], FE_CHARGE_LSB),
                               fe_code_to_si(codes[k][2], FE_CURRENT_LSB)};
        daq_fe_complete(&s);
        break;
    }
    case P_CODEC: {
        const pz_msg_measurement_t m = {(float)k, 1e-6f, 2e-6f, 3.0f, 0u};
        uint8_t pl[PZ_MSG_MEASUREMENT_LEN], buf[PZ_FRAME_WIRE_MAX];
        (void)pz_msg_measurement_encode(&m, pl, sizeof pl);
        dac_sink = (uint32_t)pz_frame_encode(PZ_MSG_MEASUREMENT, (uint16_t)k, pl, sizeof pl, buf,
                                             sizeof buf);
        break;
    }
    case P_CMD:
        command(k);
        break;
    case P_DRAIN:
        (void)daq_poll();
        break;
    default:
        __asm volatile("" ::"r"(k) : "memory");
        break;
    }
}

int main(void)
{
    board_init();
    make_inputs();
    (void)pz_bench_calibrate(100000u); /* the CAL line */
    for (uint32_t p = 0; p < P_N; ++p) {
        daq_init(PZ_RATE_HZ);
        link_init(0);
        pz_frame_decoder_init(&dec);
        uint32_t total = 0;
        for (uint32_t k = 0; k < PZ_BENCH_N; ++k) {
            if (p == P_CMD || p == P_DRAIN) { /* the tick that opens period k (untimed) */
                const fe_sample_t s = {0.0f, 0.0f, 0.0f};
                daq_fe_complete(&s);
            }
            const uint32_t t0 = board_counter_read();
            part(p, k);
            total += board_counter_read() - t0;
            if (p == P_ISR) (void)daq_poll(); /* the main loop sends it (untimed) */
            if (p != P_CMD) command(k); /* answered in time: the normal path (untimed) */
            link_init(0);               /* the TX ring drained (untimed) */
        }
        const daq_counters_t *c = daq_counters();
        const uint32_t rep[4] = {PZ_BENCH_N, total, c->commands, c->late};
        pz_bench_line("PART", names[p], rep, 4u);
    }
    pz_bench_puts("END 0\n");
    sh_exit(0);
}
