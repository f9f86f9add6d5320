/* Host build of the DAQ role (controller_c/firmware/daq.c + link.c + the protocol codec)
 * against a mock board, driven by a script on stdin; every frame the DAQ sends and every
 * DAC write is printed for tests/firmware/test_daq_host.py.
 *
 * Script lines:  tick | tickc AMPS | limits SLEW_V_PER_S CURRENT_A | missed | cmd SEQ VOLTS | hb | poll | wait MS | set ID VALUE | get ID
 *                | lim VOLTS | count
 * Output lines:  DAC volts code status        (board_fe_write)
 *                MEAS seq tip charge current amp status
 *                FAULT seq code status detail
 *                PV id value result
 *                START rate | COUNT samples commands late missed trips tx_dropped */
#include <stdio.h>
#include <string.h>

#include "board/board.h"
#include "board/frontend.h"
#include "daq.h"
#include "link.h"
#include "pz/pz_frame.h"
#include "pz/pz_protocol.h"
#include "servo.h"

volatile float fw_u_lim = 80.0f;
volatile float board_fe_volts;
static uint32_t counter;
static uint8_t rx_bytes[256];
static size_t rx_len, rx_pos;
static pz_frame_decoder_t out_dec;
static pz_frame_t out_frame;

void board_irq_disable(void) {}
void board_irq_enable(void) {}
uint32_t board_counter_read(void) { return counter; }
uint32_t board_counter_hz(void) { return 25000000u; }
uint32_t servo_state(void) { return SERVO_IDLE; }
int board_fe_start(uint32_t rate_hz)
{
    printf("START %u\n", (unsigned)rate_hz);
    return 0;
}
void board_fe_stop(void) {}
void board_fe_write(float volts, uint32_t status)
{
    const uint32_t code = fe_volts_to_dac(volts);
    board_fe_volts = (float)((int32_t)code - FE_DAC_MID) * FE_DAC_LSB;
    printf("DAC %.17g %u %u\n", (double)board_fe_volts, (unsigned)code, (unsigned)status);
}
int board_uart_getc(void) { return rx_pos < rx_len ? rx_bytes[rx_pos++] : -1; }
int board_uart_putc(uint8_t c)
{
    if (pz_frame_decoder_feed(&out_dec, c, &out_frame) != PZ_FRAME_READY) return 1;
    const pz_frame_t *f = &out_frame;
    if (f->msg_id == PZ_MSG_MEASUREMENT) {
        pz_msg_measurement_t m;
        (void)pz_msg_measurement_decode(&m, f->payload, f->len);
        printf("MEAS %u %.17g %.17g %.17g %.17g %u\n", f->seq, (double)m.tip_displacement,
               (double)m.charge, (double)m.current, (double)m.amp_voltage, m.status);
    } else if (f->msg_id == PZ_MSG_FAULT) {
        pz_msg_fault_t m;
        (void)pz_msg_fault_decode(&m, f->payload, f->len);
        printf("FAULT %u %u %u %u\n", f->seq, m.code, m.status, (unsigned)m.detail);
    } else {
        printf("FRAME %u %u\n", f->msg_id, f->seq);
    }
    return 1;
}

static void service(const pz_frame_t *f) /* what main.c does with the rest: nothing here */
{
    printf("SERVICE %u\n", f->msg_id);
}

int main(void)
{
    char line[128];
    pz_frame_decoder_init(&out_dec);
    link_init(service);
    daq_init(10000u);
    while (fgets(line, sizeof line, stdin)) {
        char op[16] = {0};
        double a = 0.0, b = 0.0;
        const int n = sscanf(line, "%15s %lf %lf", op, &a, &b);
        if (n < 1) continue;
        if (!strcmp(op, "tick")) {
            const fe_sample_t s = {1e-6f, 2e-7f, 3e-6f};
            daq_fe_complete(&s);
        } else if (!strcmp(op, "tickc")) { /* a sample with this current [A] */
            const fe_sample_t s = {1e-6f, 2e-7f, (float)a};
            daq_fe_complete(&s);
        } else if (!strcmp(op, "limits")) {
            daq_set_limits((float)a, (float)b);
        } else if (!strcmp(op, "missed")) {
            daq_fe_tick_missed();
        } else if (!strcmp(op, "cmd")) {
            const pz_msg_voltage_command_t c = {(float)b};
            uint8_t pl[PZ_MSG_VOLTAGE_COMMAND_LEN];
            (void)pz_msg_voltage_command_encode(&c, pl, sizeof pl);
            rx_len = pz_frame_encode(PZ_MSG_VOLTAGE_COMMAND, (uint16_t)a, pl, sizeof pl, rx_bytes,
                                     sizeof rx_bytes);
            rx_pos = 0;
            pz_frame_decoder_t d;
            pz_frame_t f;
            pz_frame_decoder_init(&d);
            for (size_t i = 0; i < rx_len; ++i)
                if (pz_frame_decoder_feed(&d, rx_bytes[i], &f) == PZ_FRAME_READY) (void)daq_service(&f);
            rx_len = 0;
        } else if (!strcmp(op, "hb")) {
            daq_heartbeat();
        } else if (!strcmp(op, "poll")) {
            (void)daq_poll();
            (void)link_poll();
        } else if (!strcmp(op, "wait")) {
            counter += (uint32_t)(a * 25000.0);
        } else if (!strcmp(op, "set") || !strcmp(op, "get")) {
            float v = (float)b;
            const int r = daq_param((uint16_t)a, op[0] == 's', &v);
            printf("PV %u %.17g %d\n", (unsigned)a, (double)v, r);
        } else if (!strcmp(op, "lim")) {
            fw_u_lim = (float)a;
        } else if (!strcmp(op, "count")) {
            const daq_counters_t *c = daq_counters();
            printf("COUNT %u %u %u %u %u %u\n", (unsigned)c->samples, (unsigned)c->commands,
                   (unsigned)c->late, (unsigned)c->missed, (unsigned)c->trips,
                   (unsigned)c->tx_dropped);
        }
        fflush(stdout);
    }
    return 0;
}
