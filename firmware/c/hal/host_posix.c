/*
 * host_posix.c: the host HAL and main() of `wiprig-fw-c`: the C firmware on a serial device
 * (a USB-UART, or the PTY the rig's `pty` link created), POSIX termios in raw mode.
 *
 *   wiprig-fw-c --port PATH [--baud N]
 *
 * After opening the port it prints one stderr line containing "listening" (the rig waits
 * for it). Exit status: 0 when the port closes (EOF, or EIO on a PTY whose peer is gone) or
 * on SIGINT/SIGTERM, 2 on an error. --baud is applied to a real UART when termios knows the
 * rate and ignored on a PTY. Not part of the portable core: floats, stdio and POSIX are fine
 * here (there are none of the first).
 */
#define _DEFAULT_SOURCE 1 /* B460800 etc. (Linux termios), cfmakeraw-free raw setup below */
#include <errno.h>
#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

#include "wfw_hal.h"
#include "wfw_loop.h"
#include "wfw_session.h"

#ifndef WFW_GAINS_HEADER_PATH
#define WFW_GAINS_HEADER_PATH "(unknown)"
#endif

static int port_fd = -1;
static volatile sig_atomic_t stop_flag = 0;

static void on_signal(int sig)
{
    (void)sig;
    stop_flag = 1;
}

long wfw_hal_uart_read(wp_octet *buf, size_t cap, uint_least32_t timeout_us)
{
    unsigned char tmp[512];
    struct pollfd p;
    ssize_t n;
    size_t i;
    int rc;
    int timeout_ms = (int)((timeout_us + 999u) / 1000u);
    p.fd = port_fd;
    p.events = POLLIN;
    p.revents = 0;
    rc = poll(&p, 1, timeout_ms);
    if (rc < 0) {
        return errno == EINTR ? 0 : WFW_HAL_ERROR;
    }
    if (rc == 0) {
        return 0;
    }
    if (cap > sizeof tmp) {
        cap = sizeof tmp;
    }
    n = read(port_fd, tmp, cap);
    if (n == 0) {
        return WFW_HAL_CLOSED;
    }
    if (n < 0) {
        if (errno == EINTR || errno == EAGAIN || errno == EWOULDBLOCK) {
            return 0;
        }
        return errno == EIO ? WFW_HAL_CLOSED : WFW_HAL_ERROR;
    }
    for (i = 0; i < (size_t)n; i++) {
        buf[i] = (wp_octet)tmp[i];
    }
    return (long)n;
}

int wfw_hal_uart_write(const wp_octet *buf, size_t len)
{
    unsigned char tmp[WFW_OUTBOX_CAP];
    size_t i, done = 0;
    if (len > sizeof tmp) {
        return WFW_HAL_ERROR;
    }
    for (i = 0; i < len; i++) {
        tmp[i] = (unsigned char)(buf[i] & 0xFFu);
    }
    while (done < len) {
        ssize_t n = write(port_fd, tmp + done, len - done);
        if (n < 0) {
            if (errno == EINTR) {
                continue;
            }
            if (errno == EAGAIN || errno == EWOULDBLOCK) {
                struct pollfd p;
                p.fd = port_fd;
                p.events = POLLOUT;
                p.revents = 0;
                (void)poll(&p, 1, 10);
                continue;
            }
            return errno == EIO ? WFW_HAL_CLOSED : WFW_HAL_ERROR;
        }
        done += (size_t)n;
    }
    return 0;
}

uint64_t wfw_hal_tick_us(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (uint64_t)ts.tv_sec * 1000000u + (uint64_t)ts.tv_nsec / 1000u;
}

int wfw_hal_stop_requested(void)
{
    return stop_flag != 0;
}

static speed_t baud_constant(long baud, int *known)
{
    *known = 1;
    switch (baud) {
    case 9600: return B9600;
    case 19200: return B19200;
    case 38400: return B38400;
    case 57600: return B57600;
    case 115200: return B115200;
    case 230400: return B230400;
#ifdef B460800
    case 460800: return B460800;
#endif
#ifdef B921600
    case 921600: return B921600;
#endif
#ifdef B3000000
    case 3000000: return B3000000;
#endif
    default:
        *known = 0;
        return B115200;
    }
}

/* Raw 8N1, no flow control, no echo, no line discipline (what cfmakeraw does). */
static int baud_unknown = 0;

static int configure_port(int fd, long baud, const char *path)
{
    struct termios t;
    int known;
    speed_t sp;
    if (tcgetattr(fd, &t) != 0) {
        fprintf(stderr, "wiprig-fw-c: %s: tcgetattr: %s\n", path, strerror(errno));
        return -1;
    }
    t.c_iflag &= (tcflag_t) ~(IGNBRK | BRKINT | PARMRK | ISTRIP | INLCR | IGNCR | ICRNL | IXON |
                              IXOFF | IXANY | INPCK);
    t.c_oflag &= (tcflag_t)~OPOST;
    t.c_lflag &= (tcflag_t) ~(ECHO | ECHONL | ICANON | ISIG | IEXTEN);
    t.c_cflag &= (tcflag_t) ~(CSIZE | PARENB | CSTOPB);
    t.c_cflag |= (tcflag_t)(CS8 | CREAD | CLOCAL);
    t.c_cc[VMIN] = 1;
    t.c_cc[VTIME] = 0;
    sp = baud_constant(baud, &known);
    if (known) {
        /* A PTY accepts and ignores the rate; a UART that cannot do it fails below. */
        (void)cfsetispeed(&t, sp);
        (void)cfsetospeed(&t, sp);
    } else {
        baud_unknown = 1; /* reported after the "listening" line, which must come first */
    }
    if (tcsetattr(fd, TCSANOW, &t) != 0) {
        fprintf(stderr, "wiprig-fw-c: %s: tcsetattr: %s\n", path, strerror(errno));
        return -1;
    }
    return 0;
}

static void usage(void)
{
    fprintf(stderr, "usage: wiprig-fw-c --port PATH [--baud N]\n"
                    "  fixed-point C99 firmware of the wiprig balancing controller\n");
}

int main(int argc, char **argv)
{
    static wfw_session session;
    wfw_settings defaults;
    wfw_loop_summary sum;
    const char *path = NULL;
    long baud = 460800;
    int i;
    for (i = 1; i < argc; i++) {
        if (strcmp(argv[i], "--port") == 0 && i + 1 < argc) {
            path = argv[++i];
        } else if (strncmp(argv[i], "--port=", 7) == 0) {
            path = argv[i] + 7;
        } else if (strcmp(argv[i], "--baud") == 0 && i + 1 < argc) {
            char *end;
            baud = strtol(argv[++i], &end, 10);
            if (*end != '\0' || baud <= 0) {
                fprintf(stderr, "wiprig-fw-c: error: bad --baud %s\n", argv[i]);
                return 2;
            }
        } else if (strcmp(argv[i], "--help") == 0 || strcmp(argv[i], "-h") == 0) {
            usage();
            return 0;
        } else if (strcmp(argv[i], "--version") == 0) {
            printf("wiprig-fw-c %u.%u.%u (gains %s)\n", WFW_FIRMWARE_MAJOR, WFW_FIRMWARE_MINOR,
                   WFW_FIRMWARE_PATCH, WFW_GAINS_HEADER_PATH);
            return 0;
        } else {
            fprintf(stderr, "wiprig-fw-c: error: unexpected argument %s\n", argv[i]);
            usage();
            return 2;
        }
    }
    if (path == NULL) {
        fprintf(stderr, "wiprig-fw-c: error: --port PATH is required\n");
        usage();
        return 2;
    }
    port_fd = open(path, O_RDWR | O_NOCTTY | O_NONBLOCK);
    if (port_fd < 0) {
        fprintf(stderr, "wiprig-fw-c: error: cannot open serial port %s: %s\n", path,
                strerror(errno));
        return 2;
    }
    if (isatty(port_fd) && configure_port(port_fd, baud, path) != 0) {
        close(port_fd);
        return 2;
    }
    signal(SIGINT, on_signal);
    signal(SIGTERM, on_signal);
    signal(SIGPIPE, SIG_IGN);
    wfw_default_settings(&defaults);
    wfw_session_init(&session, &defaults);
    fprintf(stderr, "wiprig-fw-c: listening on %s at %ld baud (gains %s)\n", path, baud,
            WFW_GAINS_HEADER_PATH);
    if (baud_unknown) {
        fprintf(stderr,
                "wiprig-fw-c: note: baud %ld has no termios constant here; rate left as is "
                "(fine on a PTY; on a UART set it with the adapter's tools)\n",
                baud);
    }
    fflush(stderr);
    wfw_loop_run(&session, &sum);
    fprintf(stderr,
            "wiprig-fw-c: %s; %lu frames in, %lu out, %lu decode errors\n",
            sum.end == WFW_END_PORT_CLOSED ? "PortClosed"
                                           : (sum.end == WFW_END_STOPPED ? "Shutdown" : "Error"),
            (unsigned long)sum.frames_in, (unsigned long)sum.frames_out,
            (unsigned long)wp_stats_errors(&sum.decoder));
    close(port_fd);
    if (sum.end == WFW_END_ERROR) {
        fprintf(stderr, "wiprig-fw-c: error: serial I/O on %s failed\n", path);
        return 2;
    }
    return 0;
}
