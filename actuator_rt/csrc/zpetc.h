/* ZPETC feedforward (Tomizuka): a reference prefilter fed by set-point preview.
 *
 * The prefilter sees the set-point P ticks ahead, w(k) = r(k + P), and produces the reference
 * of the feedback loop:
 *   D(q) rff(k) = C(q) w(k)
 * C holds Ac(q) B-*(q) / B-(1)^2 (poles of the closed loop, phase-compensated non-cancellable
 * zeros), D the cancellable zeros (1 when there are none).
 * Download block: [P, nc, nd, C[0..nc-1], D[0..nd-1]], 0 <= P <= RT_MAX_PREVIEW,
 * 1 <= nc, nd <= RT_MAX_POLY, D[0] != 0.  Law (this order):
 *   acc = sum_j C[j] w(k-j) - sum_{i>=1} D[i] rff(k-i);  rff(k) = acc / D[0]
 */
#ifndef RT_ZPETC_H
#define RT_ZPETC_H

#include "rt_types.h"

typedef struct {
    int preview, nc, nd;
    double C[RT_MAX_POLY], D[RT_MAX_POLY];
    rt_hist wh; /* window[j] = w(k-j) */
    rt_hist fh; /* window[i] = rff(k-1-i) */
} rt_zpetc;

rt_status rt_zpetc_load(rt_zpetc *c, const double *w, size_t n);
void rt_zpetc_reset(rt_zpetc *c);
double rt_zpetc_step(rt_zpetc *c, double r_ahead);

#endif
