/* The mock CNC's motion (cnc_motion.h) and its spindle drive stepped tick by tick
 * (spindle_drive.h): a move ends exactly on its end point, a run stepped one tick at a time
 * is the run in one call, and a G96 feed per revolution commands the surface speed where each
 * tick lands (under ASan and UBSan in tests/actuator_rt/test_c_sanitizers.py). */
#include <math.h>
#include <string.h>

#include "../cnc_motion.h"
#include "rt_check.h"

#define N 6000
#define DT_S 0.0002

static double x_mm[N], z_mm[N], speed[N], cmd[N], rpm[N], angle[N];

static pt_spindle_cfg drive(double accel_rpm_per_s)
{
    pt_spindle_cfg c;
    memset(&c, 0, sizeof c);
    c.max_rpm = 3000.0;
    c.max_step_rpm = accel_rpm_per_s * DT_S;
    c.speed_factor = 1.0;
    c.dt_s = DT_S;
    return c;
}

static pt_move_path line(double x0, double z0, double x1, double z1)
{
    pt_move_path p;
    memset(&p, 0, sizeof p);
    p.x0_mm = x0;
    p.z0_mm = z0;
    p.x1_mm = x1;
    p.z1_mm = z1;
    p.length_mm = sqrt((x1 - x0) * (x1 - x0) + (z1 - z0) * (z1 - z0));
    return p;
}

static pt_move_out outputs(void)
{
    pt_move_out o = {x_mm, z_mm, speed, cmd, rpm, angle};
    return o;
}

static void test_a_constant_speed_ends_on_the_end_point(void)
{
    const pt_move_path p = line(20.0, 0.0, 20.0, -0.3);   /* 0.3 mm at 1 mm/s: 1500 ticks */
    const pt_move_rate r = {0, 1.0, 0.0, 50.0, 0, 800.0, 3000.0};
    const pt_spindle_cfg c = drive(500.0);
    const pt_move_out o = outputs();
    pt_spindle_state s = {800.0, 0.0, 0};
    double done = 0.0, torque = 0.0;
    int finished = 0;
    size_t k = pt_move_run(&p, &r, &c, &s, &done, 20.0, 800.0, 1000u, &torque, 1u, &o, &finished);
    CHECK(k == 1000u && !finished);
    CHECK_NEAR(z_mm[999], -0.2, 1e-12);
    k = pt_move_run(&p, &r, &c, &s, &done, 20.0, 800.0, N, &torque, 1u, &o, &finished);
    CHECK(k == 500u && finished);
    CHECK(z_mm[499] == -0.3 && x_mm[499] == 20.0 && done == 0.3);
    CHECK(s.ticks == 1500 && s.drive_rpm == 800.0);
    CHECK_NEAR(s.angle_rev, 1500 * DT_S * 800.0 / 60.0, 1e-9);
}

static void test_a_run_stepped_tick_by_tick_is_the_run_in_one_call(void)
{
    const pt_spindle_cfg c = drive(300.0);
    double u[N], t[N], a[N], ang[N], d[N], torque = 0.0;
    pt_spindle_state whole = {100.0, 0.25, 7};
    pt_spindle_state stepped = whole;
    pt_spindle_run_state r;
    size_t k;
    for (k = 0u; k < N; ++k) {
        u[k] = k < 2000u ? 900.0 : (k < 4000u ? 900.0 - 0.01 * (double)(k - 2000u) : 150.0);
    }
    pt_spindle_run(&c, &whole, N, u, N, &torque, 1u, t, a, ang, d);
    pt_spindle_begin(&r, &stepped);
    for (k = 0u; k < N; ++k) {
        const double v = pt_spindle_step(&c, &r, u[k], 0.0);
        CHECK_MSG(v == a[k] && r.angle_rev == ang[k] && r.drive_rpm == d[k], "tick %zu", k);
        if (v != a[k]) {
            break;
        }
    }
    pt_spindle_end(&r, &stepped);
    CHECK(stepped.drive_rpm == whole.drive_rpm && stepped.angle_rev == whole.angle_rev
          && stepped.ticks == whole.ticks);
}

static void test_g96_per_revolution_commands_the_speed_where_each_tick_lands(void)
{
    const pt_move_path p = line(12.0, 0.0, 11.0, 0.0);   /* facing 1 mm inward */
    const pt_move_rate r = {1, 0.0, 0.2, 40.0, 1, 150.0, 2500.0};
    const pt_spindle_cfg c = drive(5000.0);
    const pt_move_out o = outputs();
    const double start = pt_move_command_rpm(&r, 24.0);
    pt_spindle_state s = {start, 0.0, 0};
    double done = 0.0, torque = 0.0;
    int finished = 0;
    size_t k = pt_move_run(&p, &r, &c, &s, &done, 12.0, start, N, &torque, 1u, &o, &finished);
    size_t i;
    CHECK(finished && k > 500u && k < N && x_mm[k - 1u] == 11.0);
    for (i = 0u; i + 1u < k; ++i) {
        const double there = pt_move_command_rpm(&r, 2.0 * fabs(x_mm[i]));
        CHECK_MSG(fabs(cmd[i] - there) < 1e-6, "tick %zu: %.12g rpm, %.12g there", i, cmd[i],
                  there);
        if (fabs(cmd[i] - there) >= 1e-6) {
            break;
        }
    }
    CHECK(pt_move_command_rpm(&r, 0.0) == 2500.0);    /* the clamp at the centre */
}

int main(void)
{
    test_a_constant_speed_ends_on_the_end_point();
    test_a_run_stepped_tick_by_tick_is_the_run_in_one_call();
    test_g96_per_revolution_commands_the_speed_where_each_tick_lands();
    return rt_check_report("test_motion");
}
