/* The simulated CNC's spindle drive (see spindle_drive.h). */
#include "spindle_drive.h"

#include <math.h>

/* One tick of the rate limiter: the command u followed where it is within one step of the
 * last output *prev, else a ramp from where it began (*from, its *m-th step, direction
 * *sign), ended where it reaches or passes the command. */
static double rate_limit_step(double u, double max_step, double *prev, double *from, double *m,
                              double *sign)
{
    /* a jump of exactly max_step between ticks is followed, not ramped */
    const double tol = max_step * (1.0 + 1e-12);
    double gap, r;
    if (*sign != 0.0) {
        r = *from + (*sign * max_step) * *m;
        if (*sign * (u - r) > 0.0) {
            *m += 1.0;
            *prev = r;
            return r;
        }
        *sign = 0.0;
    }
    gap = u - *prev;
    if (fabs(gap) <= tol) {
        *prev = u;
        return u;
    }
    *sign = gap > 0.0 ? 1.0 : -1.0;
    *from = *prev;
    r = *from + (*sign * max_step) * 1.0;
    *m = 2.0;
    *prev = r;
    return r;
}

void pt_rate_limit(const double *u, size_t n, double start, double max_step, double *y)
{
    double prev = start, from = 0.0, m = 1.0, sign = 0.0;
    size_t k;
    for (k = 0u; k < n; ++k) {
        y[k] = rate_limit_step(u[k], max_step, &prev, &from, &m, &sign);
    }
}

void pt_spindle_begin(pt_spindle_run_state *r, const pt_spindle_state *s)
{
    r->angle0_rev = s->angle_rev;
    r->sum_rpm = 0.0;
    r->angle_rev = s->angle_rev;
    r->drive_rpm = s->drive_rpm;
    r->ramp_from = 0.0;
    r->ramp_m = 1.0;
    r->ramp_sign = 0.0;
    r->ticks = s->ticks;
}

double pt_spindle_step(const pt_spindle_cfg *c, pt_spindle_run_state *r, double cmd_rpm,
                       double torque_n_m)
{
    const double v = cmd_rpm < -c->max_rpm ? -c->max_rpm
                     : (cmd_rpm > c->max_rpm ? c->max_rpm : cmd_rpm);
    const double drive = rate_limit_step(v, c->max_step_rpm, &r->drive_rpm, &r->ramp_from,
                                         &r->ramp_m, &r->ramp_sign);
    const double t = (double)(r->ticks + 1) * c->dt_s;
    double a = drive * c->speed_factor;
    if (c->ripple != 0.0 && c->ripple_w_rad_per_s != 0.0) {
        a = a * (1.0 + c->ripple * sin(c->ripple_w_rad_per_s * t));
    }
    if (c->sag_rpm_per_n_m != 0.0) {
        const double sag = c->sag_rpm_per_n_m * fabs(torque_n_m);
        const double sign = a > 0.0 ? 1.0 : (a < 0.0 ? -1.0 : 0.0);
        const double left = fabs(a) - sag;
        a = sign * (left > 0.0 ? left : 0.0);
    }
    r->ticks += 1;
    r->sum_rpm += a;
    r->angle_rev = r->angle0_rev + r->sum_rpm * (c->dt_s / 60.0);
    return a;
}

void pt_spindle_end(const pt_spindle_run_state *r, pt_spindle_state *s)
{
    s->drive_rpm = r->drive_rpm;
    s->angle_rev = r->angle_rev;
    s->ticks = r->ticks;
}

void pt_spindle_run(const pt_spindle_cfg *c, pt_spindle_state *s, size_t n,
                    const double *cmd_rpm, size_t n_cmd, const double *torque_n_m,
                    size_t n_torque, double *time_s, double *rpm, double *angle_rev,
                    double *drive_rpm)
{
    pt_spindle_run_state r;
    size_t k;
    pt_spindle_begin(&r, s);
    for (k = 0u; k < n; ++k) {
        rpm[k] = pt_spindle_step(c, &r, cmd_rpm[n_cmd == 1u ? 0u : k],
                                 torque_n_m[n_torque == 1u ? 0u : k]);
        time_s[k] = (double)r.ticks * c->dt_s;
        angle_rev[k] = r.angle_rev;
        drive_rpm[k] = r.drive_rpm;
    }
    pt_spindle_end(&r, s);
}
