/* Polynomial RST controller: R(q) u(k) = T(q) r(k) - S(q) y(k), q the backward shift.
 *
 * Download block: [nr, ns, nt, R[0..nr-1], S[0..ns-1], T[0..nt-1]], each count 1..RT_MAX_POLY,
 * R[0] != 0.  Law (this order):
 *   acc = sum_i T[i] r(k-i) - sum_i S[i] y(k-i) - sum_{i>=1} R[i] u(k-i)
 *   u(k) = clamp(acc / R[0], u_min, u_max)
 * The u history holds the clamped command: the controller sees what the amplifier was given,
 * which is its anti-windup.
 */
#ifndef RT_RST_H
#define RT_RST_H

#include "rt_types.h"

typedef struct {
    int nr, ns, nt;
    double R[RT_MAX_POLY], S[RT_MAX_POLY], T[RT_MAX_POLY];
    rt_hist uh; /* window[i] = u(k-1-i) */
    rt_hist yh; /* window[i] = y(k-i), pushed at the step */
    rt_hist rh; /* window[i] = r(k-i) */
} rt_rst;

rt_status rt_rst_load(rt_rst *c, const double *w, size_t n);
void rt_rst_reset(rt_rst *c);
double rt_rst_step(rt_rst *c, double r, double y, double u_min, double u_max);

#endif
