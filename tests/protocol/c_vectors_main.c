/* Test driver for the C frame / payload codec (tests/protocol/test_c_codec.py).
 *
 * Reads commands from the file argv[1] (one per line, hex without spaces), prints results:
 *   CRC <hex>                  -> CRC <crc 4 hex>
 *   COBS <hex>                 -> COBS <encoded hex> <decoded-back hex>
 *   ENC <id> <seq> <w,w,..|->  -> ENC <payload hex> <frame hex>     (words: 8 hex each)
 *   DEC <id> <payload hex|->   -> DEC <rc> <w,w,..|->
 *   STREAM <hex>               -> FRAME <id> <seq> <payload hex|->  (per decoded frame)
 *                                 RCS <rc,rc,..|->                  (non-zero feed results)
 *                                 COUNTERS <ok> <crc> <len> <overlong> <garbage> <unknown>
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "pz/pz_frame.h"
#include "pz/pz_protocol.h"

#define LINE_MAX_CHARS 65536
#define BYTES_MAX (LINE_MAX_CHARS / 2)

static char line[LINE_MAX_CHARS];
static uint8_t bytes[BYTES_MAX];
static uint8_t out[BYTES_MAX * 2 + 16];
static uint8_t back[BYTES_MAX * 2 + 16];

static size_t parse_hex(const char *s, uint8_t *dst, size_t cap)
{
    size_t n = 0;
    if (s == NULL || strcmp(s, "-") == 0) return 0;
    while (s[0] && s[1] && n < cap) {
        unsigned v;
        if (sscanf(s, "%2x", &v) != 1) break;
        dst[n++] = (uint8_t)v;
        s += 2;
    }
    return n;
}

static void print_hex(const uint8_t *p, size_t n)
{
    if (n == 0) {
        fputs("-", stdout);
        return;
    }
    for (size_t i = 0; i < n; ++i) printf("%02x", p[i]);
}

int main(int argc, char **argv)
{
    if (argc != 2) {
        fprintf(stderr, "usage: %s commands.txt\n", argv[0]);
        return 2;
    }
    FILE *f = fopen(argv[1], "r");
    if (f == NULL) {
        perror(argv[1]);
        return 2;
    }
    static pz_frame_decoder_t dec;
    static pz_frame_t frame;
    while (fgets(line, sizeof line, f) != NULL) {
        line[strcspn(line, "\r\n")] = '\0';
        char *cmd = strtok(line, " ");
        if (cmd == NULL) continue;
        if (strcmp(cmd, "CRC") == 0) {
            size_t n = parse_hex(strtok(NULL, " "), bytes, BYTES_MAX);
            printf("CRC %04x\n", (unsigned)pz_crc16(bytes, n));
        } else if (strcmp(cmd, "COBS") == 0) {
            size_t n = parse_hex(strtok(NULL, " "), bytes, BYTES_MAX);
            size_t e = pz_cobs_encode(bytes, n, out, sizeof out);
            size_t d = 0;
            int rc = pz_cobs_decode(out, e, back, sizeof back, &d);
            fputs("COBS ", stdout);
            print_hex(out, e);
            putchar(' ');
            if (rc != PZ_ERR_OK)
                fputs("ERR", stdout);
            else
                print_hex(back, d);
            putchar('\n');
        } else if (strcmp(cmd, "ENC") == 0) {
            unsigned id = (unsigned)strtoul(strtok(NULL, " "), NULL, 0);
            unsigned seq = (unsigned)strtoul(strtok(NULL, " "), NULL, 0);
            char *ws = strtok(NULL, " ");
            uint32_t w[PZ_MSG_FIELDS_MAX];
            size_t nw = 0;
            if (ws != NULL && strcmp(ws, "-") != 0) {
                for (char *t = strtok(ws, ","); t != NULL && nw < PZ_MSG_FIELDS_MAX;
                     t = strtok(NULL, ","))
                    w[nw++] = (uint32_t)strtoul(t, NULL, 16);
            }
            size_t n = pz_msg_encode_words((uint8_t)id, w, nw, bytes, BYTES_MAX);
            size_t fl = pz_frame_encode((uint8_t)id, (uint16_t)seq, bytes, n, out, sizeof out);
            fputs("ENC ", stdout);
            print_hex(bytes, n);
            putchar(' ');
            print_hex(out, fl);
            putchar('\n');
        } else if (strcmp(cmd, "DEC") == 0) {
            unsigned id = (unsigned)strtoul(strtok(NULL, " "), NULL, 0);
            size_t n = parse_hex(strtok(NULL, " "), bytes, BYTES_MAX);
            uint32_t w[PZ_MSG_FIELDS_MAX];
            int rc = pz_msg_decode_words((uint8_t)id, bytes, n, w, PZ_MSG_FIELDS_MAX);
            printf("DEC %d ", rc);
            int nf = pz_msg_field_count((uint8_t)id);
            if (rc != PZ_ERR_OK || nf <= 0) {
                fputs("-", stdout);
            } else {
                for (int i = 0; i < nf; ++i) printf("%s%08lx", i ? "," : "", (unsigned long)w[i]);
            }
            putchar('\n');
        } else if (strcmp(cmd, "STREAM") == 0) {
            size_t n = parse_hex(strtok(NULL, " "), bytes, BYTES_MAX);
            pz_frame_decoder_init(&dec);
            int rcs[4096];
            size_t nrc = 0;
            for (size_t i = 0; i < n; ++i) {
                int rc = pz_frame_decoder_feed(&dec, bytes[i], &frame);
                if (rc == PZ_FRAME_READY) {
                    printf("FRAME %u %u ", (unsigned)frame.msg_id, (unsigned)frame.seq);
                    print_hex(frame.payload, frame.len);
                    putchar('\n');
                }
                if (rc != PZ_FRAME_NONE && nrc < 4096) rcs[nrc++] = rc;
            }
            fputs("RCS ", stdout);
            if (nrc == 0) fputs("-", stdout);
            for (size_t i = 0; i < nrc; ++i) printf("%s%d", i ? "," : "", rcs[i]);
            putchar('\n');
            const pz_frame_counters_t *c = &dec.counters;
            printf("COUNTERS %lu %lu %lu %lu %lu %lu\n", (unsigned long)c->frames_ok,
                   (unsigned long)c->bad_crc, (unsigned long)c->bad_length,
                   (unsigned long)c->overlong, (unsigned long)c->garbage,
                   (unsigned long)c->unknown_msg);
        } else {
            fprintf(stderr, "unknown command %s\n", cmd);
            return 2;
        }
    }
    fclose(f);
    return 0;
}
