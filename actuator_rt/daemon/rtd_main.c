/* piezoturn-rtd: the real-time daemon.  The C core's tick at a fixed rate behind the host link.
 *
 * Two threads: the real-time thread (SCHED_FIFO when permitted) sleeps to absolute
 * CLOCK_MONOTONIC deadlines and runs one tick per period (rtd_loop_tick); the I/O thread (main)
 * moves bytes between the serial port and the link session, reads the backend's control
 * channel and answers reports.  Usage: piezoturn-rtd --help; docs/daemon.md.
 */
#define _XOPEN_SOURCE 700

#include <errno.h>
#include <fcntl.h>
#include <poll.h>
#include <pthread.h>
#include <sched.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <termios.h>
#include <unistd.h>

#include "rtd_backend.h"
#include "rtd_clock.h"
#include "rtd_session.h"

#define RTD_VERSION "0.1.0"

typedef struct {
    const char *port;        /* device path, "pty" or "none" */
    long baud;
    const char *backend;
    double rate_hz;
    int priority;
    int cpu;
    int mlock;
    int require_rt;
    double stall_fault_us;
    const char *control;     /* "-" stdin, a path, or "none" */
    int parent_watch;
    double duration_s;
    int verbose;
    const char *replay;      /* --replay: the recorded world of a dry run (sim backend) */
    const char *replay_out;  /* --replay-out: what the tick made of it, written at exit */
} options;

static options opt;
static rtd_shared shared;
static rtd_loop loop;
static rtd_session session;
static rtd_backend backend;
static rtd_rt_status rtst;
static volatile sig_atomic_t sig_quit, sig_report;
static int rt_ready;

static void usage(FILE *f)
{
    fprintf(f,
"usage: piezoturn-rtd [options]\n"
"\n"
"The piezoturn real-time daemon: the C core's tick (phase tracker, schedule player,\n"
"supervisor, controller) at a fixed rate, driven by the host over the serial link of\n"
"docs/protocol.md.  Goes to the safe state (hold, then retract) on any fault, when the host\n"
"falls silent, and before it exits.\n"
"\n"
"  --port PATH|pty|none   serial device or pty path the host talks on; 'pty' creates one and\n"
"                         prints its path; 'none' runs without a link (latency tests)\n"
"  --baud N               bits per second on a serial device (default 115200)\n"
"  --backend sim          I/O backend (default sim: plant and encoder in process)\n"
"  --rate-hz F            tick rate, Hz (default 5000, at most 20000)\n"
"  --priority N           SCHED_FIFO priority 1..99 (default 80; 0 = do not ask)\n"
"  --cpu N                pin the real-time thread to CPU N\n"
"  --no-mlock             do not lock memory\n"
"  --require-rt           exit (status 3) instead of running degraded without SCHED_FIFO\n"
"                         and locked memory\n"
"  --stall-fault-us U     a tick starting more than U us late latches deadline_overrun\n"
"                         (default: 2000 for hardware backends; 0 = never, the default of\n"
"                         the sim backend, whose simulated clock catches up after a stall)\n"
"  --control -|PATH|none  control channel of the backend and the daemon (default -: stdin);\n"
"                         one command a line, JSON answers on stdout\n"
"  --parent-watch         end of the control channel = the parent is gone: go safe, exit\n"
"  --duration-s S         run S seconds, go safe, print the latency report, exit\n"
"  --replay FILE          sim backend: the recorded world of a dry run (encoder, index, sync\n"
"                         index, Z, force on the tool; docs/daemon.md) instead of the spindle\n"
"                         and the CNC; every configuration restarts it at its first tick\n"
"  --replay-out FILE      with --replay: write the tick's command, done and fault of every\n"
"                         record played at exit\n"
"  --verbose              log link events on stderr\n"
"  --version, --help\n"
"\n"
"Control commands: latency | status | timing | quit | speed_rpm X | accel_rpm_per_s X |\n"
"  sync N | estop 0|1 | sensor_fault 0|1 | force_n X | drop_index 0|1 | sim_state |\n"
"  replay\n"
"  (timing and the backend's commands also come over the link: message `control`)\n"
"\n"
"Example: piezoturn-rtd --port none --duration-s 5 --rate-hz 20000\n");
}

static int parse_args(int argc, char **argv)
{
    int i;
    opt.port = "pty";
    opt.baud = 115200;
    opt.backend = "sim";
    opt.rate_hz = 5000.0;
    opt.priority = 80;
    opt.cpu = -1;
    opt.mlock = 1;
    opt.stall_fault_us = -1.0;  /* the backend's default (rtd_backend.h) */
    opt.control = "-";
    for (i = 1; i < argc; i++) {
        const char *a = argv[i];
        const char *v = i + 1 < argc ? argv[i + 1] : NULL;
        char *end = NULL;
#define NEED_VALUE() do { if (v == NULL) { fprintf(stderr, "piezoturn-rtd: %s needs a value\n", a); return 2; } i++; } while (0)
        if (strcmp(a, "--help") == 0 || strcmp(a, "-h") == 0) {
            usage(stdout);
            exit(0);
        } else if (strcmp(a, "--version") == 0) {
            printf("piezoturn-rtd %s (link dictionary %u, crc %08lx)\n", RTD_VERSION,
                   LINK_DICT_VERSION, (unsigned long)LINK_DICT_CRC32);
            exit(0);
        } else if (strcmp(a, "--port") == 0) {
            NEED_VALUE();
            opt.port = v;
        } else if (strcmp(a, "--baud") == 0) {
            NEED_VALUE();
            opt.baud = strtol(v, &end, 10);
        } else if (strcmp(a, "--backend") == 0) {
            NEED_VALUE();
            opt.backend = v;
        } else if (strcmp(a, "--rate-hz") == 0) {
            NEED_VALUE();
            opt.rate_hz = strtod(v, &end);
        } else if (strcmp(a, "--priority") == 0) {
            NEED_VALUE();
            opt.priority = (int)strtol(v, &end, 10);
        } else if (strcmp(a, "--cpu") == 0) {
            NEED_VALUE();
            opt.cpu = (int)strtol(v, &end, 10);
        } else if (strcmp(a, "--no-mlock") == 0) {
            opt.mlock = 0;
        } else if (strcmp(a, "--require-rt") == 0) {
            opt.require_rt = 1;
        } else if (strcmp(a, "--stall-fault-us") == 0) {
            NEED_VALUE();
            opt.stall_fault_us = strtod(v, &end);
        } else if (strcmp(a, "--control") == 0) {
            NEED_VALUE();
            opt.control = v;
        } else if (strcmp(a, "--parent-watch") == 0) {
            opt.parent_watch = 1;
        } else if (strcmp(a, "--duration-s") == 0) {
            NEED_VALUE();
            opt.duration_s = strtod(v, &end);
        } else if (strcmp(a, "--verbose") == 0) {
            opt.verbose = 1;
        } else if (strcmp(a, "--replay") == 0) {
            NEED_VALUE();
            opt.replay = v;
        } else if (strcmp(a, "--replay-out") == 0) {
            NEED_VALUE();
            opt.replay_out = v;
        } else {
            fprintf(stderr, "piezoturn-rtd: unknown option %s (see --help)\n", a);
            return 2;
        }
        if (end != NULL && (*end != '\0' || end == v)) {
            fprintf(stderr, "piezoturn-rtd: %s: not a number: %s\n", a, v);
            return 2;
        }
#undef NEED_VALUE
    }
    if (!(opt.rate_hz >= 1.0 && opt.rate_hz <= 20000.0)) {
        fprintf(stderr, "piezoturn-rtd: --rate-hz must be 1..20000, got %g\n", opt.rate_hz);
        return 2;
    }
    if (opt.priority < 0 || opt.priority > 99) {
        fprintf(stderr, "piezoturn-rtd: --priority must be 0..99, got %d\n", opt.priority);
        return 2;
    }
    if (!(opt.stall_fault_us >= 0.0 || opt.stall_fault_us == -1.0) || !(opt.duration_s >= 0.0)) {
        fprintf(stderr, "piezoturn-rtd: --stall-fault-us and --duration-s must be >= 0\n");
        return 2;
    }
    if (strcmp(opt.backend, "sim") != 0) {
        fprintf(stderr, "piezoturn-rtd: unknown backend %s (this build has: sim)\n", opt.backend);
        return 2;
    }
    if (opt.replay_out != NULL && opt.replay == NULL) {
        fprintf(stderr, "piezoturn-rtd: --replay-out needs --replay FILE\n");
        return 2;
    }
    return 0;
}

static uint32_t now_ms(void)
{
    return (uint32_t)(uint64_t)(rtd_now_ns() / 1000000LL);
}

static speed_t baud_code(long baud)
{
    switch (baud) {
    case 9600: return B9600;
    case 19200: return B19200;
    case 38400: return B38400;
    case 57600: return B57600;
    case 230400: return B230400;
    case 460800: return B460800;
    case 921600: return B921600;
    default: return B115200;
    }
}

static void set_raw(int fd, long baud)
{
    struct termios t;
    if (tcgetattr(fd, &t) != 0) {
        return;  /* not a terminal (a socket or a file): nothing to set */
    }
    t.c_iflag &= ~(tcflag_t)(IGNBRK | BRKINT | PARMRK | ISTRIP | INLCR | IGNCR | ICRNL | IXON
                             | IXOFF);
    t.c_oflag &= ~(tcflag_t)OPOST;
    t.c_lflag &= ~(tcflag_t)(ECHO | ECHONL | ICANON | ISIG | IEXTEN);
    t.c_cflag &= ~(tcflag_t)(CSIZE | PARENB | CSTOPB);
    t.c_cflag |= (tcflag_t)(CS8 | CREAD | CLOCAL);
    t.c_cc[VMIN] = 0;
    t.c_cc[VTIME] = 0;
    cfsetispeed(&t, baud_code(baud));
    cfsetospeed(&t, baud_code(baud));
    tcsetattr(fd, TCSANOW, &t);
}

static int open_port(const char *spec, char *name, size_t cap)
{
    int fd;
    if (strcmp(spec, "none") == 0) {
        snprintf(name, cap, "none");
        return -1;
    }
    if (strcmp(spec, "pty") == 0) {
        fd = posix_openpt(O_RDWR | O_NOCTTY);
        if (fd < 0 || grantpt(fd) != 0 || unlockpt(fd) != 0) {
            fprintf(stderr, "piezoturn-rtd: cannot create a pty: %s\n", strerror(errno));
            exit(2);
        }
        snprintf(name, cap, "%s", ptsname(fd));
        {
            /* The slave's line discipline must be raw before the host writes. */
            int sl = open(name, O_RDWR | O_NOCTTY);
            if (sl >= 0) {
                set_raw(sl, opt.baud);
                close(sl);
            }
        }
    } else {
        fd = open(spec, O_RDWR | O_NOCTTY | O_NONBLOCK);
        if (fd < 0) {
            fprintf(stderr, "piezoturn-rtd: cannot open the port %s: %s (a wrong device name, "
                            "the adapter unplugged, or no permission to the device)\n",
                    spec, strerror(errno));
            exit(2);
        }
        snprintf(name, cap, "%s", spec);
        set_raw(fd, opt.baud);
    }
    fcntl(fd, F_SETFL, fcntl(fd, F_GETFL) | O_NONBLOCK);
    return fd;
}

static void on_signal(int sig)
{
    if (sig == SIGUSR1) {
        sig_report = 1;
    } else {
        sig_quit = 1;
    }
}

static const char *mode_name(void)
{
    return rtd_rt_degraded(&rtst) ? "degraded" : "realtime";
}

/* A wake-up later than this is a stall in the reports (the stall fault's threshold, if any). */
#define RTD_STALL_REPORT_US 2000.0

static int64_t stall_report_ns(void)
{
    return loop.stall_fault_ns > 0 ? loop.stall_fault_ns
                                   : (int64_t)(RTD_STALL_REPORT_US * 1000.0);
}

static void print_latency(FILE *f, const rtd_hist *h, const char *event)
{
    uint32_t i;
    int first = 1;
    fprintf(f,
            "{\"event\": \"%s\", \"rate_hz\": %.6g, \"period_us\": %.3f, \"ticks\": %llu, "
            "\"overruns\": %llu, \"missed_ticks\": %llu, \"min_us\": %.3f, \"mean_us\": %.3f, "
            "\"p50_us\": %.0f, \"p99_us\": %.0f, \"p999_us\": %.0f, \"max_us\": %.3f, "
            "\"max_work_us\": %.3f, \"mode\": \"%s\", \"sched_fifo\": %s, \"priority\": %d, "
            "\"mlock\": %s, \"cpu\": %d, \"clock\": \"%s\", \"stall_threshold_us\": %.0f, "
            "\"stalls\": %llu, \"caught_up_ticks\": %llu, \"stall_fault\": %s, "
            "\"histogram_us\": [",
            event, opt.rate_hz, 1.0e6 / opt.rate_hz, (unsigned long long)h->count,
            (unsigned long long)h->overruns, (unsigned long long)h->missed_ticks,
            h->count ? (double)h->min_ns / 1000.0 : 0.0, rtd_hist_mean_us(h),
            rtd_hist_percentile_us(h, 0.50), rtd_hist_percentile_us(h, 0.99),
            rtd_hist_percentile_us(h, 0.999), h->count ? (double)h->max_ns / 1000.0 : 0.0,
            (double)h->max_work_ns / 1000.0, mode_name(), rtst.fifo ? "true" : "false",
            rtst.priority, rtst.locked ? "true" : "false", rtst.cpu,
            backend.simulated_clock ? "simulated" : "wall", (double)stall_report_ns() / 1000.0,
            (unsigned long long)h->stalls, (unsigned long long)h->caught_up_ticks,
            loop.stall_fault_ns > 0 ? "true" : "false");
    for (i = 0; i < RTD_HIST_BINS; i++) {
        if (h->bins[i]) {
            fprintf(f, "%s[%u, %u]", first ? "" : ", ", i, h->bins[i]);
            first = 0;
        }
    }
    fprintf(f, "]}\n");
    fflush(f);
}

/* A copy of the loop's histogram, taken by the loop at a tick boundary. */
static int get_hist(rtd_hist *out)
{
    uint32_t seq;
    int tries;
    struct timespec pause = {0, 500000L};
    pthread_mutex_lock(&shared.lock);
    seq = shared.hist_seq;
    shared.hist_request = 1;
    pthread_mutex_unlock(&shared.lock);
    for (tries = 0; tries < 2000; tries++) {
        nanosleep(&pause, NULL);
        pthread_mutex_lock(&shared.lock);
        if (shared.hist_seq != seq) {
            memcpy(out, &shared.hist_copy, sizeof(*out));
            pthread_mutex_unlock(&shared.lock);
            return 0;
        }
        pthread_mutex_unlock(&shared.lock);
    }
    return -1;
}

static void print_status(FILE *f)
{
    rtd_snapshot sn;
    pthread_mutex_lock(&shared.lock);
    sn = shared.snap;
    pthread_mutex_unlock(&shared.lock);
    fprintf(f,
            "{\"event\": \"status\", \"state\": %d, \"tick\": %llu, \"configured\": %d, "
            "\"fault\": \"%s\", \"safe_state\": %d, \"done\": %d, \"op_index\": %u, "
            "\"n_ops\": %u, \"homed\": %d, \"setpoint_um\": %.6g, \"sensor_um\": %.6g, "
            "\"amp_cmd_v\": %.6g, \"speed_rps\": %.6g, \"overruns\": %llu, \"missed_ticks\": %llu, "
            "\"stalls\": %llu, \"caught_up_ticks\": %llu, \"max_latency_us\": %.1f, "
            "\"link_up\": %d}\n",
            rtd_session_state(&session), (unsigned long long)sn.tick, sn.configured,
            sn.configured ? pt_rt_fault_name(sn.fault) : "none", sn.safe_state, sn.done,
            sn.op_index, sn.n_ops, sn.homed, sn.setpoint_um, sn.sensor_um, sn.amp_cmd_v,
            sn.speed_rps, (unsigned long long)sn.overruns, (unsigned long long)sn.missed_ticks,
            (unsigned long long)sn.stalls, (unsigned long long)sn.caught_up_ticks,
            sn.max_latency_ns > 0 ? (double)sn.max_latency_ns / 1000.0 : 0.0,
            session.link.state == LINK_UP);
    fflush(f);
}

static int quitting;
static int io_priority;

/* The I/O thread (this one) reads the host's frames, and the loop measures host silence from
 * what it read: starved on a loaded machine it would let the loop see a silent host that was
 * talking all along (and go safe for nothing).  When the real-time thread got SCHED_FIFO, the
 * I/O thread runs SCHED_FIFO too, 10 below it (it sleeps in poll() between frames); returns
 * its priority, 0 when it stays an ordinary thread. */
static int io_thread_priority(void)
{
    struct sched_param sp;
    if (!rtst.fifo) {
        return 0;
    }
    memset(&sp, 0, sizeof(sp));
    sp.sched_priority = rtst.priority > 10 ? rtst.priority - 10 : 1;
    return pthread_setschedparam(pthread_self(), SCHED_FIFO, &sp) == 0 ? sp.sched_priority : 0;
}

/* The loop's timing so far in a line short enough for the link (no histogram). */
static void timing_line(char *reply, size_t cap)
{
    rtd_snapshot sn;
    pthread_mutex_lock(&shared.lock);
    sn = shared.snap;
    pthread_mutex_unlock(&shared.lock);
    snprintf(reply, cap,
             "{\"event\": \"timing\", \"clock\": \"%s\", \"mode\": \"%s\", \"tick\": %llu, "
             "\"overruns\": %llu, \"missed_ticks\": %llu, \"stalls\": %llu, "
             "\"caught_up_ticks\": %llu, \"max_latency_us\": %.1f, \"stall_fault\": %s}",
             backend.simulated_clock ? "simulated" : "wall", mode_name(),
             (unsigned long long)sn.tick, (unsigned long long)sn.overruns,
             (unsigned long long)sn.missed_ticks, (unsigned long long)sn.stalls,
             (unsigned long long)sn.caught_up_ticks,
             sn.max_latency_ns > 0 ? (double)sn.max_latency_ns / 1000.0 : 0.0,
             loop.stall_fault_ns > 0 ? "true" : "false");
}

/* A command for the backend (or `timing`), from the control channel or over the link.  The
 * answer carries the loop's tick when the command was given: a tick at least 2 later has seen
 * it (the host uses this to tell which telemetry already reflects a new sync index). */
static int daemon_control(void *ctx, const char *line, char *reply, size_t cap)
{
    unsigned long long tick;
    size_t len;
    int rc;
    (void)ctx;
    if (strcmp(line, "timing") == 0) {
        timing_line(reply, cap);
        return 0;
    }
    pthread_mutex_lock(&shared.lock);
    tick = (unsigned long long)shared.snap.tick;
    pthread_mutex_unlock(&shared.lock);
    rc = backend.control(&backend, line, reply, cap);
    len = strlen(reply);
    if (len > 0 && reply[len - 1] == '}' && len + 32 < cap) {
        snprintf(reply + len - 1, cap - (len - 1), ", \"tick\": %llu}", tick);
    }
    return rc;
}

static void control_line(char *line)
{
    char reply[512];
    size_t n = strlen(line);
    while (n > 0 && (line[n - 1] == '\n' || line[n - 1] == '\r' || line[n - 1] == ' ')) {
        line[--n] = '\0';
    }
    if (n == 0) {
        return;
    }
    if (strcmp(line, "latency") == 0) {
        rtd_hist h;
        if (get_hist(&h) == 0) {
            print_latency(stdout, &h, "latency");
        }
    } else if (strcmp(line, "status") == 0) {
        print_status(stdout);
    } else if (strcmp(line, "quit") == 0) {
        quitting = 1;
    } else {
        (void)daemon_control(NULL, line, reply, sizeof(reply));
        printf("%s\n", reply);
        fflush(stdout);
    }
}

/* Hardware clock: one tick per wake-up; deadlines already past are skipped (the machine did
 * not wait), and the lateness goes to the tick (deadline_overrun beyond --stall-fault-us). */
static void run_wall_clock(rtd_clock *clk, int64_t wake, int64_t lat, int64_t *late_extra)
{
    const int64_t period_ns = clk->period_ns;
    int64_t end, work, next_before;
    int overrun;
    uint64_t skipped;
    rtd_loop_tick(&loop, wake, lat > *late_extra ? lat : *late_extra);
    end = rtd_now_ns();
    work = end - wake;
    if (work > loop.hist.max_work_ns) {
        loop.hist.max_work_ns = work;
    }
    next_before = clk->next_ns + period_ns;
    skipped = rtd_clock_advance(clk, end, &overrun);
    *late_extra = overrun ? end - next_before : 0;
    if (overrun) {
        loop.hist.overruns++;
        loop.hist.missed_ticks += skipped;
    }
}

/* Simulated clock: every deadline gets its tick, however late; those that passed while the
 * thread was kept from running are run now, back to back (at most a second of them), each at
 * its own deadline, so the simulated world keeps pace with the wall clock the host and the CNC
 * follow and never sees the stall. */
static void run_simulated_clock(rtd_clock *clk, int64_t wake)
{
    uint64_t skipped, k;
    uint64_t due = rtd_clock_catch_up(clk, wake, (uint64_t)opt.rate_hz, &skipped);
    int64_t end;
    loop.hist.missed_ticks += skipped;
    for (k = 0; k < due; k++) {
        int64_t deadline = clk->next_ns;
        rtd_loop_tick(&loop, deadline, rtd_now_ns() - deadline);
        clk->next_ns += clk->period_ns;
    }
    loop.hist.caught_up_ticks += due - 1u;
    end = rtd_now_ns();
    if (end - wake > loop.hist.max_work_ns) {
        loop.hist.max_work_ns = end - wake;
    }
    if (end > clk->next_ns) {
        loop.hist.overruns++;     /* the next deadline passed during the work: caught up next */
    }
}

static void *rt_thread(void *arg)
{
    rtd_clock clk;
    const int64_t period_ns = (int64_t)(1.0e9 / opt.rate_hz + 0.5);
    int64_t late_extra = 0;
    (void)arg;
    rtd_rt_setup_thread(&rtst, opt.priority, opt.cpu);
    __atomic_store_n(&rt_ready, 1, __ATOMIC_RELEASE);
    rtd_clock_start(&clk, period_ns);
    while (!__atomic_load_n(&shared.quit, __ATOMIC_RELAXED)) {
        int64_t lat = rtd_clock_wait(&clk);
        int64_t wake = clk.next_ns + lat;
        rtd_hist_add(&loop.hist, lat);
        if (lat > stall_report_ns()) {
            loop.hist.stalls++;
        }
        if (backend.simulated_clock) {
            run_simulated_clock(&clk, wake);
        } else {
            run_wall_clock(&clk, wake, lat, &late_extra);
        }
    }
    return NULL;
}

int main(int argc, char **argv)
{
    char port_name[256];
    int port_fd, ctl_fd = -1, rc;
    pthread_t th;
    pthread_attr_t attr;
    struct sigaction sa;
    static uint8_t tx[65536];
    size_t txlen = 0;
    static char ctl_buf[4096];
    size_t ctl_len = 0;
    int64_t start_ns, port_quiet_until = 0, quit_started = 0;
    int64_t period_ns;
    int exit_status = 0;

    rc = parse_args(argc, argv);
    if (rc != 0) {
        return rc;
    }
    period_ns = (int64_t)(1.0e9 / opt.rate_hz + 0.5);

    memset(&sa, 0, sizeof(sa));
    sa.sa_handler = on_signal;
    sigemptyset(&sa.sa_mask);
    sigaction(SIGINT, &sa, NULL);
    sigaction(SIGTERM, &sa, NULL);
    sigaction(SIGHUP, &sa, NULL);
    sigaction(SIGUSR1, &sa, NULL);
    signal(SIGPIPE, SIG_IGN);

    port_fd = open_port(opt.port, port_name, sizeof(port_name));
    if (strcmp(opt.control, "-") == 0) {
        ctl_fd = STDIN_FILENO;
    } else if (strcmp(opt.control, "none") != 0) {
        ctl_fd = open(opt.control, O_RDONLY | O_NONBLOCK);
        if (ctl_fd < 0) {
            fprintf(stderr, "piezoturn-rtd: cannot open the control channel %s: %s\n",
                    opt.control, strerror(errno));
            return 2;
        }
    }

    rtd_backend_sim_open(&backend);
    if (opt.replay != NULL) {
        char err[160];
        if (rtd_backend_sim_replay(&backend, opt.replay, err, sizeof(err)) != 0) {
            fprintf(stderr, "piezoturn-rtd: --replay %s: %s\n", opt.replay, err);
            return 2;
        }
        if (opt.replay_out != NULL) {
            /* the output is written at exit: a path it cannot be written to is said now */
            FILE *out = fopen(opt.replay_out, "wb");
            if (out == NULL) {
                fprintf(stderr, "piezoturn-rtd: --replay-out %s: cannot write: %s\n",
                        opt.replay_out, strerror(errno));
                return 2;
            }
            fclose(out);
        }
    }
    if (opt.stall_fault_us < 0.0) {
        /* a late tick is a wrong cut on a machine, nothing at all for a simulated plant */
        opt.stall_fault_us = backend.simulated_clock ? 0.0 : 2000.0;
    }
    rtd_shared_init(&shared);
    rtd_loop_init(&loop, &shared, &backend, period_ns,
                  (int64_t)(opt.stall_fault_us * 1000.0 + 0.5));
    rtd_session_init(&session, &shared, &backend, period_ns, now_ms());
    session.verbose = opt.verbose;
    session.control = daemon_control;

    if (opt.mlock) {
        rtd_rt_lock_memory(&rtst);
    } else {
        snprintf(rtst.lock_error, sizeof(rtst.lock_error), "not requested (--no-mlock)");
    }
    pthread_attr_init(&attr);
    pthread_attr_setstacksize(&attr, 512u * 1024u);
    if (pthread_create(&th, &attr, rt_thread, NULL) != 0) {
        fprintf(stderr, "piezoturn-rtd: cannot start the real-time thread: %s\n", strerror(errno));
        return 2;
    }
    while (!__atomic_load_n(&rt_ready, __ATOMIC_ACQUIRE)) {
        struct timespec ts = {0, 1000000L};
        nanosleep(&ts, NULL);
    }
    io_priority = io_thread_priority();
    if (rtd_rt_degraded(&rtst)) {
        fprintf(stderr,
                "piezoturn-rtd: WARNING: running in DEGRADED mode (no real-time guarantee): "
                "SCHED_FIFO %s (%s), memory lock %s (%s). Tick latency then depends on the "
                "load of the machine; see docs/daemon.md, 'Real-time permissions'.\n",
                rtst.fifo ? "granted" : "refused", rtst.fifo ? "ok" : rtst.fifo_error,
                rtst.locked ? "granted" : "refused", rtst.locked ? "ok" : rtst.lock_error);
        if (opt.require_rt) {
            fprintf(stderr, "piezoturn-rtd: --require-rt given: exiting\n");
            __atomic_store_n(&shared.quit, 1, __ATOMIC_RELAXED);
            pthread_join(th, NULL);
            return 3;
        }
    }
    printf("{\"event\": \"ready\", \"version\": \"%s\", \"port\": \"%s\", \"backend\": \"%s\", "
           "\"rate_hz\": %.6g, \"mode\": \"%s\", \"sched_fifo\": %s, \"priority\": %d, "
           "\"mlock\": %s, \"fifo_error\": \"%s\", \"lock_error\": \"%s\", "
           "\"io_priority\": %d, \"pid\": %ld}\n",
           RTD_VERSION, port_name, backend.name, opt.rate_hz, mode_name(),
           rtst.fifo ? "true" : "false", rtst.priority, rtst.locked ? "true" : "false",
           rtst.fifo_error, rtst.lock_error, io_priority, (long)getpid());
    fflush(stdout);

    start_ns = rtd_now_ns();
    for (;;) {
        struct pollfd fds[2];
        int nfds = 0, pi = -1, ci = -1;
        int64_t t_ns = rtd_now_ns();
        uint32_t t_ms;
        if (port_fd >= 0 && t_ns >= port_quiet_until) {
            fds[nfds].fd = port_fd;
            fds[nfds].events = (short)(POLLIN | (txlen ? POLLOUT : 0));
            fds[nfds].revents = 0;
            pi = nfds++;
        }
        if (ctl_fd >= 0) {
            fds[nfds].fd = ctl_fd;
            fds[nfds].events = POLLIN;
            fds[nfds].revents = 0;
            ci = nfds++;
        }
        poll(fds, (nfds_t)nfds, 2);
        t_ms = now_ms();
        if (pi >= 0 && !(fds[pi].revents & (POLLIN | POLLHUP | POLLERR))) {
            link_note_idle(&session.link, t_ms);   /* the inter-byte gap counts from here */
        }
        if (pi >= 0 && (fds[pi].revents & (POLLIN | POLLHUP | POLLERR))) {
            uint8_t buf[4096];
            ssize_t n = read(port_fd, buf, sizeof(buf));
            if (n > 0) {
                rtd_session_input(&session, buf, (size_t)n, t_ms);
            } else if (n == 0 || (errno != EAGAIN && errno != EINTR)) {
                /* the other side of the line is gone for now: look again in 50 ms */
                port_quiet_until = rtd_now_ns() + 50000000LL;
                txlen = 0;
            }
        }
        if (ci >= 0 && (fds[ci].revents & (POLLIN | POLLHUP | POLLERR))) {
            ssize_t n = read(ctl_fd, ctl_buf + ctl_len, sizeof(ctl_buf) - 1u - ctl_len);
            if (n > 0) {
                char *nl;
                ctl_len += (size_t)n;
                ctl_buf[ctl_len] = '\0';
                while ((nl = strchr(ctl_buf, '\n')) != NULL) {
                    *nl = '\0';
                    control_line(ctl_buf);
                    memmove(ctl_buf, nl + 1, ctl_len - (size_t)(nl + 1 - ctl_buf) + 1u);
                    ctl_len -= (size_t)(nl + 1 - ctl_buf);
                }
                if (ctl_len == sizeof(ctl_buf) - 1u) {
                    ctl_len = 0;  /* an endless line: dropped */
                }
            } else if (n == 0 || (errno != EAGAIN && errno != EINTR)) {
                if (ctl_fd != STDIN_FILENO) {
                    close(ctl_fd);
                }
                ctl_fd = -1;
                if (opt.parent_watch) {
                    fprintf(stderr, "piezoturn-rtd: the control channel closed (the parent "
                                    "is gone): going to the safe state and exiting\n");
                    quitting = 1;
                }
            }
        }
        if (port_fd >= 0) {
            rtd_session_poll(&session, t_ms);
            while (sizeof(tx) - txlen >= 8u * LINK_MAX_FRAME) {
                size_t n = rtd_session_output(&session, tx + txlen, sizeof(tx) - txlen, t_ms);
                if (n == 0u) {
                    break;
                }
                txlen += n;
            }
            if (txlen > 0u && t_ns >= port_quiet_until) {
                ssize_t w = write(port_fd, tx, txlen);
                if (w > 0) {
                    memmove(tx, tx + w, txlen - (size_t)w);
                    txlen -= (size_t)w;
                } else if (w < 0 && errno != EAGAIN && errno != EINTR) {
                    txlen = 0;
                }
            }
        }
        if (sig_report) {
            rtd_hist h;
            sig_report = 0;
            if (get_hist(&h) == 0) {
                print_latency(stderr, &h, "latency");
            }
        }
        if (sig_quit) {
            quitting = 1;
        }
        if (opt.duration_s > 0.0 && (double)(rtd_now_ns() - start_ns) * 1e-9 >= opt.duration_s) {
            quitting = 1;
        }
        if (quitting) {
            /* Never exit with the tool pushed in: abort into the safe state, wait for the
             * retract to finish, then stop the loop. */
            rtd_snapshot sn;
            pthread_mutex_lock(&shared.lock);
            shared.abort_latched = 1;
            sn = shared.snap;
            pthread_mutex_unlock(&shared.lock);
            if (quit_started == 0) {
                quit_started = rtd_now_ns();
            }
            if (!sn.configured || sn.safe_state == PT_SAFE_SAFE
                || rtd_now_ns() - quit_started > 30000000000LL) {
                if (sn.configured && sn.safe_state != PT_SAFE_SAFE) {
                    fprintf(stderr, "piezoturn-rtd: WARNING: the safe state was not reached "
                                    "within 30 s; exiting with the last command held\n");
                }
                break;
            }
        }
    }
    {
        rtd_hist h;
        int have = get_hist(&h) == 0;
        __atomic_store_n(&shared.quit, 1, __ATOMIC_RELAXED);
        pthread_join(th, NULL);
        if (!have) {
            memcpy(&h, &loop.hist, sizeof(h));
        }
        if (opt.replay_out != NULL) {
            char err[160];
            if (rtd_backend_sim_replay_save(&backend, opt.replay_out, err, sizeof(err)) != 0) {
                fprintf(stderr, "piezoturn-rtd: --replay-out %s: %s\n", opt.replay_out, err);
                exit_status = 2;
            }
        }
        backend.close(&backend);
        /* what the tool was left at: the daemon only exits in the safe state */
        printf("{\"event\": \"final\", \"configured\": %d, \"safe_state\": %d, "
               "\"fault\": \"%s\", \"setpoint_um\": %.6g, \"amp_cmd_v\": %.6g, "
               "\"tick\": %llu}\n",
               shared.snap.configured, shared.snap.safe_state,
               shared.snap.configured ? pt_rt_fault_name(shared.snap.fault) : "none",
               shared.snap.setpoint_um, shared.snap.amp_cmd_v,
               (unsigned long long)shared.snap.tick);
        print_latency(stdout, &h, "exit");
    }
    return exit_status;
}
