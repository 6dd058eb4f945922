#include "rt_ctrl.h"

#include <math.h>

void rt_ctrl_init(rt_ctrl *c, double u_min, double u_max)
{
    c->kind = RT_CTRL_NONE;
    c->zpetc_on = 0;
    c->rep_on = 0;
    c->rep_learning = 1;
    c->zpetc_direct = 0;
    c->u_min = u_min;
    c->u_max = u_max;
    rt_pid_reset(&c->pid);
    rt_rst_reset(&c->rst);
    rt_ssf_reset(&c->ssf);
    rt_zpetc_reset(&c->zpetc);
    rt_rep_reset(&c->rep);
}

rt_status rt_ctrl_load_feedback(rt_ctrl *c, int kind, const double *w, size_t n)
{
    rt_status s;
    switch (kind) {
    case RT_CTRL_PID:
        s = rt_pid_load(&c->pid, w, n);
        break;
    case RT_CTRL_RST:
        s = rt_rst_load(&c->rst, w, n);
        break;
    case RT_CTRL_SSF:
        s = rt_ssf_load(&c->ssf, w, n);
        break;
    default:
        return RT_ERR_KIND;
    }
    if (s == RT_OK) {
        c->kind = kind;
    }
    return s;
}

rt_status rt_ctrl_load_zpetc(rt_ctrl *c, const double *w, size_t n)
{
    rt_status s = rt_zpetc_load(&c->zpetc, w, n);
    c->zpetc_on = s == RT_OK;
    return s;
}

rt_status rt_ctrl_load_repetitive(rt_ctrl *c, const double *w, size_t n)
{
    rt_status s = rt_rep_load(&c->rep, w, n);
    c->rep_on = s == RT_OK;
    return s;
}

void rt_ctrl_reset(rt_ctrl *c)
{
    rt_pid_reset(&c->pid);
    rt_rst_reset(&c->rst);
    rt_ssf_reset(&c->ssf);
    rt_zpetc_reset(&c->zpetc);
    rt_rep_reset(&c->rep);
}

/* x solving (I - F) x = b for an n x n F stored as rt_ssf's columns, F[i][j] =
 * col[j * RT_MAX_STATES + i]; 0, or -1 (singular or not finite: x untouched). */
static int ctrl_fixed_point(int n, const double *col, const double *b, double *x)
{
    double a[RT_MAX_STATES][RT_MAX_STATES + 1];
    double sol[RT_MAX_STATES];
    int i, j, k;
    for (i = 0; i < n; ++i) {
        for (j = 0; j < n; ++j) {
            a[i][j] = (i == j ? 1.0 : 0.0) - col[j * RT_MAX_STATES + i];
        }
        a[i][n] = b[i];
    }
    for (k = 0; k < n; ++k) {
        int p = k;
        double best = a[k][k] < 0.0 ? -a[k][k] : a[k][k];
        for (i = k + 1; i < n; ++i) {
            const double v = a[i][k] < 0.0 ? -a[i][k] : a[i][k];
            if (v > best) {
                best = v;
                p = i;
            }
        }
        if (!(best > 0.0)) {
            return -1;
        }
        if (p != k) {
            for (j = k; j <= n; ++j) {
                const double t = a[k][j];
                a[k][j] = a[p][j];
                a[p][j] = t;
            }
        }
        for (i = k + 1; i < n; ++i) {
            const double f = a[i][k] / a[k][k];
            for (j = k; j <= n; ++j) {
                a[i][j] = a[i][j] - f * a[k][j];
            }
        }
    }
    for (i = n - 1; i >= 0; --i) {
        double s = a[i][n];
        for (j = i + 1; j < n; ++j) {
            s -= a[i][j] * sol[j];
        }
        sol[i] = s / a[i][i];
        if (!rt_finite(sol[i])) {
            return -1;
        }
    }
    for (i = 0; i < n; ++i) {
        x[i] = sol[i];
    }
    return 0;
}

void rt_ctrl_init_at(rt_ctrl *c, double u, double y, double r)
{
    double b[RT_MAX_STATES];
    int i;
    switch (c->kind) {
    case RT_CTRL_PID:
        c->pid.i = u - c->pid.kp * (r - y);
        c->pid.d = 0.0;
        c->pid.y_prev = y;
        c->pid.started = 1;
        break;
    case RT_CTRL_RST:
        rt_hist_fill(&c->rst.uh, u);
        rt_hist_fill(&c->rst.yh, y);
        rt_hist_fill(&c->rst.rh, r);
        break;
    case RT_CTRL_SSF:
        for (i = 0; i < c->ssf.na; ++i) {
            /* Ga u + Ha y */
            b[i] = c->ssf.ua[c->ssf.na][i] * u + c->ssf.ua[c->ssf.na + 1][i] * y;
        }
        (void)ctrl_fixed_point(c->ssf.na, &c->ssf.ua[0][0], b, c->ssf.xa);
        for (i = 0; i < c->ssf.nm; ++i) {
            b[i] = c->ssf.um[c->ssf.nm][i] * r;   /* Gm r */
        }
        (void)ctrl_fixed_point(c->ssf.nm, &c->ssf.um[0][0], b, c->ssf.xm);
        break;
    default:
        break;
    }
    if (c->zpetc_on) {
        /* the prefilter at rest on r: it is not stepped while the loop is open */
        double sc = 0.0, sd = 0.0, f;
        for (i = 0; i < c->zpetc.nc; ++i) {
            sc += c->zpetc.C[i];
        }
        for (i = 0; i < c->zpetc.nd; ++i) {
            sd += c->zpetc.D[i];
        }
        f = sc * r / sd;
        if (!(sd != 0.0) || !rt_finite(f)) {
            f = r;
        }
        rt_hist_fill(&c->zpetc.wh, r);
        rt_hist_fill(&c->zpetc.fh, f);
    }
}

int rt_ctrl_preview(const rt_ctrl *c)
{
    return c->zpetc_on ? c->zpetc.preview : 0;
}

void rt_ctrl_step(rt_ctrl *c, double r_now, double r_ahead, double y, double phase_rev,
                  double rev_per_tick, int phase_valid, rt_ctrl_out *out)
{
    double r_loop = c->zpetc_on ? rt_zpetc_step(&c->zpetc, r_ahead) : r_now;
    if (c->zpetc_direct) {
        r_loop = r_now;
    }
    double corr = 0.0;
    double u;
    const int rep = c->rep_on && phase_valid;
    if (rep) {
        /* the table covers one revolution: the unwrapped phase reduced once, so both look-ups
         * below take locate()'s direct path */
        phase_rev = phase_rev - rt_floor(phase_rev);
        corr = rt_rep_read(&c->rep, phase_rev, rev_per_tick);
        if (c->rep.inject == RT_REP_INJECT_REFERENCE) {
            r_loop = r_loop + corr;
        }
    }
    switch (c->kind) {
    case RT_CTRL_PID:
        u = rt_pid_step(&c->pid, r_loop, y, c->u_min, c->u_max);
        break;
    case RT_CTRL_RST:
        u = rt_rst_step(&c->rst, r_loop, y, c->u_min, c->u_max);
        break;
    case RT_CTRL_SSF:
        u = rt_ssf_step(&c->ssf, r_loop, y, c->u_min, c->u_max);
        break;
    default:
        u = 0.0; /* nothing loaded: the amplifier holds the bias */
        break;
    }
    if (rep && c->rep.inject == RT_REP_INJECT_COMMAND) {
        u = rt_clamp(u + corr, c->u_min, c->u_max);
    }
    out->error = r_now - y;
    if (rep && c->rep_learning) {
        rt_rep_learn(&c->rep, phase_rev, out->error);
    }
    out->u = u;
    out->r_loop = r_loop;
    out->correction = corr;
}
