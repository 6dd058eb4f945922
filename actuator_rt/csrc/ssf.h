/* State feedback servo with a full-state and disturbance observer, in executable form.
 *
 * The host folds the plant model (Phi, Gamma, C), the observer gains (K, Kw), the feedback
 * gains (L, Lw) and the reference model with its feedforward into:
 *   u(k)    = Cm xm(k) + dr r(k) - Ca xa(k) - dy y(k)          (u = L (xm - x) - Lw w + uff)
 *   xa(k+1) = Fa xa(k) + Ga u(k) + Ha y(k)                     (observer, disturbance states included)
 *   xm(k+1) = Fm xm(k) + Gm r(k)                               (reference model and feedforward)
 * where u(k) in the updates is the clamped command the amplifier received (anti-windup: the
 * observer tracks what the plant really got).  dy != 0 expresses a current estimator.
 * Download block: [na, nm, Fa (na*na, row-major), Ga, Ha, Ca, Fm (nm*nm), Gm, Cm, dr, dy],
 * 1 <= na <= RT_MAX_STATES, 0 <= nm <= RT_MAX_STATES.  Sums run in index order.
 * Each update is kept as the columns of [Fa | Ga | Ha] (and [Fm | Gm]) applied to the state with
 * its inputs appended ([xa, u, y] and [xm, r]): row i's sum is accumulated column by
 * column from +0.0, exactly the dense row-major product's order, so the rows are independent
 * lanes that the compiler runs two at a time (SSE2) in registers.  Zero entries are summed as
 * the dense product sums them.  The rows are computed in whole pairs: a spare row past na (nm)
 * is zero and lands in an input slot, which the next step writes before reading it.
 */
#ifndef RT_SSF_H
#define RT_SSF_H

#include "rt_types.h"

typedef struct {
    int na, nm;
    /* ua[j][i] = Fa[i][j] (j < na), ua[na][i] = Ga[i], ua[na + 1][i] = Ha[i]; um likewise with Fm
     * and Gm.  Rows i >= na (nm) are zero. */
    double ua[RT_MAX_STATES + 2][RT_MAX_STATES];
    double um[RT_MAX_STATES + 1][RT_MAX_STATES];
    double Ca[RT_MAX_STATES], Cm[RT_MAX_STATES];
    double dr, dy;
    /* the states, then room for this tick's inputs: xa[0..na) then u, y; xm[0..nm) then r */
    double xa[RT_MAX_STATES + 2], xm[RT_MAX_STATES + 1];
} rt_ssf;

size_t rt_ssf_block_len(int na, int nm);
rt_status rt_ssf_load(rt_ssf *c, const double *w, size_t n);
void rt_ssf_reset(rt_ssf *c);
double rt_ssf_step(rt_ssf *c, double r, double y, double u_min, double u_max);

#endif
