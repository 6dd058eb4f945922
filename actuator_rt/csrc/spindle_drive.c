/* The simulated CNC's spindle drive (see spindle_drive.h). */
#include "spindle_drive.h"

#include <math.h>

void pt_rate_limit(const double *u, size_t n, double start, double max_step, double *y)
{
    /* a jump of exactly max_step between ticks is followed, not ramped */
    const double tol = max_step * (1.0 + 1e-12);
    double prev = start;
    size_t k = 0u;
    while (k < n) {
        const double gap = u[k] - prev;
        if (fabs(gap) <= tol) {
            /* follow the command up to the next jump larger than one step */
            size_t j = k;
            do {
                y[j] = u[j];
                ++j;
            } while (j < n && !(fabs(u[j] - u[j - 1u]) > tol));
            prev = u[j - 1u];
            k = j;
        } else {
            /* ramp from prev until the ramp reaches (or passes) the command */
            const double s = gap > 0.0 ? 1.0 : -1.0;
            const double step = s * max_step;
            size_t i = k;
            double m = 1.0;
            while (i < n) {
                const double r = prev + step * m;
                if (s * (u[i] - r) <= 0.0) {
                    break;
                }
                y[i++] = r;
                m += 1.0;
            }
            if (i > k) {
                prev = y[i - 1u];
            }
            k = i;
        }
    }
}

void pt_spindle_run(const pt_spindle_cfg *c, pt_spindle_state *s, size_t n,
                    const double *cmd_rpm, size_t n_cmd, const double *torque_n_m,
                    size_t n_torque, double *time_s, double *rpm, double *angle_rev,
                    double *drive_rpm)
{
    const double per_tick_rev = c->dt_s / 60.0;
    double sum = 0.0;
    size_t k;
    for (k = 0u; k < n; ++k) {
        const double v = cmd_rpm[n_cmd == 1u ? 0u : k];
        /* the clipped command, rate limited below in place */
        drive_rpm[k] = v < -c->max_rpm ? -c->max_rpm : (v > c->max_rpm ? c->max_rpm : v);
    }
    pt_rate_limit(drive_rpm, n, s->drive_rpm, c->max_step_rpm, drive_rpm);
    for (k = 0u; k < n; ++k) {
        const double t = (double)(s->ticks + (int64_t)k + 1) * c->dt_s;
        double a = drive_rpm[k] * c->speed_factor;
        if (c->ripple != 0.0 && c->ripple_w_rad_per_s != 0.0) {
            a = a * (1.0 + c->ripple * sin(c->ripple_w_rad_per_s * t));
        }
        if (c->sag_rpm_per_n_m != 0.0) {
            const double sag = c->sag_rpm_per_n_m * fabs(torque_n_m[n_torque == 1u ? 0u : k]);
            const double sign = a > 0.0 ? 1.0 : (a < 0.0 ? -1.0 : 0.0);
            const double left = fabs(a) - sag;
            a = sign * (left > 0.0 ? left : 0.0);
        }
        time_s[k] = t;
        rpm[k] = a;
        sum += a;
        angle_rev[k] = s->angle_rev + sum * per_tick_rev;
    }
    if (n > 0u) {
        s->drive_rpm = drive_rpm[n - 1u];
        s->angle_rev = angle_rev[n - 1u];
    }
    s->ticks += (int64_t)n;
}
