/* Tests of the schedule player.
 *
 * Without arguments: self-tests, exit 0 when all pass.
 * With --dump: reads a packed schedule as hex (or "-" for none) and initial_um on the first line,
 * then one line per tick "phase_rev speed_rps t_s cnc_sync phase_valid n_preview dt_s", and prints
 * "init <status>" and per tick "setpoint base profile op state done error preview..." with 17
 * digits, for the comparison with actuator_rt/reference_player.py (tests/actuator_rt/test_player.py).
 * A tick line may end with " z_mm" (default 0).
 * With --unpack: reads hex lines and prints the pt_schedule_unpack status and bad op of each.
 * With --series: reads a packed schedule as hex whose op 0 is a TABLE_ON, then lines
 * "theta_rev z_mm", and prints pt_profile_series_eval of its block at each with 17 digits.
 */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "player.h"
#include "rt_check.h"


#define SPEED 21.333333333333333   /* 1280 rpm */
#define DT 0.0002
#define PL_TEST_TWO_PI 6.28318530717958647692

static pt_schedule sched;   /* 32 kB: static rather than on the stack */

static pt_op op_offset(uint32_t sync, double target_um, double ramp_revs)
{
    pt_op o;
    memset(&o, 0, sizeof o);
    o.kind = PT_OP_OFFSET;
    o.sync_index = sync;
    o.target_um = target_um;
    o.ramp_revs = ramp_revs;
    return o;
}

static pt_op op_profile(uint32_t sync, double pp_um, uint32_t lobes, double phase_deg, double ramp_revs)
{
    pt_op o;
    memset(&o, 0, sizeof o);
    o.kind = PT_OP_PROFILE_ON;
    o.sync_index = sync;
    o.align_index = 1u;
    o.amplitude_pp_um = pp_um;
    o.lobes = lobes;
    o.phase_deg = phase_deg;
    o.ramp_revs = ramp_revs;
    return o;
}

static pt_op op_profile_off(uint32_t sync, double ramp_revs)
{
    pt_op o;
    memset(&o, 0, sizeof o);
    o.kind = PT_OP_PROFILE_OFF;
    o.sync_index = sync;
    o.ramp_revs = ramp_revs;
    return o;
}

static pt_op op_retract(uint32_t sync, double retract_um, double rate)
{
    pt_op o;
    memset(&o, 0, sizeof o);
    o.kind = PT_OP_RETRACT;
    o.sync_index = sync;
    o.target_um = retract_um;
    o.rate_um_per_s = rate;
    return o;
}

static pt_op op_wait(uint32_t sync)
{
    pt_op o;
    memset(&o, 0, sizeof o);
    o.kind = PT_OP_WAIT;
    o.sync_index = sync;
    o.timeout_s = 10.0;
    return o;
}

static pt_player_in tick_in(long k, double phase0, uint32_t sync)
{
    pt_player_in in;
    in.phase_rev = phase0 + k * SPEED * DT;
    in.speed_rps = SPEED;
    in.t_s = k * DT;
    in.cnc_sync_index = sync;
    in.phase_valid = 1;
    in.z_mm = 0.0;
    return in;
}

/* A series block at pool[at]: one harmonic `lobes` of amplitude amp_um at two knots (0 and
 * 10 mm, amp_um and 3 amp_um, linear: slopes 0.2 amp_um/mm), and a mean of 1 um. */
static uint32_t put_series(uint32_t at, uint32_t lobes, double amp_um)
{
    double *b = sched.pool + at;
    const uint32_t width = 2u * lobes + 1u;
    uint32_t k;
    memset(b, 0, (2u + 2u + 4u * width) * sizeof(double));
    b[0] = (double)lobes;
    b[1] = 2.0;
    b[2] = 0.0;
    b[3] = 10.0;
    for (k = 0; k < 2u; ++k) {
        double *row = b + 4u + 2u * width * k;
        row[0] = 1.0;
        row[2u * lobes - 1u] = amp_um * (1.0 + 2.0 * (double)k);
        row[width + 2u * lobes - 1u] = 0.2 * amp_um;
    }
    sched.n_pool = at + 4u + 4u * width;
    return at + 4u + 4u * width;
}

/* M156: the series at its Z, ramped in like M154; the block checks refuse what they must. */
static void test_table_profile(void)
{
    pt_player p;
    pt_player_out o;
    pt_op op;
    long k;
    double worst = 0.0;
    sched.n_ops = 1;
    sched.n_pool = 0u;
    (void)put_series(3u, 4u, 5.0);
    op = op_profile(0, 0.0, 3u, 0.0, 0.5);   /* lobes = the block's offset */
    op.kind = PT_OP_TABLE_ON;
    sched.ops[0] = op;
    CHECK_MSG(pt_player_init(&p, &sched, 0.0) == PT_SCHED_OK, "table init");
    for (k = 0; k < 4000; ++k) {
        pt_player_in in = tick_in(k, 0.0, 0u);
        in.z_mm = 12.0 * (double)k / 4000.0 - 1.0;
        pt_player_eval(&p, &sched, &in, &o);
        if (in.phase_rev > 0.5) {
            const double zc = in.z_mm < 0.0 ? 0.0 : (in.z_mm > 10.0 ? 10.0 : in.z_mm);
            const double want = 1.0 + 5.0 * (1.0 + 0.2 * zc) * cos(PL_TEST_TWO_PI * 4.0 * in.phase_rev);
            worst = fmax(worst, fabs(o.profile_um - want));
        }
    }
    CHECK_MSG(worst < 1e-11, "table follows Z");
    sched.pool[3u + 3u] = -1.0;   /* knots not increasing */
    CHECK_MSG(pt_schedule_validate(&sched, NULL) == PT_SCHED_ERR_VALUE, "knots");
    (void)put_series(3u, 4u, 5.0);
    sched.ops[0].lobes = sched.n_pool - 2u;   /* a block that overruns the pool */
    CHECK_MSG(pt_schedule_validate(&sched, NULL) == PT_SCHED_ERR_VALUE, "overrun");
    sched.ops[0].lobes = 3u;
    sched.pool[3u] = 0.0;   /* no harmonics */
    CHECK_MSG(pt_schedule_validate(&sched, NULL) == PT_SCHED_ERR_VALUE, "harmonics");
    sched.pool[3u] = 4.0;
    sched.ops[1] = sched.ops[0];
    sched.n_ops = 2;
    CHECK_MSG(pt_schedule_validate(&sched, NULL) == PT_SCHED_ERR_ORDER, "table on while on");
    sched.n_pool = 0u;
}

/* M150: a spiral, linear in phase, that ends exactly at the target after ramp_revs. */
static void test_offset_ramp_is_linear_in_phase(void)
{
    pt_player p;
    pt_player_out o;
    long k;
    sched.n_ops = 1;
    sched.ops[0] = op_offset(1, -15.0, 2.0);
    CHECK_MSG(pt_player_init(&p, &sched, 0.0) == PT_SCHED_OK, "init");
    for (k = 0; k < 3000; ++k) {
        pt_player_in in = tick_in(k, 0.4, 1);
        double u = (in.phase_rev - 0.4) / 2.0;
        pt_player_eval(&p, &sched, &in, &o);
        if (u < 1.0) {
            CHECK_MSG(fabs(o.setpoint_um - (-15.0 * u)) < 1e-12, "k %ld sp %g", k, o.setpoint_um);
            CHECK_MSG(!o.done, "done early");
        } else {
            CHECK_MSG(o.setpoint_um == -15.0 && o.done && o.op_index == 1u, "end k %ld sp %g", k, o.setpoint_um);
        }
    }
}

/* M154 / M155: P/2 cos(Q (theta - R)), starting at the next index, ramped in and out. */
static void test_profile_ramps_and_phase(void)
{
    pt_player p;
    pt_player_out o;
    long k;
    double peak = 0.0;
    sched.n_ops = 3;
    sched.ops[0] = op_offset(1, -2.0, 0.5);
    sched.ops[1] = op_profile(2, 30.0, 2, 45.0, 1.0);
    sched.ops[2] = op_profile_off(3, 1.0);
    pt_player_init(&p, &sched, 0.0);
    for (k = 0; k < 2000; ++k) {   /* ~8.5 rev */
        pt_player_in in = tick_in(k, 0.1, k < 400 ? 1u : (k < 1200 ? 2u : 3u));
        double ph = in.phase_rev;
        pt_player_eval(&p, &sched, &in, &o);
        /* CNC reaches the M154 block at tick 400 (phase 1.8): the profile starts at phase 2 */
        if (ph < 2.0) {
            CHECK_MSG(o.profile_um == 0.0, "profile before the index at %g", ph);
        } else if (ph < 3.0) {
            double expect = (ph - 2.0) * 15.0 * cos(6.28318530717958647692 * 2.0 * (ph - 45.0 / 360.0));
            CHECK_MSG(fabs(o.profile_um - expect) < 1e-9, "ramp-in at %g: %g vs %g", ph, o.profile_um, expect);
        } else if (ph < 5.2) {
            double expect = 15.0 * cos(6.28318530717958647692 * 2.0 * (ph - 45.0 / 360.0));
            CHECK_MSG(fabs(o.profile_um - expect) < 1e-9, "full at %g", ph);
            peak = o.profile_um > peak ? o.profile_um : peak;
        }
        if (ph > 6.4) {
            CHECK_MSG(o.profile_um == 0.0 && o.done, "not ended at %g", ph);
        }
        CHECK_MSG(fabs(o.setpoint_um - (o.base_um + o.profile_um)) < 1e-12, "sum");
    }
    CHECK_MSG(peak > 14.99, "peak %g (P/2 = 15)", peak);
}

/* M151: withdraws the whole set-point at the rate, never toward the work, cancelling the profile. */
static void test_retract_never_toward_the_work(void)
{
    pt_player p;
    pt_player_out o;
    long k;
    double prev = 1e9;
    int started = 0;
    sched.n_ops = 3;
    sched.ops[0] = op_offset(1, 5.0, 0.5);
    sched.ops[1] = op_profile(1, 8.0, 3, 0.0, 0.5);
    sched.ops[2] = op_retract(2, 25.0, 20000.0);
    pt_player_init(&p, &sched, 0.0);
    for (k = 0; k < 1500; ++k) {
        pt_player_in in = tick_in(k, 0.0, k < 600 ? 1u : 2u);
        pt_player_eval(&p, &sched, &in, &o);
        if (k >= 600) {
            if (started) {
                CHECK_MSG(o.setpoint_um <= prev + 1e-12, "moved in at k %ld: %g -> %g", k, prev, o.setpoint_um);
                CHECK_MSG(prev - o.setpoint_um <= 20000.0 * DT + 1e-9, "too fast at k %ld", k);
            }
            started = 1;
            prev = o.setpoint_um;
        }
    }
    CHECK_MSG(o.setpoint_um == -25.0 && o.done && o.profile_um == 0.0, "end %g", o.setpoint_um);
    /* already beyond the retract position: stays */
    sched.n_ops = 2;
    sched.ops[0] = op_offset(1, -30.0, 0.5);
    sched.ops[1] = op_retract(1, 25.0, 20000.0);
    pt_player_init(&p, &sched, 0.0);
    for (k = 0; k < 500; ++k) {
        pt_player_in in = tick_in(k, 0.0, 1u);
        pt_player_eval(&p, &sched, &in, &o);
    }
    CHECK_MSG(o.setpoint_um == -30.0 && o.done, "moved to %g", o.setpoint_um);
}

/* Start conditions: the CNC sync point, and a WAIT that reports done until the CNC moves on. */
static void test_sync_and_wait(void)
{
    pt_player p;
    pt_player_out o;
    pt_player_in in;
    sched.n_ops = 3;
    sched.ops[0] = op_offset(2, 4.0, 1.0);
    sched.ops[1] = op_wait(3);
    sched.ops[2] = op_offset(4, 0.0, 1.0);
    pt_player_init(&p, &sched, 0.0);
    in = tick_in(0, 0.0, 1);
    in.phase_rev = 5.0;
    pt_player_eval(&p, &sched, &in, &o);
    CHECK_MSG(o.op_index == 0 && o.op_state == PT_OPST_PENDING && o.setpoint_um == 0.0 && !o.done, "started early");
    in.cnc_sync_index = 2;
    pt_player_eval(&p, &sched, &in, &o);
    in.phase_rev = 5.5;
    pt_player_eval(&p, &sched, &in, &o);
    CHECK_MSG(fabs(o.setpoint_um - 2.0) < 1e-12 && !o.done, "mid ramp %g", o.setpoint_um);
    in.phase_rev = 6.0;
    pt_player_eval(&p, &sched, &in, &o);
    CHECK_MSG(o.op_index == 1 && !o.done, "wait reached before the CNC: op %u", o.op_index);
    in.cnc_sync_index = 3;
    pt_player_eval(&p, &sched, &in, &o);
    CHECK_MSG(o.op_index == 1 && o.done && o.setpoint_um == 4.0, "wait: op %u done %d", o.op_index, o.done);
    in.cnc_sync_index = 4;
    in.phase_rev = 6.5;
    pt_player_eval(&p, &sched, &in, &o);
    CHECK_MSG(o.op_index == 2 && !o.done && o.setpoint_um == 4.0, "after wait %g", o.setpoint_um);
    in.phase_rev = 7.0;
    pt_player_eval(&p, &sched, &in, &o);
    CHECK_MSG(fabs(o.setpoint_um - 2.0) < 1e-12, "ramp after wait %g", o.setpoint_um);
    /* no phase: hold */
    in.phase_valid = 0;
    in.phase_rev = 7.4;
    pt_player_eval(&p, &sched, &in, &o);
    CHECK_MSG(fabs(o.setpoint_um - 2.0) < 1e-12, "no hold without phase");
}

/* The preview is what the player will produce in the next ticks, across op boundaries. */
static void test_preview_matches_future(void)
{
    pt_player p, q;
    pt_player_out o;
    double prev[PT_PLAYER_PREVIEW_MAX];
    long k;
    int j, n;
    sched.n_ops = 4;
    sched.ops[0] = op_offset(1, -3.0, 0.3);
    sched.ops[1] = op_profile(1, 6.0, 2, 10.0, 0.4);
    sched.ops[2] = op_profile_off(1, 0.4);
    sched.ops[3] = op_retract(1, 10.0, 5000.0);
    pt_player_init(&p, &sched, 0.0);
    for (k = 0; k < 900; ++k) {
        pt_player_in in = tick_in(k, 0.05, 1u);
        pt_player_eval(&p, &sched, &in, &o);
        n = pt_player_preview(&p, &sched, &in, DT, 40, prev);
        CHECK_MSG(n == PT_PLAYER_PREVIEW_MAX, "n %d", n);
        q = p;
        for (j = 0; j < n; ++j) {
            pt_player_in f = tick_in(k + 1 + j, 0.05, 1u);
            pt_player_eval(&q, &sched, &f, &o);
            CHECK_MSG(fabs(o.setpoint_um - prev[j]) < 1e-9, "k %ld j %d: %g vs %g", k, j, o.setpoint_um, prev[j]);
        }
    }
}

static size_t pack(uint8_t *buf)
{
    uint32_t i;
    size_t n = PT_SCHEDULE_HEADER_SIZE;
    memcpy(buf, PT_SCHEDULE_MAGIC, 4);
    buf[4] = 1;
    buf[5] = 0;
    buf[6] = (uint8_t)sched.n_ops;
    buf[7] = (uint8_t)(sched.n_ops >> 8);
    memset(buf + 8, 0, 4);
    for (i = 0; i < sched.n_ops; ++i) {
        const pt_op *op = &sched.ops[i];
        uint32_t u[4];
        double d[6];
        int w, b;
        u[0] = op->kind; u[1] = op->sync_index; u[2] = op->align_index; u[3] = op->lobes;
        d[0] = op->target_um; d[1] = op->ramp_revs; d[2] = op->amplitude_pp_um;
        d[3] = op->phase_deg; d[4] = op->rate_um_per_s; d[5] = op->timeout_s;
        for (w = 0; w < 4; ++w) {
            for (b = 0; b < 4; ++b) {
                buf[n++] = (uint8_t)(u[w] >> (8 * b));
            }
        }
        for (w = 0; w < 6; ++w) {
            uint64_t bits;
            memcpy(&bits, &d[w], 8);
            for (b = 0; b < 8; ++b) {
                buf[n++] = (uint8_t)(bits >> (8 * b));
            }
        }
    }
    return n;
}

static void test_unpack_and_validate(void)
{
    static uint8_t buf[PT_SCHEDULE_HEADER_SIZE + PT_SCHEDULE_MAX_OPS * PT_OP_PACKED_SIZE];
    static pt_schedule back;
    uint32_t bad = 99;
    size_t n;
    sched.n_ops = 3;
    sched.ops[0] = op_offset(1, -3.0, 0.3);
    sched.ops[1] = op_profile(2, 6.0, 2, 10.0, 0.4);
    sched.ops[2] = op_wait(3);
    n = pack(buf);
    CHECK_MSG(pt_schedule_unpack(&back, buf, n) == PT_SCHED_OK, "unpack");
    CHECK_MSG(back.n_ops == 3 && memcmp(back.ops, sched.ops, 3 * sizeof(pt_op)) == 0, "round trip");
    CHECK_MSG(pt_schedule_unpack(&back, buf, n - 1) == PT_SCHED_ERR_SIZE, "length");
    buf[0] = 'X';
    CHECK_MSG(pt_schedule_unpack(&back, buf, n) == PT_SCHED_ERR_HEADER, "magic");
    sched.ops[1] = op_profile_off(2, 1.0);
    CHECK_MSG(pt_schedule_validate(&sched, &bad) == PT_SCHED_ERR_ORDER && bad == 1, "off while off");
    sched.ops[1] = op_offset(0, 1.0, 1.0);
    CHECK_MSG(pt_schedule_validate(&sched, &bad) == PT_SCHED_ERR_ORDER && bad == 1, "sync back");
    sched.ops[1] = op_offset(2, 1.0, 0.0);
    CHECK_MSG(pt_schedule_validate(&sched, &bad) == PT_SCHED_ERR_VALUE && bad == 1, "ramp 0");
    sched.ops[1] = op_offset(2, 1.0, 1.0);
    sched.ops[1].kind = 9;
    CHECK_MSG(pt_schedule_validate(&sched, &bad) == PT_SCHED_ERR_KIND && bad == 1, "kind");
    sched.ops[1] = op_wait(2);
    sched.ops[2] = op_offset(2, 1.0, 1.0);
    CHECK_MSG(pt_schedule_validate(&sched, &bad) == PT_SCHED_ERR_ORDER && bad == 2, "same sync after wait");
    {
        pt_player p;
        pt_player_out o;
        pt_player_in in = tick_in(0, 0.0, 10u);
        CHECK_MSG(pt_player_init(&p, &sched, 0.0) == PT_SCHED_ERR_ORDER, "player accepted");
        pt_player_eval(&p, &sched, &in, &o);
        CHECK_MSG(o.error == PT_SCHED_ERR_ORDER && o.setpoint_um == 0.0 && !o.done, "invalid played");
    }
}

static int hexval(int c)
{
    if (c >= '0' && c <= '9') {
        return c - '0';
    }
    if (c >= 'a' && c <= 'f') {
        return c - 'a' + 10;
    }
    return -1;
}

static size_t read_hex(const char *s, uint8_t *buf, size_t cap)
{
    size_t n = 0;
    while (s[0] && s[1] && hexval(s[0]) >= 0 && hexval(s[1]) >= 0 && n < cap) {
        buf[n++] = (uint8_t)(hexval(s[0]) * 16 + hexval(s[1]));
        s += 2;
    }
    return n;
}

static char line[2 * PT_SCHEDULE_MAX_PACKED_SIZE + 200];

static int dump(void)
{
    static uint8_t buf[PT_SCHEDULE_MAX_PACKED_SIZE + 64];
    pt_player p;
    pt_player_out o;
    double initial_um = 0.0, prev[PT_PLAYER_PREVIEW_MAX];
    size_t n;
    int st;
    char *sp;
    if (!fgets(line, sizeof line, stdin)) {
        return 2;
    }
    sp = strchr(line, ' ');
    if (sp == NULL || sscanf(sp, "%lf", &initial_um) != 1) {
        return 2;
    }
    n = read_hex(line, buf, sizeof buf);
    st = pt_schedule_unpack(&sched, buf, n);
    printf("init %d %d\n", st, pt_player_init(&p, &sched, initial_um));
    while (fgets(line, sizeof line, stdin)) {
        pt_player_in in;
        unsigned long sync;
        int valid, np, j, got;
        double dt;
        in.z_mm = 0.0;
        if (sscanf(line, "%lf %lf %lf %lu %d %d %lf %lf", &in.phase_rev, &in.speed_rps, &in.t_s, &sync,
                   &valid, &np, &dt, &in.z_mm) < 7) {
            continue;
        }
        in.cnc_sync_index = (uint32_t)sync;
        in.phase_valid = valid;
        pt_player_eval(&p, &sched, &in, &o);
        printf("%.17g %.17g %.17g %u %d %d %d", o.setpoint_um, o.base_um, o.profile_um, o.op_index,
               o.op_state, o.done, o.error);
        got = pt_player_preview(&p, &sched, &in, dt, np, prev);
        for (j = 0; j < got; ++j) {
            printf(" %.17g", prev[j]);
        }
        printf("\n");
    }
    return 0;
}

static int series_points(void)
{
    static uint8_t buf[PT_SCHEDULE_MAX_PACKED_SIZE + 64];
    size_t n;
    if (!fgets(line, sizeof line, stdin)) {
        return 2;
    }
    n = read_hex(line, buf, sizeof buf);
    if (pt_schedule_unpack(&sched, buf, n) != PT_SCHED_OK || sched.n_ops < 1u
        || sched.ops[0].kind != PT_OP_TABLE_ON) {
        return 2;
    }
    while (fgets(line, sizeof line, stdin)) {
        double theta, z;
        if (sscanf(line, "%lf %lf", &theta, &z) == 2) {
            printf("%.17g\n", pt_profile_series_eval(sched.pool + sched.ops[0].lobes, theta, z));
        }
    }
    return 0;
}

static int unpack_lines(void)
{
    static uint8_t buf[PT_SCHEDULE_MAX_PACKED_SIZE + 64];
    while (fgets(line, sizeof line, stdin)) {
        uint32_t bad = 0xFFFFFFFFu;
        size_t n = read_hex(line, buf, sizeof buf);
        int st = pt_schedule_unpack(&sched, buf, n);
        if (st == PT_SCHED_ERR_KIND || st == PT_SCHED_ERR_VALUE || st == PT_SCHED_ERR_ORDER) {
            pt_schedule_validate(&sched, &bad);
        }
        printf("%d %ld\n", st, bad == 0xFFFFFFFFu ? -1L : (long)bad);
    }
    return 0;
}

int main(int argc, char **argv)
{
    if (argc > 1 && strcmp(argv[1], "--dump") == 0) {
        return dump();
    }
    if (argc > 1 && strcmp(argv[1], "--unpack") == 0) {
        return unpack_lines();
    }
    if (argc > 1 && strcmp(argv[1], "--series") == 0) {
        return series_points();
    }
    test_offset_ramp_is_linear_in_phase();
    test_profile_ramps_and_phase();
    test_retract_never_toward_the_work();
    test_sync_and_wait();
    test_preview_matches_future();
    test_unpack_and_validate();
    test_table_profile();
    return rt_check_report("test_player");
}
