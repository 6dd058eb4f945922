/* Coverage-guided fuzz target (libFuzzer) for the daemon's frame decoder, link state machine and
 * session (rtd_session.c, rtd_loop.c, csrc/link.c), with the sim backend and the real tick.
 *
 * The harness plays the host with the C link itself (link_connect, link_send), so most inputs
 * reach the session state machine with valid frames; the input is a sequence of operations:
 *
 *   0x00 n b[n]   raw bytes into the daemon's decoder (garbage, broken frames)
 *   0x01 n m[n]   one message (1..248 bytes) sent reliably by the host's link
 *   0x02 k        k (1..255) exchanges of both links' output, each advancing the clock 1 ms
 *                 and ticking the loop 5 times (the 5 kHz loop)
 *   0x03 n c[n]   one line of the control channel, through the session's control callback
 *   other         ignored (one byte)
 *
 * After every operation: the amplifier command stays in the configured range, the set-point is
 * finite, and once a fault is latched the set-point never moves toward the work (+) until the
 * host clears it.  A violation aborts (a crash for libFuzzer).
 *
 * Build and run (Debian clang; docs/daemon.md, "Fuzzing"):
 *   python bench/fuzz_daemon.py --libfuzzer --seconds 60
 * which compiles this file with -fsanitize=fuzzer,address,undefined and runs it on the corpus
 * in actuator_rt/daemon/fuzz/corpus (bench/fuzz_daemon_corpus.py writes the seeds).
 */
#define _POSIX_C_SOURCE 200809L

#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "rtd_backend.h"
#include "rtd_session.h"

static rtd_shared shared;
static rtd_loop loop;
static rtd_session session;
static rtd_backend backend;
static link_t host;
static uint32_t clock_ms;
static int64_t clock_ns;
static const int64_t period_ns = 200000;   /* 5 kHz */

static void check(int ok, const char *what)
{
    if (!ok) {
        fprintf(stderr, "fuzz_session: invariant broken: %s\n", what);
        abort();
    }
}

static double last_sp;
static int was_faulted;

static void tick_once(void)
{
    pt_tick_out out;
    double sp;
    int faulted;
    clock_ns += period_ns;
    rtd_loop_tick(&loop, clock_ns, 0);
    out.amp_cmd_v = loop.rt.last_u_v;
    sp = pt_supervisor_setpoint_um(&loop.rt.supervisor);
    faulted = loop.configured && pt_rt_fault(&loop.rt) != PT_FAULT_NONE;
    if (loop.configured) {
        check(sp == sp && sp - sp == 0.0, "set-point finite");
        check(out.amp_cmd_v >= loop.rt.cfg.u_min_v - 1e-9
                  && out.amp_cmd_v <= loop.rt.cfg.u_max_v + 1e-9, "command within range");
        if (faulted && was_faulted) {
            check(sp <= last_sp + 1e-12, "faulted set-point toward the work");
        }
    }
    last_sp = sp;
    was_faulted = faulted;
}

/* The session waits for the loop to take a request: tick it right here. */
static void drive_loop(void *ctx)
{
    (void)ctx;
    tick_once();
}

static int control(void *ctx, const char *line, char *reply, size_t cap)
{
    (void)ctx;
    return backend.control(&backend, line, reply, cap);
}

static void exchange(void)
{
    uint8_t buf[8 * LINK_MAX_FRAME];
    size_t n;
    link_event_t ev;
    rtd_session_poll(&session, clock_ms);
    while ((n = rtd_session_output(&session, buf, sizeof(buf), clock_ms)) > 0) {
        size_t off = 0;
        while (off < n) {
            size_t used = 0;
            int got = link_input(&host, buf + off, n - off, clock_ms, &used, &ev);
            off += used;
            if (!got && used == 0) {
                break;
            }
        }
    }
    while ((n = link_output(&host, buf, sizeof(buf), clock_ms)) > 0) {
        rtd_session_input(&session, buf, n, clock_ms);
    }
}

static void reset(void)
{
    link_params_t p;
    rtd_backend_sim_open(&backend);
    rtd_shared_init(&shared);
    rtd_loop_init(&loop, &shared, &backend, period_ns, 0);
    clock_ms = 1000u;
    clock_ns = 1000000000LL;
    rtd_session_init(&session, &shared, &backend, period_ns, clock_ms);
    session.control = control;
    session.loop_driver = drive_loop;
    link_params_default(&p);
    link_init(&host, &p, clock_ms);
    link_connect(&host, 0x5EED1234u, clock_ms);
    last_sp = 0.0;
    was_faulted = 0;
    exchange();
    exchange();
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    size_t i = 0;
    reset();
    while (i < size) {
        uint8_t op = data[i++];
        if (op <= 1u || op == 3u) {
            size_t n;
            if (i >= size) {
                break;
            }
            n = data[i++];
            if (n > size - i) {
                n = size - i;
            }
            if (op == 0u) {
                rtd_session_input(&session, data + i, n, clock_ms);
            } else if (op == 1u) {
                if (n >= 1u && n <= LINK_MAX_PAYLOAD) {
                    (void)link_send(&host, data + i, n, clock_ms);
                }
            } else {
                char line[256], reply[512];
                memcpy(line, data + i, n);
                line[n] = '\0';
                (void)control(NULL, line, reply, sizeof(reply));
            }
            i += n;
            exchange();
        } else if (op == 2u) {
            unsigned k, t, steps = i < size ? data[i++] : 1u;
            for (k = 0; k < steps; k++) {
                link_note_idle(&session.link, clock_ms);     /* a quiet line meanwhile */
                clock_ms += 1u;
                for (t = 0; t < 5u; t++) {
                    tick_once();
                }
                exchange();
            }
        }
        check(rtd_session_state(&session) >= 0 && rtd_session_state(&session) <= 5, "state");
    }
    if (getenv("FUZZ_SESSION_TRACE") != NULL) {
        /* what a seed reached: state, fault, set-point, ticks (to check the corpus) */
        fprintf(stderr, "fuzz_session: state %d fault %s setpoint %.3f um tick %llu\n",
                rtd_session_state(&session), pt_rt_fault_name(pt_rt_fault(&loop.rt)),
                pt_supervisor_setpoint_um(&loop.rt.supervisor),
                (unsigned long long)loop.rt.tick);
    }
    return 0;
}
