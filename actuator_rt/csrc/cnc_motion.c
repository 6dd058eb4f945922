/* The mock CNC's motion along one programmed move (see cnc_motion.h). */
#include "cnc_motion.h"

#include <math.h>

/* within this of its length a move is done (the mock CNC's rule) */
#define MOVE_END_TOL_MM 1e-12
/* the G96 feed per revolution's fixed point: settled within this, or after this many passes */
#define CSS_SETTLED_MM 1e-9
#define CSS_PASSES 8
/* math.pi, the double nearest pi (C99 has no M_PI) */
#define MOVE_PI 3.141592653589793

double pt_move_command_rpm(const pt_move_rate *r, double diameter_mm)
{
    double n = r->css ? r->value * 1000.0 / (MOVE_PI * diameter_mm) : r->value;
    if (n != n) {
        n = 0.0;    /* 0 m/min at 0 mm */
    }
    return n < -r->limit_rpm ? -r->limit_rpm : (n > r->limit_rpm ? r->limit_rpm : n);
}

/* The path's fraction and, for an arc, its angle and radius s mm along it (s <= length). */
static double move_frac(const pt_move_path *p, double s_mm, double *a_rad, double *r_mm)
{
    const double frac = s_mm / p->length_mm;
    if (p->arc) {
        *a_rad = p->clockwise ? p->a0_rad - frac * p->sweep_rad : p->a0_rad + frac * p->sweep_rad;
        *r_mm = p->r0_mm + frac * (p->r1_mm - p->r0_mm);
    }
    return frac;
}

static double move_x(const pt_move_path *p, double frac, double a_rad, double r_mm)
{
    return p->arc ? p->cx_mm + r_mm * sin(a_rad) : p->x0_mm + frac * (p->x1_mm - p->x0_mm);
}

/* The path's point s mm along it (s <= length). */
static void move_point(const pt_move_path *p, double s_mm, double *x_mm, double *z_mm)
{
    double a = 0.0, r = 0.0;
    const double frac = move_frac(p, s_mm, &a, &r);
    *x_mm = move_x(p, frac, a, r);
    *z_mm = p->arc ? p->cz_mm + r * cos(a) : p->z0_mm + frac * (p->z1_mm - p->z0_mm);
}

void pt_move_points(const pt_move_path *p, const double *s_mm, size_t n, double *x_mm,
                    double *z_mm)
{
    size_t i;
    for (i = 0u; i < n; ++i) {
        move_point(p, s_mm[i], &x_mm[i], &z_mm[i]);
    }
}

/* Its X alone: the G96 fixed point needs no Z (no cos for an arc). */
static double move_point_x(const pt_move_path *p, double s_mm)
{
    double a = 0.0, r = 0.0;
    const double frac = move_frac(p, s_mm, &a, &r);
    return move_x(p, frac, a, r);
}

static double feed_speed(const pt_move_rate *r, double rpm)
{
    const double v = r->feed_mm_per_rev * fabs(rpm) / 60.0;
    return v < r->vmax_mm_per_s ? v : r->vmax_mm_per_s;
}

/* Tick k's point s mm along; the move's end point exactly on its last tick. */
static void move_place(const pt_move_path *p, const pt_move_out *o, size_t k, double s_mm,
                       int last)
{
    if (last) {
        o->x_mm[k] = p->x1_mm;
        o->z_mm[k] = p->z1_mm;
    } else {
        move_point(p, s_mm < p->length_mm ? s_mm : p->length_mm, &o->x_mm[k], &o->z_mm[k]);
    }
}

static size_t move_constant(const pt_move_path *p, const pt_move_rate *r,
                            const pt_spindle_cfg *sc, pt_spindle_run_state *run,
                            double *s_done_mm, size_t n, const double *torque_n_m,
                            size_t n_torque, const pt_move_out *o, int *finished)
{
    const double vdt = r->speed_mm_per_s * sc->dt_s;
    const double ticks = ceil((p->length_mm - *s_done_mm) / vdt - 1e-9);
    const size_t need = ticks < 1.0 ? 1u : (ticks <= (double)n ? (size_t)ticks : n + 1u);
    const size_t k = need < n ? need : n;
    const double held = pt_move_command_rpm(r, 0.0);
    double s = *s_done_mm;
    size_t i;
    *finished = k == need;
    for (i = 0u; i < k; ++i) {
        s = *s_done_mm + vdt * (double)(i + 1u);
        move_place(p, o, i, s, *finished && i + 1u == k);
        o->speed_mm_per_s[i] = r->speed_mm_per_s;
        o->cmd_rpm[i] = r->css ? pt_move_command_rpm(r, 2.0 * fabs(o->x_mm[i])) : held;
        o->rpm[i] = pt_spindle_step(sc, run, o->cmd_rpm[i], torque_n_m[n_torque == 1u ? 0u : i]);
        o->angle_rev[i] = run->angle_rev;
    }
    *s_done_mm = s < p->length_mm ? s : p->length_mm;
    return k;
}

/* The G96 command of the tick after sum_v (speeds summed so far): the diameter where that
 * tick's own speed takes the tool, from a first guess at speed v_guess. */
static double css_command(const pt_move_path *p, const pt_move_rate *r,
                          const pt_spindle_cfg *sc, const pt_spindle_run_state *run,
                          double s_done_mm, double sum_v, double v_guess, double torque_n_m)
{
    double s = s_done_mm + (sum_v + v_guess) * sc->dt_s;
    double x = move_point_x(p, s < p->length_mm ? s : p->length_mm);
    int pass;
    for (pass = 0; pass < CSS_PASSES; ++pass) {
        pt_spindle_run_state trial = *run;
        const double v = feed_speed(r, pt_spindle_step(sc, &trial,
                                                       pt_move_command_rpm(r, 2.0 * fabs(x)),
                                                       torque_n_m));
        double xn;
        s = s_done_mm + (sum_v + v) * sc->dt_s;
        xn = move_point_x(p, s < p->length_mm ? s : p->length_mm);
        if (fabs(xn - x) < CSS_SETTLED_MM) {
            x = xn;
            break;
        }
        x = xn;
    }
    return pt_move_command_rpm(r, 2.0 * fabs(x));
}

static size_t move_per_rev(const pt_move_path *p, const pt_move_rate *r,
                           const pt_spindle_cfg *sc, pt_spindle_run_state *run,
                           double *s_done_mm, double x_now_mm, double last_rpm, size_t n,
                           const double *torque_n_m, size_t n_torque, const pt_move_out *o,
                           int *finished)
{
    const double held = pt_move_command_rpm(r, 2.0 * fabs(x_now_mm));
    const double end = p->length_mm - MOVE_END_TOL_MM;
    double sum_v = 0.0, v = feed_speed(r, last_rpm), s = *s_done_mm;
    size_t i;
    *finished = 0;
    for (i = 0u; i < n && !*finished; ++i) {
        const double torque = torque_n_m[n_torque == 1u ? 0u : i];
        o->cmd_rpm[i] = r->css ? css_command(p, r, sc, run, *s_done_mm, sum_v, v, torque)
                               : held;
        o->rpm[i] = pt_spindle_step(sc, run, o->cmd_rpm[i], torque);
        o->angle_rev[i] = run->angle_rev;
        v = feed_speed(r, o->rpm[i]);
        o->speed_mm_per_s[i] = v;
        sum_v += v;
        s = *s_done_mm + sum_v * sc->dt_s;
        *finished = s >= end;
        move_place(p, o, i, s, *finished);
    }
    *s_done_mm = s < p->length_mm ? s : p->length_mm;
    return i;
}

size_t pt_move_run(const pt_move_path *p, const pt_move_rate *r, const pt_spindle_cfg *sc,
                   pt_spindle_state *s, double *s_done_mm, double x_now_mm, double last_rpm,
                   size_t n, const double *torque_n_m, size_t n_torque, const pt_move_out *o,
                   int *finished)
{
    pt_spindle_run_state run;
    size_t k;
    pt_spindle_begin(&run, s);
    if (r->per_rev) {
        k = move_per_rev(p, r, sc, &run, s_done_mm, x_now_mm, last_rpm, n, torque_n_m,
                         n_torque, o, finished);
    } else {
        k = move_constant(p, r, sc, &run, s_done_mm, n, torque_n_m, n_torque, o, finished);
    }
    pt_spindle_end(&run, s);
    return k;
}
