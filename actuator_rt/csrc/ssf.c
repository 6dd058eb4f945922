#include "ssf.h"

/* The n x n row-major matrix w as columns: col[j][i] = w[i * n + j]. */
static void ssf_load_columns(double (*col)[RT_MAX_STATES], const double *w, int n)
{
    int i, j;
    for (j = 0; j < n; ++j) {
        for (i = 0; i < n; ++i) {
            col[j][i] = w[i * n + j];
        }
    }
}

/* out[i] = sum_j col[j][i] in[j] over the ncols columns, for rows i < rows, each row's sum in
 * column order from +0.0 as the dense product's (the same operations, row by row).  rows is a
 * constant where this is inlined: the row loop unrolls into SSE2 pairs that stay in registers
 * over the column loop.  Rows past the matrix's own are zero: they write 0 to the slots after
 * the states, where rt_ssf_step puts the next tick's inputs before they are read. */
static inline void ssf_product(const double (*col)[RT_MAX_STATES], int ncols, const double *in,
                               int rows, double *out)
{
    double acc[RT_MAX_STATES];
    int i, j;
    for (i = 0; i < rows; ++i) {
        acc[i] = 0.0;
    }
    for (j = 0; j < ncols; ++j) {
        const double v = in[j];
        for (i = 0; i < rows; ++i) {
            acc[i] += col[j][i] * v;
        }
    }
    for (i = 0; i < rows; ++i) {
        out[i] = acc[i];
    }
}

/* ssf_product with the n rows rounded up to whole pairs, a constant in each case. */
static void ssf_update(const double (*col)[RT_MAX_STATES], int ncols, const double *in, int n,
                       double *out)
{
    switch ((n + 1) / 2) {
    case 0:
    case 1:
        ssf_product(col, ncols, in, 2, out);
        break;
    case 2:
        ssf_product(col, ncols, in, 4, out);
        break;
    case 3:
        ssf_product(col, ncols, in, 6, out);
        break;
    case 4:
        ssf_product(col, ncols, in, 8, out);
        break;
    case 5:
        ssf_product(col, ncols, in, 10, out);
        break;
    default:
        ssf_product(col, ncols, in, RT_MAX_STATES, out);
        break;
    }
}

size_t rt_ssf_block_len(int na, int nm)
{
    return (size_t)(2 + na * na + 3 * na + nm * nm + 2 * nm + 2);
}

rt_status rt_ssf_load(rt_ssf *c, const double *w, size_t n)
{
    int i, j, na, nm;
    const double *p;
    if (n < 2 || !rt_finite(w[0]) || !rt_finite(w[1]) || w[0] < 1.0 || w[1] < 0.0
        || w[0] > (double)RT_MAX_STATES || w[1] > (double)RT_MAX_STATES
        || w[0] != (double)(int)w[0] || w[1] != (double)(int)w[1]) {
        return RT_ERR_SIZE;
    }
    na = (int)w[0];
    nm = (int)w[1];
    if (n != rt_ssf_block_len(na, nm)) {
        return RT_ERR_SIZE;
    }
    if (!rt_all_finite(w, n)) {
        return RT_ERR_VALUE;
    }
    c->na = na;
    c->nm = nm;
    for (j = 0; j < RT_MAX_STATES + 2; ++j) {
        for (i = 0; i < RT_MAX_STATES; ++i) {
            c->ua[j][i] = 0.0;
            if (j < RT_MAX_STATES + 1) {
                c->um[j][i] = 0.0;
            }
        }
    }
    p = w + 2;
    ssf_load_columns(c->ua, p, na);
    p += na * na;
    for (i = 0; i < RT_MAX_STATES; ++i) {
        c->ua[na][i] = i < na ? p[i] : 0.0;
        c->ua[na + 1][i] = i < na ? p[na + i] : 0.0;
        c->Ca[i] = i < na ? p[2 * na + i] : 0.0;
    }
    p += 3 * na;
    ssf_load_columns(c->um, p, nm);
    p += nm * nm;
    for (i = 0; i < RT_MAX_STATES; ++i) {
        c->um[nm][i] = i < nm ? p[i] : 0.0;
        c->Cm[i] = i < nm ? p[nm + i] : 0.0;
    }
    p += 2 * nm;
    c->dr = p[0];
    c->dy = p[1];
    rt_ssf_reset(c);
    return RT_OK;
}

void rt_ssf_reset(rt_ssf *c)
{
    int i;
    for (i = 0; i < RT_MAX_STATES + 2; ++i) {
        c->xa[i] = 0.0;
    }
    for (i = 0; i < RT_MAX_STATES + 1; ++i) {
        c->xm[i] = 0.0;
    }
}

double rt_ssf_step(rt_ssf *c, double r, double y, double u_min, double u_max)
{
    double acc = 0.0;
    double u;
    int i;
    const int na = c->na, nm = c->nm;
    for (i = 0; i < nm; ++i) {
        acc += c->Cm[i] * c->xm[i];
    }
    acc += c->dr * r;
    for (i = 0; i < na; ++i) {
        acc -= c->Ca[i] * c->xa[i];
    }
    acc -= c->dy * y;
    u = rt_clamp(acc, u_min, u_max);
    /* the inputs after the states (the slots the last update's spare rows overwrote) */
    c->xa[na] = u;
    c->xa[na + 1] = y;
    /* the cast: C99 does not convert double (*)[N] to const double (*)[N] by itself */
    ssf_update((const double (*)[RT_MAX_STATES])c->ua, na + 2, c->xa, na, c->xa);
    c->xm[nm] = r;
    ssf_update((const double (*)[RT_MAX_STATES])c->um, nm + 1, c->xm, nm, c->xm);
    return u;
}
