#include "rst.h"

static int valid_count(double v)
{
    return rt_finite(v) && v >= 1.0 && v <= (double)RT_MAX_POLY && v == (double)(int)v;
}

rt_status rt_rst_load(rt_rst *c, const double *w, size_t n)
{
    int i, nr, ns, nt;
    if (n < 3) {
        return RT_ERR_SIZE;
    }
    if (!valid_count(w[0]) || !valid_count(w[1]) || !valid_count(w[2])) {
        return RT_ERR_SIZE;
    }
    nr = (int)w[0];
    ns = (int)w[1];
    nt = (int)w[2];
    if (n != (size_t)(3 + nr + ns + nt)) {
        return RT_ERR_SIZE;
    }
    if (!rt_all_finite(w, n) || w[3] == 0.0) {
        return RT_ERR_VALUE;
    }
    c->nr = nr;
    c->ns = ns;
    c->nt = nt;
    for (i = 0; i < RT_MAX_POLY; ++i) {
        c->R[i] = i < nr ? w[3 + i] : 0.0;
        c->S[i] = i < ns ? w[3 + nr + i] : 0.0;
        c->T[i] = i < nt ? w[3 + nr + ns + i] : 0.0;
    }
    rt_rst_reset(c);
    return RT_OK;
}

void rt_rst_reset(rt_rst *c)
{
    rt_hist_fill(&c->uh, 0.0);
    rt_hist_fill(&c->yh, 0.0);
    rt_hist_fill(&c->rh, 0.0);
}

double rt_rst_step(rt_rst *c, double r, double y, double u_min, double u_max)
{
    int i;
    double acc = 0.0;
    double u;
    const double *rh, *yh, *uh;
    rt_hist_push(&c->rh, r);
    rt_hist_push(&c->yh, y);
    rh = rt_hist_window(&c->rh);
    yh = rt_hist_window(&c->yh);
    uh = rt_hist_window(&c->uh);
    for (i = 0; i < c->nt; ++i) {
        acc += c->T[i] * rh[i];
    }
    for (i = 0; i < c->ns; ++i) {
        acc -= c->S[i] * yh[i];
    }
    for (i = 1; i < c->nr; ++i) {
        acc -= c->R[i] * uh[i - 1];
    }
    u = rt_clamp(acc / c->R[0], u_min, u_max);
    rt_hist_push(&c->uh, u);
    return u;
}
