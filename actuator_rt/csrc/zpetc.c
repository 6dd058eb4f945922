#include "zpetc.h"

static int is_int_in(double v, double lo, double hi)
{
    return rt_finite(v) && v >= lo && v <= hi && v == (double)(int)v;
}

rt_status rt_zpetc_load(rt_zpetc *c, const double *w, size_t n)
{
    int i, nc, nd;
    if (n < 3 || !is_int_in(w[0], 0.0, (double)RT_MAX_PREVIEW)
        || !is_int_in(w[1], 1.0, (double)RT_MAX_POLY) || !is_int_in(w[2], 1.0, (double)RT_MAX_POLY)) {
        return RT_ERR_SIZE;
    }
    nc = (int)w[1];
    nd = (int)w[2];
    if (n != (size_t)(3 + nc + nd)) {
        return RT_ERR_SIZE;
    }
    if (!rt_all_finite(w, n) || w[3 + nc] == 0.0) {
        return RT_ERR_VALUE;
    }
    c->preview = (int)w[0];
    c->nc = nc;
    c->nd = nd;
    for (i = 0; i < RT_MAX_POLY; ++i) {
        c->C[i] = i < nc ? w[3 + i] : 0.0;
        c->D[i] = i < nd ? w[3 + nc + i] : 0.0;
    }
    rt_zpetc_reset(c);
    return RT_OK;
}

void rt_zpetc_reset(rt_zpetc *c)
{
    rt_hist_fill(&c->wh, 0.0);
    rt_hist_fill(&c->fh, 0.0);
}

double rt_zpetc_step(rt_zpetc *c, double r_ahead)
{
    int i;
    double acc = 0.0;
    double f;
    const double *wh, *fh;
    rt_hist_push(&c->wh, r_ahead);
    wh = rt_hist_window(&c->wh);
    fh = rt_hist_window(&c->fh);
    for (i = 0; i < c->nc; ++i) {
        acc += c->C[i] * wh[i];
    }
    for (i = 1; i < c->nd; ++i) {
        acc -= c->D[i] * fh[i - 1];
    }
    f = acc / c->D[0];
    rt_hist_push(&c->fh, f);
    return f;
}
