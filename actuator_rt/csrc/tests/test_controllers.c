/* Controllers of the real-time core: laws, anti-windup, loader validation, repetitive learning. */
#include <math.h>
#include <string.h>

#include "../rt_ctrl.h"
#include "rt_check.h"

static void test_clamp(void)
{
    double nan = 0.0;
    nan = nan / nan;
    CHECK(rt_clamp(3.0, -1.0, 1.0) == 1.0);
    CHECK(rt_clamp(-3.0, -1.0, 1.0) == -1.0);
    CHECK(rt_clamp(0.25, -1.0, 1.0) == 0.25);
    CHECK(rt_clamp(nan, -1.0, 1.0) == -1.0);
}

/* rt_floor gives floor's bits: the sign of zero, the halves, the edges of its fast range. */
static void test_floor(void)
{
    const double big = 4503599627370496.0;   /* 2^52 */
    double v[] = {0.0, -0.0, 0.5, -0.5, 1.0, -1.0, 2.75, -2.75, 1e-300, -1e-300, 123456789.5,
                  -123456789.5, big - 0.5, -(big - 0.5), big, -big, 1e300, -1e300, 0.0, 0.0, 0.0};
    const int n = (int)(sizeof v / sizeof v[0]);
    int i;
    v[n - 3] = 1.0 / v[0];          /* inf */
    v[n - 2] = -1.0 / v[0];         /* -inf */
    v[n - 1] = v[0] / v[0];         /* NaN */
    for (i = 0; i < n; ++i) {
        const double a = rt_floor(v[i]), b = floor(v[i]);
        CHECK((a == b && signbit(a) == signbit(b)) || (isnan(a) && isnan(b)));
    }
}

static void test_pid(void)
{
    rt_pid c;
    double w[5] = {2.0, 0.5, 0.5, 4.0, 1.0};
    double bad[5] = {2.0, 0.5, 1.0, 4.0, 1.0};
    double u;
    int k;
    CHECK(rt_pid_load(&c, w, 4) == RT_ERR_SIZE);
    CHECK(rt_pid_load(&c, bad, 5) == RT_ERR_VALUE);
    CHECK(rt_pid_load(&c, w, 5) == RT_OK);
    /* first tick: no derivative (y_prev = y), kp e, the integrator starts at 0 */
    u = rt_pid_step(&c, 1.0, 0.5, -100.0, 100.0);
    CHECK_NEAR(u, 2.0 * 0.5, 1e-15);
    /* the measurement rises by 0.25: derivative -bd 0.25, integrator bi e = 0.25 */
    u = rt_pid_step(&c, 1.0, 0.75, -100.0, 100.0);
    CHECK_NEAR(u, 2.0 * 0.25 + 0.25 - 4.0 * 0.25, 1e-15);
    /* a set-point step does not kick the derivative */
    u = rt_pid_step(&c, 2.0, 0.75, -100.0, 100.0);
    CHECK_NEAR(u, 2.0 * 1.25 + 0.25 + 0.125 + 0.5 * -1.0, 1e-15);
    /* anti-windup: a long saturation leaves the integrator near u_max - kp e, not growing */
    rt_pid_reset(&c);
    for (k = 0; k < 10000; ++k) {
        u = rt_pid_step(&c, 10.0, 0.0, -5.0, 5.0);
    }
    CHECK(u == 5.0);
    CHECK(c.i < 5.0 - 20.0 + 10.0 * 0.5 + 1e-9);
    /* error reverses: the command leaves saturation at once */
    u = rt_pid_step(&c, -1.0, 0.0, -5.0, 5.0);
    CHECK(u < 5.0);
}

static void test_rst_equals_pi(void)
{
    /* PI as RST: u(k) - u(k-1) = kp e(k) + (ki - kp) e(k-1) */
    const double kp = 0.7, ki = 0.2;
    double w[3 + 2 + 2 + 2] = {2, 2, 2, 1.0, -1.0, kp, ki - kp, kp, ki - kp};
    double big[3] = {17, 1, 1};
    double zero_r[3 + 3] = {1, 1, 1, 0.0, 1.0, 1.0};
    double pid_w[5] = {kp, ki, 0.0, 0.0, 0.0};
    rt_rst r;
    rt_pid p;
    int k;
    double worst = 0.0;
    CHECK(rt_rst_load(&r, big, 3) == RT_ERR_SIZE);
    CHECK(rt_rst_load(&r, zero_r, 6) == RT_ERR_VALUE);
    CHECK(rt_rst_load(&r, w, 8) == RT_ERR_SIZE);
    CHECK(rt_rst_load(&r, w, 9) == RT_OK);
    CHECK(rt_pid_load(&p, pid_w, 5) == RT_OK);
    for (k = 0; k < 500; ++k) {
        double ref = sin(0.05 * k), y = 0.3 * cos(0.021 * k);
        double a = rt_rst_step(&r, ref, y, -1e6, 1e6);
        double b = rt_pid_step(&p, ref, y, -1e6, 1e6);
        if (fabs(a - b) > worst) {
            worst = fabs(a - b);
        }
    }
    CHECK(worst < 1e-12);
}

static void test_zpetc(void)
{
    /* C = q^2 with P = 2: the prefilter hands back r(k) when fed r(k + 2) */
    double fir[3 + 3 + 1] = {2, 3, 1, 0.0, 0.0, 1.0, 1.0};
    /* D = 1 - 0.5 q: rff(k) = w(k) + 0.5 rff(k-1) */
    double iir[3 + 1 + 2] = {0, 1, 2, 1.0, 1.0, -0.5};
    double too_far[3 + 1 + 1] = {33, 1, 1, 1.0, 1.0};
    rt_zpetc z;
    int k;
    double prev = 0.0;
    CHECK(rt_zpetc_load(&z, too_far, 5) == RT_ERR_SIZE);
    CHECK(rt_zpetc_load(&z, fir, 7) == RT_OK);
    CHECK(z.preview == 2);
    for (k = 0; k < 50; ++k) {
        double out = rt_zpetc_step(&z, (double)(k + 2));
        if (k >= 2) {
            CHECK_NEAR(out, (double)k, 0.0);
        }
    }
    CHECK(rt_zpetc_load(&z, iir, 6) == RT_OK);
    for (k = 0; k < 20; ++k) {
        double out = rt_zpetc_step(&z, 1.0);
        CHECK_NEAR(out, 1.0 + 0.5 * prev, 1e-15);
        prev = out;
    }
    CHECK_NEAR(prev, 2.0, 1e-5);
}

static void test_ssf(void)
{
    /* one observer state, one model state: check the law term by term */
    double w[2 + 1 + 3 + 1 + 2 + 2] = {1, 1, 0.5, 0.25, 0.125, 2.0, 0.75, 0.5, 3.0, 1.5, 0.1};
    rt_ssf c;
    double u;
    CHECK(rt_ssf_block_len(1, 1) == 11);
    CHECK(rt_ssf_load(&c, w, 10) == RT_ERR_SIZE);
    CHECK(rt_ssf_load(&c, w, 11) == RT_OK);
    /* tick 0: states 0 -> u = dr r - dy y */
    u = rt_ssf_step(&c, 1.0, 2.0, -100.0, 100.0);
    CHECK_NEAR(u, 1.5 - 0.2, 1e-15);
    CHECK_NEAR(c.xa[0], 0.25 * u + 0.125 * 2.0, 1e-15);
    CHECK_NEAR(c.xm[0], 0.5, 1e-15);
    /* tick 1 */
    {
        double xa = c.xa[0], xm = c.xm[0];
        u = rt_ssf_step(&c, 0.0, 0.0, -100.0, 100.0);
        CHECK_NEAR(u, 3.0 * xm - 2.0 * xa, 1e-15);
    }
    /* clamped command enters the observer */
    rt_ssf_reset(&c);
    u = rt_ssf_step(&c, 100.0, 0.0, -1.0, 1.0);
    CHECK(u == 1.0);
    CHECK_NEAR(c.xa[0], 0.25, 1e-15);
}

/* A loop with a pure delay of 3 ticks and a phase-periodic disturbance: the repetitive table
 * injected into the reference must learn it away. */
static void test_repetitive_learns(void)
{
    double w[RT_REP_BLOCK_LEN] = {100, 0.3, 0.05, 0.0, 3.0, 50.0, RT_REP_INJECT_REFERENCE};
    double bad[RT_REP_BLOCK_LEN] = {100, 0.3, 1.5, 0.0, 3.0, 50.0, 0};
    static rt_rep rep;
    double line[4] = {0.0, 0.0, 0.0, 0.0};
    const double omega = 1.0 / 137.3; /* not an integer number of ticks per revolution */
    double first = 0.0, last = 0.0;
    int k, rev_ticks = 137;
    CHECK(rt_rep_load(&rep, bad, RT_REP_BLOCK_LEN) == RT_ERR_VALUE);
    CHECK(rt_rep_load(&rep, w, 6) == RT_ERR_SIZE);
    CHECK(rt_rep_load(&rep, w, RT_REP_BLOCK_LEN) == RT_OK);
    for (k = 0; k < 137 * 200; ++k) {
        double phase = omega * k;
        double dist = 2.0 * sin(2.0 * 3.141592653589793 * 2.0 * phase) + 0.5;
        double y = line[3] + dist;
        double e = 0.0 - y;
        double c = rt_rep_read(&rep, phase, omega);
        line[3] = line[2];
        line[2] = line[1];
        line[1] = line[0];
        line[0] = c; /* the loop follows its reference (plus the correction) with 3 ticks delay */
        rt_rep_learn(&rep, phase - floor(phase), e);
        if (k < rev_ticks) {
            first += e * e;
        }
        if (k >= 137 * 199) {
            last += e * e;
        }
    }
    CHECK(last < 1e-4 * first);
}

static void test_stage_composition(void)
{
    static rt_ctrl c;
    rt_ctrl_out out;
    double pid_w[5] = {1.0, 0.0, 0.0, 0.0, 0.0};
    double z_w[3 + 1 + 1] = {1, 1, 1, 2.0, 1.0};
    double rep_w[RT_REP_BLOCK_LEN] = {10, 0.5, 0.0, 0.0, 0.0, 5.0, RT_REP_INJECT_COMMAND};
    rt_ctrl_init(&c, -10.0, 10.0);
    rt_ctrl_step(&c, 1.0, 1.0, 0.0, 0.0, 0.0, 0, &out);
    CHECK(out.u == 0.0); /* nothing loaded: hold the bias */
    CHECK(rt_ctrl_load_feedback(&c, 7, pid_w, 5) == RT_ERR_KIND);
    CHECK(rt_ctrl_load_feedback(&c, RT_CTRL_PID, pid_w, 5) == RT_OK);
    CHECK(rt_ctrl_load_zpetc(&c, z_w, 5) == RT_OK);
    CHECK(rt_ctrl_preview(&c) == 1);
    rt_ctrl_step(&c, 1.0, 3.0, 0.5, 0.0, 0.0, 0, &out);
    CHECK_NEAR(out.r_loop, 6.0, 0.0);    /* ZPETC output 2 r_ahead */
    CHECK_NEAR(out.u, 5.5, 0.0);         /* kp (r_loop - y) */
    CHECK_NEAR(out.error, 0.5, 0.0);     /* r_now - y */
    CHECK(rt_ctrl_load_repetitive(&c, rep_w, RT_REP_BLOCK_LEN) == RT_OK);
    rt_ctrl_step(&c, 1.0, 1.0, 0.0, 0.05, 0.0, 1, &out); /* learns 0.5 * 1.0 at bin 0 */
    rt_ctrl_step(&c, 1.0, 1.0, 0.0, 0.05, 0.0, 1, &out);
    CHECK(out.correction > 0.0);
    CHECK_NEAR(out.u, rt_clamp(2.0 + out.correction, -10.0, 10.0), 1e-15);
}

int main(void)
{
    test_clamp();
    test_floor();
    test_pid();
    test_rst_equals_pi();
    test_zpetc();
    test_ssf();
    test_repetitive_learns();
    test_stage_composition();
    return rt_check_report("test_controllers");
}
