/* The machine's floor for the host loop's link: the same exchange, no control, no Python.
 *
 *   pz_floor LINK RATE_HZ DURATION_S
 *
 * LINK: "pty" (a raw pty pair, as the emulator's) or "socketpair" (AF_UNIX stream).
 * RATE_HZ > 0, paced: a "DAQ" process sends a 26-byte frame (a Measurement's wire size) at
 *   absolute deadlines t0 + k T (clock_nanosleep TIMER_ABSTIME), the "host" process answers
 *   each with 12 bytes (a VoltageCommand's) as soon as it has read it. The DAQ counts a
 *   period missed when the answer has not arrived by the next deadline, and measures the
 *   round trip; the host measures its turnaround (arrival -> answer written).
 * RATE_HZ = 0, unpaced (lockstep's pattern): the host sends 12 bytes, the DAQ answers 26,
 *   back to back, for DURATION_S.
 * Optional 4th argument: SCHED_FIFO priority for both processes (0: leave as is).
 * Prints one JSON object. Bench code, not part of any product build. */
#define _GNU_SOURCE 1
#include <errno.h>
#include <fcntl.h>
#include <poll.h>
#include <sched.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/mman.h>
#include <sys/resource.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

#define REQ 12
#define REP 26
#define MAXN 2000000

static double now_s(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + (double)ts.tv_nsec * 1e-9;
}

static void sleep_until(double t)
{
    struct timespec ts;
    ts.tv_sec = (time_t)t;
    ts.tv_nsec = (long)((t - (double)ts.tv_sec) * 1e9);
    while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, NULL) == EINTR) {
    }
}

/* read exactly n bytes, waiting at most until deadline; 1 ok, 0 timeout, -1 error */
static int read_n(int fd, unsigned char *b, size_t n, double deadline)
{
    size_t off = 0;
    while (off < n) {
        double rem = deadline - now_s();
        if (rem <= 0) return 0;
        struct pollfd p = {fd, POLLIN, 0};
        struct timespec ts = {(time_t)rem, (long)((rem - (double)(time_t)rem) * 1e9)};
        int r = ppoll(&p, 1, &ts, NULL);
        if (r < 0 && errno != EINTR) return -1;
        if (r <= 0) continue;
        ssize_t got = read(fd, b + off, n - off);
        if (got > 0) off += (size_t)got;
        else if (got == 0 || (errno != EAGAIN && errno != EINTR)) return -1;
    }
    return 1;
}

static int write_n(int fd, const unsigned char *b, size_t n)
{
    size_t off = 0;
    while (off < n) {
        ssize_t w = write(fd, b + off, n - off);
        if (w > 0) off += (size_t)w;
        else if (w < 0 && errno != EAGAIN && errno != EINTR) return -1;
    }
    return 0;
}

static int cmp(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

static double pct(double *v, long n, double p)
{
    if (n <= 0) return -1.0;
    long i = (long)(p / 100.0 * (double)(n - 1) + 0.5);
    return v[i];
}

static double cpu_self(void)
{
    struct rusage ru;
    getrusage(RUSAGE_SELF, &ru);
    return (double)ru.ru_utime.tv_sec + (double)ru.ru_utime.tv_usec * 1e-6 +
           (double)ru.ru_stime.tv_sec + (double)ru.ru_stime.tv_usec * 1e-6;
}

int main(int argc, char **argv)
{
    if (argc < 4) {
        fprintf(stderr, "usage: pz_floor pty|socketpair RATE_HZ DURATION_S [FIFO_PRIO]\n");
        return 2;
    }
    const char *link = argv[1];
    double rate = atof(argv[2]), dur = atof(argv[3]);
    int prio = argc > 4 ? atoi(argv[4]) : 0;
    int daq_fd, host_fd;
    if (strcmp(link, "pty") == 0) {
        int m = posix_openpt(O_RDWR | O_NOCTTY);
        if (m < 0 || grantpt(m) || unlockpt(m)) return 3;
        int s = open(ptsname(m), O_RDWR | O_NOCTTY);
        if (s < 0) return 3;
        struct termios t;
        tcgetattr(s, &t);
        cfmakeraw(&t);
        tcsetattr(s, TCSANOW, &t);
        daq_fd = m;  /* the emulator holds the master */
        host_fd = s; /* the host opens the slave */
    } else {
        int sv[2];
        if (socketpair(AF_UNIX, SOCK_STREAM, 0, sv)) return 3;
        daq_fd = sv[0];
        host_fd = sv[1];
    }
    fcntl(daq_fd, F_SETFL, fcntl(daq_fd, F_GETFL) | O_NONBLOCK);
    fcntl(host_fd, F_SETFL, fcntl(host_fd, F_GETFL) | O_NONBLOCK);
    int sched_ok = 1;
    if (prio > 0) {
        struct sched_param sp = {.sched_priority = prio};
        sched_ok = sched_setscheduler(0, SCHED_FIFO, &sp) == 0;
        mlockall(MCL_CURRENT | MCL_FUTURE);
    }
    int pfd[2];
    if (pipe(pfd)) return 3;
    double t_end_all = now_s() + dur + 2.0;
    pid_t pid = fork();
    if (pid < 0) return 3;
    unsigned char req[REQ], rep[REP];
    memset(req, 0x11, REQ);
    memset(rep, 0x22, REP);
    req[REQ - 1] = 0;
    rep[REP - 1] = 0;
    if (pid == 0) { /* the "host": answer (paced) or ask (unpaced) */
        close(pfd[0]);
        static double turn[MAXN];
        long n = 0;
        double c0 = cpu_self();
        if (rate > 0) {
            for (;;) {
                int r = read_n(host_fd, rep, REP, t_end_all);
                if (r != 1) break;
                double t_in = now_s();
                if (write_n(host_fd, req, REQ)) break;
                if (n < MAXN) turn[n] = now_s() - t_in;
                n++;
            }
        } else {
            double t_end = now_s() + dur;
            while (now_s() < t_end) {
                double t_out = now_s();
                if (write_n(host_fd, req, REQ)) break;
                if (read_n(host_fd, rep, REP, t_out + 1.0) != 1) break;
                if (n < MAXN) turn[n] = now_s() - t_out;
                n++;
            }
            req[0] = 0xEE; /* tell the DAQ to stop */
            write_n(host_fd, req, REQ);
        }
        double cpu = cpu_self() - c0;
        long m = n < MAXN ? n : MAXN;
        qsort(turn, (size_t)m, sizeof turn[0], cmp);
        dprintf(pfd[1], "%ld %.9g %.9g %.9g %.9g\n", n, pct(turn, m, 50), pct(turn, m, 99),
                m ? turn[m - 1] : -1.0, n ? cpu / (double)n : -1.0);
        _exit(0);
    }
    close(pfd[1]);
    static double rtt[MAXN];
    long n = 0, missed = 0, answered = 0;
    double c0 = cpu_self(), t0 = now_s() + 0.05, wall = 0;
    if (rate > 0) {
        double T = 1.0 / rate;
        long N = (long)(dur * rate);
        for (long k = 0; k < N; ++k) {
            double dl = t0 + (double)k * T;
            if (now_s() > dl + T) { /* this period's deadline already passed */
                missed++;
                continue;
            }
            sleep_until(dl);
            double t_out = now_s();
            if (write_n(daq_fd, rep, REP)) break;
            int r = read_n(daq_fd, req, REQ, dl + T);
            double t_in = now_s();
            if (r == 1) {
                if (n < MAXN) rtt[n] = t_in - t_out;
                n++;
                answered++;
            } else { /* late: wait for it (the link stays in step), count the miss */
                missed++;
                if (r < 0 || read_n(daq_fd, req, REQ, t_in + 1.0) != 1) break;
            }
        }
        wall = now_s() - t0;
        shutdown(daq_fd, SHUT_RDWR);
        close(daq_fd);
    } else {
        for (;;) {
            if (read_n(daq_fd, req, REQ, t_end_all) != 1 || req[0] == 0xEE) break;
            if (write_n(daq_fd, rep, REP)) break;
            n++;
        }
        wall = dur;
    }
    double cpu_daq = cpu_self() - c0;
    char line[256] = {0};
    ssize_t got = read(pfd[0], line, sizeof line - 1);
    (void)got;
    waitpid(pid, NULL, 0);
    long hn = 0;
    double h50 = 0, h99 = 0, hmax = 0, hcpu = 0;
    sscanf(line, "%ld %lf %lf %lf %lf", &hn, &h50, &h99, &hmax, &hcpu);
    long m = n < MAXN ? n : MAXN;
    qsort(rtt, (size_t)m, sizeof rtt[0], cmp);
    if (rate > 0) {
        printf("{\"link\": \"%s\", \"rate_hz\": %g, \"duration_s\": %g, \"periods\": %ld, "
               "\"answered_on_time\": %ld, \"missed\": %ld, \"achieved_hz\": %.6g, "
               "\"rtt_p50_s\": %.6g, \"rtt_p99_s\": %.6g, \"rtt_max_s\": %.6g, "
               "\"host_turn_p50_s\": %.6g, \"host_turn_p99_s\": %.6g, \"host_turn_max_s\": %.6g, "
               "\"host_cpu_per_period_s\": %.6g, \"daq_cpu_per_period_s\": %.6g, "
               "\"sched_fifo\": %d}\n",
               link, rate, dur, (long)(dur * rate), answered, missed,
               (double)answered / wall, pct(rtt, m, 50), pct(rtt, m, 99),
               m ? rtt[m - 1] : -1.0, h50, h99, hmax, hcpu,
               (long)(dur * rate) ? cpu_daq / (double)(long)(dur * rate) : -1.0,
               prio > 0 && sched_ok);
    } else {
        printf("{\"link\": \"%s\", \"rate_hz\": 0, \"duration_s\": %g, \"exchanges\": %ld, "
               "\"exchanges_per_s\": %.6g, \"rtt_p50_s\": %.6g, \"rtt_p99_s\": %.6g, "
               "\"host_cpu_per_exchange_s\": %.6g, \"sched_fifo\": %d}\n",
               link, dur, hn, (double)hn / dur, h50, h99, hcpu, prio > 0 && sched_ok);
    }
    return 0;
}
