/* The simulated CNC's spindle drive, stepped in chunks of loop ticks (software in the loop
 * only: the mock CNC of a dry run, spindle_sync/spindle.py's SpindleModel, calls it).  Per tick
 * k of period dt_s:
 *
 *   drive[k]  = the command clipped to +-max_rpm, rate limited to max_step_rpm per tick
 *               (pt_rate_limit: the command is followed where it moves by at most one step,
 *               ramped at the limit elsewhere, each ramp counted from where it began)
 *   actual[k] = drive[k] speed_factor (1 + ripple sin(ripple_w t_k)), then the load sag
 *               sign(actual) max(|actual| - sag |torque[k]|, 0) (never through zero)
 *   angle[k]  = angle0 + (actual[0] + ... + actual[k]) dt_s / 60
 *
 * with t_k = (ticks + k + 1) dt_s.  The operations and their order are those of the NumPy
 * statement of the model, so both round alike.  No allocation. */
#ifndef PT_SPINDLE_DRIVE_H
#define PT_SPINDLE_DRIVE_H

#include <stddef.h>
#include <stdint.h>

typedef struct {
    double max_rpm;           /* command limit, rpm */
    double max_step_rpm;      /* largest change of the drive per tick, rpm (> 0) */
    double speed_factor;      /* 1 + speed error / 100 */
    double ripple;            /* ripple amplitude / 100; 0: none */
    double ripple_w_rad_per_s;/* 2 pi ripple frequency, rad/s */
    double sag_rpm_per_n_m;   /* load sag, rpm per N m; 0: none */
    double dt_s;              /* tick period, s */
} pt_spindle_cfg;

typedef struct {
    double drive_rpm;   /* the drive's speed at the last tick stepped, rpm */
    double angle_rev;   /* the spindle angle at the last tick stepped, rev */
    int64_t ticks;      /* ticks stepped */
} pt_spindle_state;

/* One run of the drive (one call of pt_spindle_run, or ticks stepped one at a time by a
 * caller that decides each tick's command from the last, like the mock CNC's G96 feed per
 * revolution).  A ramp and the angle's sum are counted from the start of the run, so a run
 * stepped tick by tick rounds exactly like the same run in one call.  Plain data: a trial
 * tick is a copy. */
typedef struct {
    double angle0_rev;  /* the angle where the run began, rev */
    double sum_rpm;     /* actual speeds summed over the run, rpm */
    double angle_rev;   /* the angle after the last tick, rev */
    double drive_rpm;   /* the drive's speed at the last tick, rpm */
    double ramp_from;   /* where the present ramp began, rpm */
    double ramp_m;      /* steps of it taken + 1 */
    double ramp_sign;   /* its direction; 0: no ramp */
    int64_t ticks;      /* ticks stepped before this run and in it */
} pt_spindle_run_state;

void pt_spindle_begin(pt_spindle_run_state *r, const pt_spindle_state *s);

/* One tick at command cmd_rpm and cutting torque torque_n_m: returns the actual speed, rpm
 * (the angle and the drive's speed after it are in *r). */
double pt_spindle_step(const pt_spindle_cfg *c, pt_spindle_run_state *r, double cmd_rpm,
                       double torque_n_m);

/* The drive's state after the run's last tick. */
void pt_spindle_end(const pt_spindle_run_state *r, pt_spindle_state *s);

/* y[k] = clip(u[k], y[k-1] - max_step, y[k-1] + max_step), y[-1] = start, the way the
 * vectorised model computes it (see above). */
void pt_rate_limit(const double *u, size_t n, double start, double max_step, double *y);

/* n ticks.  cmd_rpm and torque_n_m hold n values, or one (n_cmd / n_torque = 1: held); the
 * outputs hold n (drive_rpm may alias nothing else). */
void pt_spindle_run(const pt_spindle_cfg *c, pt_spindle_state *s, size_t n,
                    const double *cmd_rpm, size_t n_cmd, const double *torque_n_m,
                    size_t n_torque, double *time_s, double *rpm, double *angle_rev,
                    double *drive_rpm);

#endif
