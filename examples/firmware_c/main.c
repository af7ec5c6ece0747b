/*
 * main.c - I/O shell of the example AEB firmware. All logic lives in aeb_node.c/aeb_logic.c.
 *
 *   aeb_fw IFNAME    SocketCAN raw socket on IFNAME (e.g. vcan0); 10 ms tick on a
 *                    CLOCK_MONOTONIC timerfd, poll() for frames in between; SIGTERM/SIGINT
 *                    (through a signalfd) end it with exit code 0; exit code 2 when the
 *                    interface cannot be opened.
 *   aeb_fw --stdio   host test mode: candump -L lines "(timestamp) IFNAME ID#DATA" on stdin,
 *                    the log timestamps are the clock (a tick runs whenever log time passes
 *                    the next tick), own frames as candump -L lines on stdout.
 * A summary of what was received, rejected and sent goes to stderr at exit.
 */
#include <errno.h>
#include <inttypes.h>
#include <signal.h>
#include <stdbool.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#include <linux/can.h>
#include <linux/can/raw.h>
#include <net/if.h>
#include <poll.h>
#include <sys/ioctl.h>
#include <sys/signalfd.h>
#include <sys/socket.h>
#include <sys/timerfd.h>

#include "aeb_node.h"

#define EXIT_USAGE 2
#define EXIT_NO_INTERFACE 2

static const char *g_prog = "aeb_fw";

static void print_usage(FILE *out)
{
    fprintf(out,
            "usage: %s IFNAME      run on the SocketCAN interface IFNAME (e.g. vcan0)\n"
            "       %s --stdio     read candump -L lines on stdin, write own frames to stdout\n"
            "       %s --help\n",
            g_prog, g_prog, g_prog);
}

static void print_summary(const aeb_node_t *node, uint64_t extra_count, const char *extra_name)
{
    const aeb_node_stats_t *s = &node->stats;
    fprintf(stderr,
            "%s: ticks=%" PRIu64 " tx=%" PRIu64 " rx=%" PRIu64 " used=%" PRIu64
            " ignored=%" PRIu64 " counter-gaps=%" PRIu64 " %s=%" PRIu64 " rejected:",
            g_prog, s->ticks, s->tx_frames, s->rx_frames, s->rx_used, s->rx_ignored,
            s->rx_counter_gaps, extra_name, extra_count);
    for (int i = AEB_E2E_REPEATED; i < AEB_E2E_STATUS_COUNT; ++i) {
        fprintf(stderr, " %s=%" PRIu64, aeb_e2e_status_name((aeb_e2e_status_t)i),
                s->rx_rejected[i]);
    }
    fputc('\n', stderr);
}

/* --- host test mode: candump -L on stdin/stdout --------------------------------------------- */
static volatile sig_atomic_t g_stop = 0;

static void on_stop_signal(int signum)
{
    (void)signum;
    g_stop = 1;
}

static int hex_value(char c)
{
    if (c >= '0' && c <= '9') return c - '0';
    if (c >= 'a' && c <= 'f') return c - 'a' + 10;
    if (c >= 'A' && c <= 'F') return c - 'A' + 10;
    return -1;
}

typedef enum { LINE_FRAME, LINE_OTHER_FRAME, LINE_BLANK, LINE_BAD } line_kind_t;

/* Parse "(sec.frac) IFNAME ID#DATA". LINE_OTHER_FRAME = valid line whose frame this firmware
 * does not use (extended/error, remote, CAN FD): its timestamp still drives the clock. */
static line_kind_t parse_candump_line(const char *p, int64_t *ts_us, char *ifname,
                                      size_t ifname_size, aeb_frame_t *frame)
{
    while (*p == ' ' || *p == '\t') ++p;
    if (*p == '\0' || *p == '\n' || *p == '\r') return LINE_BLANK;
    if (*p++ != '(') return LINE_BAD;
    if (*p < '0' || *p > '9') return LINE_BAD;
    int64_t sec = 0;
    for (int digits = 0; *p >= '0' && *p <= '9'; ++digits) {
        if (digits >= 12) return LINE_BAD; /* keeps sec * 1e6 far from overflow */
        sec = sec * 10 + (*p++ - '0');
    }
    int64_t frac_us = 0;
    if (*p == '.') {
        ++p;
        int digits = 0;
        while (*p >= '0' && *p <= '9') {
            if (digits < 6) frac_us = frac_us * 10 + (*p - '0');
            ++digits;
            ++p;
        }
        for (; digits < 6; ++digits) frac_us *= 10;
    }
    if (*p++ != ')') return LINE_BAD;
    *ts_us = sec * 1000000 + frac_us;
    if (*p != ' ' && *p != '\t') return LINE_BAD;
    while (*p == ' ' || *p == '\t') ++p;
    size_t n = 0;
    while (*p != '\0' && *p != ' ' && *p != '\t' && *p != '\n') {
        if (n + 1 < ifname_size) ifname[n++] = *p;
        ++p;
    }
    ifname[n] = '\0';
    if (n == 0) return LINE_BAD;
    while (*p == ' ' || *p == '\t') ++p;
    uint32_t id = 0;
    int id_digits = 0;
    for (; hex_value(*p) >= 0; ++p, ++id_digits) {
        if (id_digits >= 8) return LINE_BAD;
        id = (id << 4) | (uint32_t)hex_value(*p);
    }
    if ((id_digits != 3 && id_digits != 8) || *p++ != '#') return LINE_BAD;
    if (*p == 'R' || *p == 'r' || *p == '#') return LINE_OTHER_FRAME; /* remote / CAN FD */
    uint8_t len = 0;
    while (hex_value(p[0]) >= 0) {
        if (hex_value(p[1]) < 0 || len >= sizeof(frame->data)) return LINE_BAD;
        frame->data[len++] = (uint8_t)((hex_value(p[0]) << 4) | hex_value(p[1]));
        p += 2;
    }
    if (*p != '\0' && *p != '\n' && *p != '\r' && *p != ' ' && *p != '\t') return LINE_BAD;
    if (id_digits == 8 || id > CAN_SFF_MASK) return LINE_OTHER_FRAME; /* extended / error */
    frame->id = id;
    frame->len = len;
    return LINE_FRAME;
}

static void write_candump_line(FILE *out, int64_t ts_us, const char *ifname, const aeb_frame_t *f)
{
    fprintf(out, "(%" PRId64 ".%06" PRId64 ") %s %03" PRIX32 "#", ts_us / 1000000,
            ts_us % 1000000, ifname, f->id);
    for (uint8_t i = 0; i < f->len; ++i) fprintf(out, "%02X", f->data[i]);
    fputc('\n', out);
}

static void stdio_tick(aeb_node_t *node, int64_t now_us, const char *ifname)
{
    aeb_frame_t out[AEB_NODE_MAX_TX];
    size_t n = aeb_node_tick(node, now_us, out);
    for (size_t i = 0; i < n; ++i) write_candump_line(stdout, now_us, ifname, &out[i]);
    fflush(stdout);
}

static int run_stdio(void)
{
    struct sigaction sa;
    memset(&sa, 0, sizeof(sa));
    sa.sa_handler = on_stop_signal; /* no SA_RESTART: a blocked read returns EINTR */
    sigemptyset(&sa.sa_mask);
    sigaction(SIGINT, &sa, NULL);
    sigaction(SIGTERM, &sa, NULL);

    static aeb_node_t node;
    aeb_node_init(&node);
    const int64_t period_us = aeb_node_tick_period_us();
    char line[1024];
    char ifname[IFNAMSIZ + 1] = "vcan0";
    char line_if[IFNAMSIZ + 1];
    bool started = false;
    int64_t next_tick_us = 0, last_ts_us = 0;
    uint64_t lineno = 0, bad_lines = 0;

    while (!g_stop) {
        if (fgets(line, sizeof(line), stdin) == NULL) {
            if (ferror(stdin) && errno == EINTR && !g_stop) {
                clearerr(stdin);
                continue;
            }
            break;
        }
        ++lineno;
        if (strchr(line, '\n') == NULL && !feof(stdin)) {
            int c;
            while ((c = getchar()) != EOF && c != '\n') {
            }
            fprintf(stderr, "%s: line %" PRIu64 ": too long, ignored\n", g_prog, lineno);
            ++bad_lines;
            continue;
        }
        int64_t ts_us = 0;
        aeb_frame_t frame;
        memset(&frame, 0, sizeof(frame));
        line_kind_t kind = parse_candump_line(line, &ts_us, line_if, sizeof(line_if), &frame);
        if (kind == LINE_BLANK) continue;
        if (kind == LINE_BAD) {
            if (bad_lines < 10) {
                fprintf(stderr, "%s: line %" PRIu64 ": not a candump -L line, ignored\n", g_prog,
                        lineno);
            }
            ++bad_lines;
            continue;
        }
        memcpy(ifname, line_if, sizeof(ifname));
        if (!started) {
            started = true;
            next_tick_us = ts_us; /* first tick at the log's first timestamp */
        }
        /* frames stamped at or before a tick time are seen by that tick */
        while (ts_us > next_tick_us && !g_stop) {
            stdio_tick(&node, next_tick_us, ifname);
            next_tick_us += period_us;
        }
        if (ts_us > last_ts_us) last_ts_us = ts_us;
        if (kind == LINE_FRAME) aeb_node_on_frame(&node, &frame, ts_us);
    }
    while (started && !g_stop && next_tick_us <= last_ts_us) {
        stdio_tick(&node, next_tick_us, ifname);
        next_tick_us += period_us;
    }
    print_summary(&node, bad_lines, "bad-lines");
    return 0;
}

/* --- SocketCAN mode -------------------------------------------------------------------------- */
static int64_t monotonic_us(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (int64_t)ts.tv_sec * 1000000 + ts.tv_nsec / 1000;
}

static int open_can(const char *ifname)
{
    if (strlen(ifname) >= IFNAMSIZ) {
        fprintf(stderr, "error: cannot open CAN interface '%s': name too long\n", ifname);
        return -1;
    }
    int s = socket(PF_CAN, SOCK_RAW | SOCK_NONBLOCK | SOCK_CLOEXEC, CAN_RAW);
    if (s < 0) {
        int err = errno;
        fprintf(stderr, "error: cannot open CAN interface '%s': socket(PF_CAN, CAN_RAW): %s%s\n",
                ifname, strerror(err),
                err == EAFNOSUPPORT ? " (this kernel has no SocketCAN; try --stdio)" : "");
        return -1;
    }
    struct ifreq ifr;
    memset(&ifr, 0, sizeof(ifr));
    memcpy(ifr.ifr_name, ifname, strlen(ifname) + 1);
    if (ioctl(s, SIOCGIFINDEX, &ifr) < 0) {
        fprintf(stderr, "error: cannot open CAN interface '%s': %s\n", ifname, strerror(errno));
        close(s);
        return -1;
    }
    struct sockaddr_can addr;
    memset(&addr, 0, sizeof(addr));
    addr.can_family = AF_CAN;
    addr.can_ifindex = ifr.ifr_ifindex;
    if (bind(s, (struct sockaddr *)&addr, sizeof(addr)) < 0) {
        fprintf(stderr, "error: cannot bind to CAN interface '%s': %s\n", ifname, strerror(errno));
        close(s);
        return -1;
    }
    return s;
}

static int run_socketcan(const char *ifname)
{
    sigset_t mask;
    sigemptyset(&mask);
    sigaddset(&mask, SIGINT);
    sigaddset(&mask, SIGTERM);
    if (sigprocmask(SIG_BLOCK, &mask, NULL) < 0) {
        fprintf(stderr, "error: sigprocmask: %s\n", strerror(errno));
        return 1;
    }
    int sfd = signalfd(-1, &mask, SFD_NONBLOCK | SFD_CLOEXEC);
    if (sfd < 0) {
        fprintf(stderr, "error: signalfd: %s\n", strerror(errno));
        return 1;
    }
    int s = open_can(ifname);
    if (s < 0) {
        close(sfd);
        return EXIT_NO_INTERFACE;
    }
    int tfd = timerfd_create(CLOCK_MONOTONIC, TFD_NONBLOCK | TFD_CLOEXEC);
    if (tfd < 0) {
        fprintf(stderr, "error: timerfd_create: %s\n", strerror(errno));
        close(s);
        close(sfd);
        return 1;
    }
    static aeb_node_t node;
    aeb_node_init(&node);
    const int64_t period_us = aeb_node_tick_period_us();
    struct timespec start;
    clock_gettime(CLOCK_MONOTONIC, &start);
    struct itimerspec its;
    memset(&its, 0, sizeof(its));
    its.it_interval.tv_sec = (time_t)(period_us / 1000000);
    its.it_interval.tv_nsec = (long)(period_us % 1000000) * 1000L;
    its.it_value = start; /* absolute: first tick now, then every period on the grid */
    int rc = 0;
    if (timerfd_settime(tfd, TFD_TIMER_ABSTIME, &its, NULL) < 0) {
        fprintf(stderr, "error: timerfd_settime: %s\n", strerror(errno));
        rc = 1;
    }
    uint64_t missed_ticks = 0, tx_errors = 0;
    struct pollfd fds[3] = {
        {.fd = sfd, .events = POLLIN}, {.fd = s, .events = POLLIN}, {.fd = tfd, .events = POLLIN}};
    while (rc == 0) {
        if (poll(fds, 3, -1) < 0) {
            if (errno == EINTR) continue;
            fprintf(stderr, "error: poll: %s\n", strerror(errno));
            rc = 1;
            break;
        }
        if (fds[0].revents & POLLIN) {
            break; /* SIGTERM / SIGINT: clean exit */
        }
        if (fds[1].revents & (POLLERR | POLLHUP | POLLNVAL)) {
            fprintf(stderr, "error: CAN interface '%s' failed\n", ifname);
            rc = 1;
            break;
        }
        if (fds[1].revents & POLLIN) {
            struct can_frame cf;
            ssize_t got;
            while ((got = recv(s, &cf, sizeof(cf), 0)) == (ssize_t)sizeof(cf)) {
                if (cf.can_id & (CAN_EFF_FLAG | CAN_RTR_FLAG | CAN_ERR_FLAG)) {
                    continue; /* the DBC has standard data frames only */
                }
                aeb_frame_t frame;
                frame.id = cf.can_id & CAN_SFF_MASK;
                frame.len = cf.can_dlc <= CAN_MAX_DLEN ? cf.can_dlc : CAN_MAX_DLEN;
                memcpy(frame.data, cf.data, sizeof(frame.data));
                aeb_node_on_frame(&node, &frame, monotonic_us());
            }
            if (got < 0 && errno != EAGAIN && errno != EWOULDBLOCK && errno != EINTR) {
                fprintf(stderr, "error: recv on '%s': %s\n", ifname, strerror(errno));
                rc = 1;
                break;
            }
        }
        if (fds[2].revents & POLLIN) {
            uint64_t expirations = 0;
            if (read(tfd, &expirations, sizeof(expirations)) != (ssize_t)sizeof(expirations)) {
                continue;
            }
            if (expirations > 1) {
                missed_ticks += expirations - 1; /* fell behind: skip, do not burst */
            }
            aeb_frame_t out[AEB_NODE_MAX_TX];
            size_t n = aeb_node_tick(&node, monotonic_us(), out);
            for (size_t i = 0; i < n; ++i) {
                struct can_frame cf;
                memset(&cf, 0, sizeof(cf));
                cf.can_id = out[i].id;
                cf.can_dlc = out[i].len;
                memcpy(cf.data, out[i].data, out[i].len);
                if (write(s, &cf, sizeof(cf)) != (ssize_t)sizeof(cf)) {
                    ++tx_errors; /* e.g. ENOBUFS on a busy bus: the next tick sends again */
                }
            }
        }
    }
    print_summary(&node, missed_ticks, "missed-ticks");
    if (tx_errors) {
        fprintf(stderr, "%s: %" PRIu64 " frames could not be sent\n", g_prog, tx_errors);
    }
    close(tfd);
    close(s);
    close(sfd);
    return rc;
}

int main(int argc, char **argv)
{
    if (argc != 2) {
        print_usage(stderr);
        return EXIT_USAGE;
    }
    if (strcmp(argv[1], "--help") == 0 || strcmp(argv[1], "-h") == 0) {
        print_usage(stdout);
        return 0;
    }
    if (strcmp(argv[1], "--stdio") == 0) {
        return run_stdio();
    }
    if (argv[1][0] == '-') {
        fprintf(stderr, "error: unknown option '%s'\n", argv[1]);
        print_usage(stderr);
        return EXIT_USAGE;
    }
    return run_socketcan(argv[1]);
}
