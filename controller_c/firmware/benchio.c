/* Text output and calibration of the measuring images. See benchio.h. */
#include "benchio.h"

#include "board/board.h"

void pz_bench_putc(char c)
{
    while (!board_uart_putc((uint8_t)c)) {
    }
}

void pz_bench_puts(const char *s)
{
    while (*s) pz_bench_putc(*s++);
}

void pz_bench_put_hex(uint32_t v)
{
    for (int i = 28; i >= 0; i -= 4) pz_bench_putc("0123456789abcdef"[(v >> i) & 0xFu]);
}

void pz_bench_put_dec(uint32_t v)
{
    char b[11];
    int n = 0;
    do {
        b[n++] = (char)('0' + v % 10u);
        v /= 10u;
    } while (v);
    while (n) pz_bench_putc(b[--n]);
}

void pz_bench_line(const char *tag, const char *name, const uint32_t *v, uint32_t n)
{
    pz_bench_puts(tag);
    if (name != 0) {
        pz_bench_putc(' ');
        pz_bench_puts(name);
    }
    for (uint32_t i = 0; i < n; ++i) {
        pz_bench_putc(' ');
        pz_bench_put_dec(v[i]);
    }
    pz_bench_putc('\n');
}

uint32_t pz_bench_calibrate(uint32_t n)
{
    uint32_t k = n;
    const uint32_t t0 = board_counter_read();
    __asm volatile("1: subs %0, %0, #1\n\tbne 1b" : "+r"(k)::"cc");
    const uint32_t ticks = board_counter_read() - t0;
    if (ticks != 0u) {
        const uint32_t v[3] = {2u * n, ticks, board_counter_hz()};
        pz_bench_line("CAL", 0, v, 3u);
    }
    return ticks;
}
