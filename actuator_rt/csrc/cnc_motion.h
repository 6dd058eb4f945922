/* The mock CNC's motion along one programmed move, with the spindle drive it depends on
 * (software in the loop only: spindle_sync/mock_cnc.py's _Motion runs its moves here).
 *
 * The tool is s mm along the move's path (a line, or an arc whose radius changes linearly
 * with the angle), its point is the path's formula at s (the last tick lands exactly on the
 * end point).  The rate is either a constant path speed v (rapid, per minute, inverse time):
 * s[k] = s0 + v dt k; or a feed per revolution f: v[k] = min(f |rpm[k]| / 60, v_max) and
 * s[k] = s0 + (v[0] + ... + v[k]) dt, the spindle run alongside.  The spindle's command is the
 * G97 speed, or under G96 the surface speed at the tool's diameter 2 |x|, clipped: under G96
 * with a feed per revolution the speed depends on the diameter and the diameter on the
 * distance fed, so each tick's position is solved with that tick's own speed (a fixed point,
 * to 1e-9 mm).  The floating-point operations of the other modes are those of the NumPy
 * statement the mock CNC had, so both round alike.  No allocation. */
#ifndef PT_CNC_MOTION_H
#define PT_CNC_MOTION_H

#include <stddef.h>

#include "spindle_drive.h"

typedef struct {
    double x0_mm, z0_mm;    /* start (radius, Z) */
    double x1_mm, z1_mm;    /* end */
    double length_mm;       /* path length (> 0) */
    int arc;                /* 0: a line */
    int clockwise;          /* arcs */
    double cx_mm, cz_mm;    /* arc centre */
    double r0_mm, r1_mm;    /* arc radius at the start and at the end */
    double a0_rad;          /* the start's angle about the centre, atan2(x - cx, z - cz) */
    double sweep_rad;       /* the angle swept (> 0) */
} pt_move_path;

typedef struct {
    int per_rev;             /* 1: a feed per revolution; 0: a constant path speed */
    double speed_mm_per_s;   /* the constant path speed (> 0) */
    double feed_mm_per_rev;  /* the feed per revolution */
    double vmax_mm_per_s;    /* the rapid rate: the most a feed per revolution may go */
    int css;                 /* 1: G96, the command follows the diameter */
    double value;            /* G97: the speed, rpm; G96: the surface speed, m/min (signed) */
    double limit_rpm;        /* the command's clip (G96 clamp, machine limit), rpm */
} pt_move_rate;

typedef struct {
    double *x_mm, *z_mm;        /* the tool's point per tick */
    double *speed_mm_per_s;     /* its path speed */
    double *cmd_rpm;            /* the spindle command */
    double *rpm;                /* the spindle's actual speed */
    double *angle_rev;          /* the spindle's angle */
} pt_move_out;

/* The command at a diameter, rpm (G97: the speed; G96: V 1000 / (pi d), 0 at 0 m/min and
 * 0 mm), clipped to +-limit_rpm. */
double pt_move_command_rpm(const pt_move_rate *r, double diameter_mm);

/* The path's points s_mm[i] mm along it (0 <= s <= length). */
void pt_move_points(const pt_move_path *p, const double *s_mm, size_t n, double *x_mm,
                    double *z_mm);

/* Up to n ticks of the move from s_done_mm along it (< length): returns the ticks used, k
 * (the move finishes on the k-th when *finished); *s_done_mm and the spindle *s follow.
 * x_now_mm is the tool's radius now (the G97/G96 command of a feed per revolution held from
 * it), last_rpm the spindle's last actual speed (the first G96 guess).  torque_n_m holds one
 * value (n_torque = 1) or n. */
size_t pt_move_run(const pt_move_path *p, const pt_move_rate *r, const pt_spindle_cfg *sc,
                   pt_spindle_state *s, double *s_done_mm, double x_now_mm, double last_rpm,
                   size_t n, const double *torque_n_m, size_t n_torque, const pt_move_out *o,
                   int *finished);

#endif
