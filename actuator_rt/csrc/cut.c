/* The workpiece and the cutting force of a dry run (see cut.h). */
#include "cut.h"

#include <math.h>

#define CUT_MAX_UNDER 4096   /* stations under the tool: pt_cut_init refuses more */

static int cut_uint(double v, double lo, double hi, uint32_t *out)
{
    if (!rt_finite(v) || v < lo || v > hi) {
        return 0;
    }
    *out = (uint32_t)v;
    return (double)*out == v;
}

rt_status pt_cut_init(pt_cut *c, const double *w, size_t n, double *r_mm, double *before_pass_mm,
                      int64_t *last_pass, double *lead_top_mm)
{
    uint32_t bins, stations, sub;
    if (n != PT_CUT_CFG_BLOCK_LEN) {
        return RT_ERR_SIZE;
    }
    if (!rt_all_finite(w, n) || !cut_uint(w[PT_CUT_CFG_BINS_PER_REV], 4.0, 1048576.0, &bins)
        || !cut_uint(w[PT_CUT_CFG_N_STATIONS], 1.0, 1048576.0, &stations)
        || !cut_uint(w[PT_CUT_CFG_SUB_SAMPLES], 1.0, 64.0, &sub)
        || !(w[PT_CUT_CFG_STATION_WIDTH_MM] > 0.0) || !(w[PT_CUT_CFG_TOOL_WIDTH_MM] > 0.0)
        || !(w[PT_CUT_CFG_EDGE_CHIP_UM] > 0.0) || !(w[PT_CUT_CFG_TOP_MM] > 0.0)
        || (double)bins * (double)stations > 268435456.0
        || w[PT_CUT_CFG_TOOL_WIDTH_MM] / w[PT_CUT_CFG_STATION_WIDTH_MM] + 2.0 > (double)CUT_MAX_UNDER
        || r_mm == NULL || before_pass_mm == NULL || last_pass == NULL || lead_top_mm == NULL) {
        return RT_ERR_VALUE;
    }
    c->bins = bins;
    c->stations = stations;
    c->station_width_mm = w[PT_CUT_CFG_STATION_WIDTH_MM];
    c->z_start_mm = w[PT_CUT_CFG_Z_START_MM];
    c->half_tool_mm = 0.5 * w[PT_CUT_CFG_TOOL_WIDTH_MM];
    c->z_lo_mm = c->z_start_mm;
    c->z_hi_mm = c->z_start_mm + (double)stations * c->station_width_mm;
    c->force_on = w[PT_CUT_CFG_FORCE_ON] != 0.0;
    c->kt = w[PT_CUT_CFG_KT_N_PER_MM2];
    c->kte = w[PT_CUT_CFG_KTE_N_PER_MM];
    c->kf = w[PT_CUT_CFG_KF];
    c->kfe = w[PT_CUT_CFG_KFE_N_PER_MM];
    c->edge_chip_um = w[PT_CUT_CFG_EDGE_CHIP_UM];
    c->top_mm = w[PT_CUT_CFG_TOP_MM];
    c->r_mm = r_mm;
    c->before_pass_mm = before_pass_mm;
    c->last_pass = last_pass;
    c->lead_top_mm = lead_top_mm;
    c->have_prev = 0;
    c->have_prev2 = 0;
    c->prev_angle_rev = 0.0;
    c->prev_radius_mm = 0.0;
    c->prev2_radius_mm = 0.0;
    c->sub_samples = sub;
    pt_cut_touched_reset(c);
    return RT_OK;
}

void pt_cut_blank_ring(uint32_t bins, double radius_mm, double ecc_mm, double ecc_phase_deg,
                       double *ring_mm)
{
    const double pi = 3.14159265358979323846;
    uint32_t i;
    for (i = 0; i < bins; ++i) {
        double deg = ((double)i + 0.5) * (360.0 / (double)bins) - ecc_phase_deg;
        double psi = deg * (pi / 180.0);
        double s = ecc_mm * sin(psi);
        ring_mm[i] = ecc_mm * cos(psi) + sqrt(radius_mm * radius_mm - s * s);
    }
}

void pt_cut_break_path(pt_cut *c)
{
    c->have_prev = 0;
    c->have_prev2 = 0;
}

void pt_cut_touched_reset(pt_cut *c)
{
    c->touched_lo = c->stations;
    c->touched_hi = 0u;
}

/* floor(x) and ceil(x) as integers, for x where (int64_t)floor(x) is defined (|x| < 2^63: an
 * angle within 2^63 / bins_per_rev revolutions, a position within 2^63 stations), without a call
 * into libm (the build targets plain SSE2, which has no rounding instruction, and a call spills
 * every live floating-point register).  Truncation is exact there, and a double that large is an
 * integer already. */
static int64_t cut_floor_i64(double x)
{
    const int64_t t = (int64_t)x;
    return (double)t > x ? t - 1 : t;
}

static int64_t cut_ceil_i64(double x)
{
    const int64_t t = (int64_t)x;
    return (double)t < x ? t + 1 : t;
}

/* A global bin g = pass * bins + bin (pass = the revolution, floor(g / bins)). */
typedef struct {
    int64_t pass;
    size_t bin;
} cut_bin_at;

static cut_bin_at cut_bin_of(int64_t g, int64_t nb)
{
    cut_bin_at b;
    b.pass = rt_floor_div(g, nb);
    b.bin = (size_t)(g - b.pass * nb);
    return b;
}

/* The bin steps bins away from at (|steps| <= nb), without a division. */
static cut_bin_at cut_bin_step(cut_bin_at at, int64_t steps, int64_t nb)
{
    int64_t bin = (int64_t)at.bin + steps;
    if (bin < 0) {
        bin += nb;
        --at.pass;
    } else if (bin >= nb) {
        bin -= nb;
        ++at.pass;
    }
    at.bin = (size_t)bin;
    return at;
}

/* The tool radius between two ticks: a cubic Hermite segment in s = 0 (the tick before) .. 1
 * (this tick), slopes per tick from the ticks around it, so the surface follows the
 * actuator's continuous motion rather than chords of it. */
typedef struct {
    double r0, r1, m0, m1;
} cut_path;

static double cut_path_at(const cut_path *p, double s)
{
    /* as an increment on r0, so a tool at rest stays exactly where it is */
    const double s2 = s * s, s3 = s2 * s;
    return p->r0 + (p->r1 - p->r0) * (3.0 * s2 - 2.0 * s3) + p->m0 * (s3 - 2.0 * s2 + s)
           + p->m1 * (s3 - s2);
}

/* The stations the flat tip overlaps this tick: s0 .. s0 + n - 1, by how much (mm).  Only the
 * two end stations can be partly under it; every station between overlaps [st, st + 1] whole,
 * and (st + 1 - st) * station_width_mm is exactly station_width_mm, so mid_mm is the very double
 * the per-station formula gives (the chip's products stay bit for bit the same). */
typedef struct {
    uint32_t s0, n;
    double first_mm, mid_mm, last_mm;
} cut_tool_span;

/* Station st's overlap with the tip over [lo, hi] (station units), in mm; 0 when it is not under
 * it (touched at one edge only, or not at all). */
static int cut_overlap(const pt_cut *c, double lo, double hi, uint32_t st, double *overlap_mm)
{
    const double a = lo > (double)st ? lo : (double)st;
    const double b = hi < (double)(st + 1u) ? hi : (double)(st + 1u);
    if (!(b > a)) {
        return 0;
    }
    *overlap_mm = (b - a) * c->station_width_mm;
    return 1;
}

static void cut_span(const pt_cut *c, double lo, double hi, cut_tool_span *t)
{
    /* floor(lo) and ceil(hi) clamped to 0 .. stations, compared before they are converted:
     * floor(lo) <= 0 iff lo < 1, ceil(hi) >= stations iff hi > stations - 1 */
    const double ns = (double)c->stations;
    uint32_t s0 = lo < 1.0 ? 0u : (lo >= ns ? c->stations : (uint32_t)lo);
    uint32_t s1 = hi <= 0.0 ? 0u : (hi > ns - 1.0 ? c->stations : (uint32_t)hi);
    if (s1 < c->stations && (double)s1 < hi) {
        ++s1;                           /* ceil of a fraction */
    }
    t->first_mm = t->last_mm = 0.0;
    /* only an end station can fail to overlap (see above): drop those, keep the ends' overlaps */
    while (s0 < s1 && !cut_overlap(c, lo, hi, s0, &t->first_mm)) {
        ++s0;
    }
    while (s1 > s0 && !cut_overlap(c, lo, hi, s1 - 1u, &t->last_mm)) {
        --s1;
    }
    t->s0 = s0;
    t->n = s1 - s0;
    t->mid_mm = c->station_width_mm;
    if (t->n > CUT_MAX_UNDER) {     /* (pt_cut_init's bound makes this unreachable) */
        t->n = CUT_MAX_UNDER;
        t->last_mm = t->mid_mm;
    }
}

/* The grid under the tool this tick (restrict: the caller's arrays never overlap, so the
 * compiler need not reload after each store), and the stations the tick cut. */
typedef struct {
    double *restrict r_mm;
    double *restrict before_pass_mm;
    int64_t *restrict last_pass;
    size_t stride;                 /* cells from one station to the next: bins_per_rev */
    size_t base;                   /* cell of bin 0 at the first station under the tool */
    uint32_t touched_lo, touched_hi;
} cut_sweep;

/* What a tick accumulates over its samples, in the order they come. */
typedef struct {
    double area_mm2, width_mm, deepest_mm;
} cut_acc;

/* One sample's chip at a cell: the depth below found (what the revolution before left there),
 * weighted by the station's overlap and the sample's share wt of the arc.  The sums run in the
 * order the samples come (the order of the additions is part of the result). */
static inline void cut_chip(cut_acc *acc, double found, double rr, double overlap_mm, double wt)
{
    const double depth = found - rr;
    if (depth > 0.0) {
        acc->area_mm2 += depth * overlap_mm * wt;
        acc->width_mm += overlap_mm * wt;
        if (depth > acc->deepest_mm) {
            acc->deepest_mm = depth;
        }
    }
}

/* The spindle passes the centre of cell key (station st) with the tool at r_centre: below the
 * cell's radius r, a new pass at the cell keeps the surface it found (before_pass), and the
 * tool's radius is the new surface. */
static inline void cut_record(double *restrict r_mm, double *restrict before_mm,
                              int64_t *restrict last_pass, size_t key, int64_t pass,
                              int same_pass, double r, double r_centre, uint32_t st,
                              uint32_t *touched_lo, uint32_t *touched_hi)
{
    if (r_centre < r) {
        if (!same_pass) {
            before_mm[key] = r;
            last_pass[key] = pass;
        }
        r_mm[key] = r_centre;
        *touched_lo = st < *touched_lo ? st : *touched_lo;
        *touched_hi = st + 1u > *touched_hi ? st + 1u : *touched_hi;
    }
}

/* The overlap (mm) of the i-th of the stations under the tool (the last one: last): the two
 * end stations have their own, every one between the whole width. */
static inline double cut_overlap_at(uint32_t i, uint32_t last, double first_mm, double mid_mm,
                                    double last_mm)
{
    return i == 0u ? first_mm : (i == last ? last_mm : mid_mm);
}

/* One bin segment of a tick's arc at bin `at`: the chip of its sub-samples rr (share wt of the
 * arc each) over the stations and, when the spindle passes the bin's centre in it, the tool's
 * radius there recorded. */
static void cut_bin(cut_sweep *sw, cut_bin_at at, const double *rr, uint32_t n_rr, double wt,
                    int centre, double r_centre, const cut_tool_span *t, cut_acc *acc_io)
{
    cut_acc acc = *acc_io;
    size_t key = sw->base + at.bin;
    uint32_t i, m;
    for (i = 0u; i < t->n; ++i, key += sw->stride) {
        const double overlap_mm = cut_overlap_at(i, t->n - 1u, t->first_mm, t->mid_mm,
                                                 t->last_mm);
        const double r = sw->r_mm[key];
        const int same_pass = sw->last_pass[key] == at.pass;
        const double found = same_pass ? sw->before_pass_mm[key] : r;
        for (m = 0u; m < n_rr; ++m) {
            cut_chip(&acc, found, rr[m], overlap_mm, wt);
        }
        if (centre) {
            cut_record(sw->r_mm, sw->before_pass_mm, sw->last_pass, key, at.pass, same_pass, r,
                       r_centre, t->s0 + i, &sw->touched_lo, &sw->touched_hi);
        }
    }
    *acc_io = acc;
}

/* A tick's arc from angle a0 to a1 (rev, a1 != a0) in global bins: g0 .. g1 (floor(a * bins)),
 * and the bin and revolution of g1. */
typedef struct {
    double a0, a1;
    int64_t g0, g1;
    cut_bin_at at1;
} cut_arc_bins;

/* Walking an arc bin by bin in direction dir (+1 / -1, the sign of a1 - a0): the global bin g,
 * its bin and revolution, its edges (rev), and the part of the arc in it.  Everything steps with
 * g, so a bin costs one division for an edge and one for its centre.  The walkers are inlined;
 * in cut_arc_one dir is a constant, and a factor (double)dir of +1 or -1 then exact and free. */
typedef struct {
    int64_t g;
    cut_bin_at at;
    double b_lo, b_hi;
    double from, seg;     /* where the arc enters the bin (rev), and its length in it */
    double centre;        /* the bin's centre (rev) */
    int passes;           /* the arc passes the centre */
} cut_walk;

static inline void cut_walk_segment(cut_walk *w, const cut_arc_bins *arc, double nb, int dir)
{
    const double a0 = arc->a0, a1 = arc->a1;
    const double to = dir > 0 ? (a1 < w->b_hi ? a1 : w->b_hi) : (a1 > w->b_lo ? a1 : w->b_lo);
    w->from = dir > 0 ? (a0 > w->b_lo ? a0 : w->b_lo) : (a0 < w->b_hi ? a0 : w->b_hi);
    w->seg = (to - w->from) * (double)dir;
    w->centre = ((double)w->g + 0.5) / nb;
    /* dir * (centre - a0) > 0 and dir * (a1 - centre) >= 0, compared directly (the sign of a
     * difference of doubles is the sign of the exact difference) */
    w->passes = dir > 0 ? w->centre > a0 && a1 >= w->centre : w->centre < a0 && a1 <= w->centre;
}

/* The first bin: the arc's, or over a revolution in one tick, the last revolution's. */
static inline void cut_walk_start(cut_walk *w, const pt_cut *c, const cut_arc_bins *arc, int dir)
{
    const double nb = (double)c->bins;
    const int64_t nbi = (int64_t)c->bins;
    int64_t count = (arc->g1 > arc->g0 ? arc->g1 - arc->g0 : arc->g0 - arc->g1) + 1;
    if (count > nbi + 1) {
        count = nbi + 1;
    }
    w->g = arc->g1 - (int64_t)dir * (count - 1);
    w->at = cut_bin_step(arc->at1, -(int64_t)dir * (count - 1), nbi);
    w->b_lo = (double)w->g / nb;
    w->b_hi = (double)(w->g + 1) / nb;
    cut_walk_segment(w, arc, nb, dir);
}

/* The next bin; 0 after the last (g1). */
static inline int cut_walk_next(cut_walk *w, const pt_cut *c, const cut_arc_bins *arc, int dir)
{
    const double nb = (double)c->bins;
    if (w->g == arc->g1) {
        return 0;
    }
    w->g += dir;
    w->at = cut_bin_step(w->at, dir, (int64_t)c->bins);
    if (dir > 0) {          /* the next bin's low edge is this one's high edge */
        w->b_lo = w->b_hi;
        w->b_hi = (double)(w->g + 1) / nb;
    } else {
        w->b_hi = w->b_lo;
        w->b_lo = (double)w->g / nb;
    }
    cut_walk_segment(w, arc, nb, dir);
    return 1;
}

/* The tick's arc along the path p with sub chip points per bin segment, the bin centres it
 * passes recorded. */
static void cut_arc_sub(cut_sweep *sw, const pt_cut *c, const cut_arc_bins *arc,
                        const cut_path *p, const cut_tool_span *t, cut_acc *acc)
{
    const int dir = arc->a1 < arc->a0 ? -1 : 1;
    const uint32_t sub = c->sub_samples;
    const double a0 = arc->a0, span = arc->a1 - arc->a0;
    const double len = span < 0.0 ? -span : span;
    double rr[64];
    cut_walk w;
    cut_walk_start(&w, c, arc, dir);
    do {
        uint32_t m, n_rr = 0u;
        for (m = 0u; w.seg > 0.0 && m < sub; ++m) {
            const double at_rev = w.from + (double)dir * w.seg * (((double)m + 0.5) / (double)sub);
            rr[n_rr++] = cut_path_at(p, (at_rev - a0) / span);
        }
        if (n_rr > 0u || w.passes) {
            cut_bin(sw, w.at, rr, n_rr, w.seg / len / (double)sub, w.passes,
                    w.passes ? cut_path_at(p, (w.centre - a0) / span) : 0.0, t, acc);
        }
    } while (cut_walk_next(&w, c, arc, dir));
}

/* cut_arc_sub with one sample per bin segment (sub_samples 1, the default) as one flat loop:
 * its sample with m = 0, sub = 1 ((0 + 0.5) / 1 and x / 1 are exact), the per-station steps of
 * cut_bin with the sums and the grid in locals over the whole arc. */
static inline void cut_arc_one(cut_sweep *sw, const pt_cut *c, const cut_arc_bins *arc,
                               const cut_path *path, const cut_tool_span *t, cut_acc *acc_io,
                               const int dir)
{
    double *restrict r_mm = sw->r_mm;
    double *restrict before_mm = sw->before_pass_mm;
    int64_t *restrict last_pass = sw->last_pass;
    const size_t stride = sw->stride;
    const cut_path p = *path;
    const double a0 = arc->a0, span = arc->a1 - arc->a0;
    const double len = span < 0.0 ? -span : span;
    const uint32_t n = t->n, last = t->n - 1u;
    const double first_mm = t->first_mm, mid_mm = t->mid_mm, last_mm = t->last_mm;
    cut_acc acc = *acc_io;
    uint32_t touched_lo = sw->touched_lo, touched_hi = sw->touched_hi;
    cut_walk w;
    cut_walk_start(&w, c, arc, dir);
    do {
        const int passes = w.passes;
        const double r_centre = passes ? cut_path_at(&p, (w.centre - a0) / span) : 0.0;
        if (w.seg > 0.0) {
            const double rr = cut_path_at(&p, (w.from + (double)dir * w.seg * 0.5 - a0) / span);
            const double wt = w.seg / len;
            size_t key = sw->base + w.at.bin;
            uint32_t i;
            for (i = 0u; i < n; ++i, key += stride) {
                const double overlap_mm = cut_overlap_at(i, last, first_mm, mid_mm, last_mm);
                const double r = r_mm[key];
                const int same_pass = last_pass[key] == w.at.pass;
                cut_chip(&acc, same_pass ? before_mm[key] : r, rr, overlap_mm, wt);
                if (passes) {
                    cut_record(r_mm, before_mm, last_pass, key, w.at.pass, same_pass, r, r_centre,
                               t->s0 + i, &touched_lo, &touched_hi);
                }
            }
        } else if (passes) {        /* a centre on the arc's very end: no chip, the record */
            cut_acc none = {0.0, 0.0, 0.0};
            sw->touched_lo = touched_lo;
            sw->touched_hi = touched_hi;
            cut_bin(sw, w.at, NULL, 0u, 0.0, 1, r_centre, t, &none);
            touched_lo = sw->touched_lo;
            touched_hi = sw->touched_hi;
        }
    } while (cut_walk_next(&w, c, arc, dir));
    *acc_io = acc;
    sw->touched_lo = touched_lo;
    sw->touched_hi = touched_hi;
}

static void cut_arc(cut_sweep *sw, const pt_cut *c, const cut_arc_bins *arc, const cut_path *p,
                    const cut_tool_span *t, cut_acc *acc)
{
    if (c->sub_samples != 1u) {
        cut_arc_sub(sw, c, arc, p, t, acc);
    } else if (arc->a1 < arc->a0) {
        cut_arc_one(sw, c, arc, p, t, acc, -1);
    } else {
        cut_arc_one(sw, c, arc, p, t, acc, 1);
    }
}

/* Longitudinal turning: b = depth of the stock ahead of the leading edge, h = the axial band it
 * removes in a revolution within the part (read before this tick cuts).  The stock ahead is the
 * station ahead of the one the edge is in (that one the flat tip already covers, and the grid
 * cuts a station at its first overlap), or, once the edge is in the part's last station, what
 * was last read ahead at this bin (nothing is ahead any more, but the last band still has the
 * depth of the stock it ends).  The memory is refreshed at every bin the tick swept (bins
 * g0+1 .. g1), so no bin keeps a stale reading. */
static void cut_longitudinal(pt_cut *c, const cut_arc_bins *arc, double r_tool, double z_mm,
                             int dir, double fpr_mm, double *b_mm, double *h_mm)
{
    const double w = c->station_width_mm;
    const int64_t nb = (int64_t)c->bins;
    const double z_edge = dir < 0 ? z_mm - c->half_tool_mm : z_mm + c->half_tool_mm;
    const double pos = (z_edge - c->z_start_mm) / w;
    const int64_t edge = dir < 0 ? cut_floor_i64(pos) : cut_ceil_i64(pos) - 1;
    const int64_t ahead = edge + (dir < 0 ? -1 : 1);
    const size_t bin1 = arc->at1.bin;
    double stock, depth, band_lo, band;
    if (ahead >= 0 && ahead < (int64_t)c->stations) {
        const double *restrict row = c->r_mm + (size_t)ahead * (size_t)c->bins;
        double *restrict lead = c->lead_top_mm;
        const int64_t step = arc->g1 > arc->g0 ? 1 : -1;
        int64_t count = arc->g1 > arc->g0 ? arc->g1 - arc->g0 : arc->g0 - arc->g1;
        int64_t k;
        size_t bin = bin1;
        if (count > nb) {
            count = nb;
        }
        lead[bin1] = row[bin1];
        for (k = 1; k < count; ++k) {  /* the bins before g1, back to g0 + 1 (distinct bins) */
            if (step > 0) {
                bin = bin == 0u ? (size_t)nb - 1u : bin - 1u;
            } else {
                bin = bin + 1u == (size_t)nb ? 0u : bin + 1u;
            }
            lead[bin] = row[bin];
        }
    }
    stock = c->lead_top_mm[bin1];
    depth = stock - r_tool;
    if (!(depth > 0.0)) {
        *b_mm = 0.0;
        *h_mm = 0.0;
        return;
    }
    band_lo = dir < 0 ? z_edge : z_edge - fpr_mm;
    band = (band_lo + fpr_mm < c->z_hi_mm ? band_lo + fpr_mm : c->z_hi_mm)
           - (band_lo > c->z_lo_mm ? band_lo : c->z_lo_mm);
    *b_mm = depth;
    *h_mm = band < 0.0 ? 0.0 : (band > fpr_mm ? fpr_mm : band);
}

static void cut_force(const pt_cut *c, double b_mm, double h_mm, pt_cut_out *out)
{
    double ramp, ft;
    if (!c->force_on || !(b_mm > 0.0) || !(h_mm > 0.0)) {
        out->feed_n = 0.0;
        out->tangential_n = 0.0;
        return;
    }
    ramp = h_mm * 1000.0 / c->edge_chip_um;
    ramp = ramp > 1.0 ? 1.0 : ramp;
    ft = c->kt * b_mm * h_mm + c->kte * b_mm * ramp;
    out->tangential_n = ft;
    out->feed_n = c->kf * ft + c->kfe * b_mm * ramp;
}

/* The surface and the chip under the tool over this tick's arc along the path p. */
static void cut_surface(pt_cut *c, const cut_arc_bins *arc, const cut_path *p, double z_mm,
                        cut_acc *acc)
{
    const double w = c->station_width_mm;
    cut_tool_span t;
    cut_sweep sw;
    cut_span(c, (z_mm - c->half_tool_mm - c->z_start_mm) / w,
             (z_mm + c->half_tool_mm - c->z_start_mm) / w, &t);
    if (t.n == 0u) {
        return;
    }
    sw.r_mm = c->r_mm;
    sw.before_pass_mm = c->before_pass_mm;
    sw.last_pass = c->last_pass;
    sw.stride = (size_t)c->bins;
    sw.base = (size_t)t.s0 * (size_t)c->bins;
    sw.touched_lo = c->touched_lo;
    sw.touched_hi = c->touched_hi;
    cut_arc(&sw, c, arc, p, &t, acc);
    c->touched_lo = sw.touched_lo;
    c->touched_hi = sw.touched_hi;
}

/* Never inlined (not even into the dry run's flattened batch, RT_FLATTEN): in line the cut's
 * sweep and the tick competed for the registers of one body and both spilled; as a call the
 * dry run's C batch ran 1,995 -> 1,945 instructions a tick (elliptical-section-z). */
#if defined(__GNUC__)
__attribute__((noinline))
#endif
void pt_cut_tick(pt_cut *c, double angle_rev, double tool_radius_mm, double z_mm, int lon_dir,
                 double feed_per_rev_mm, pt_cut_out *out)
{
    const double nb = (double)c->bins;
    const int had_prev = c->have_prev, had_prev2 = c->have_prev2;
    const double prev_a = c->prev_angle_rev, prev_r = c->prev_radius_mm;
    const double prev2_r = c->prev2_radius_mm;
    double b_lon = 0.0, h_lon = 0.0;
    int lon = 0;
    cut_acc acc = {0.0, 0.0, 0.0};
    cut_arc_bins arc;
    cut_path p;
    out->chip_um = 0.0;
    out->width_mm = 0.0;
    out->depth_um = 0.0;
    out->feed_n = 0.0;
    out->tangential_n = 0.0;
    if (!rt_finite(angle_rev) || !rt_finite(tool_radius_mm) || !rt_finite(z_mm)) {
        c->have_prev = 0;
        c->have_prev2 = 0;
        return;
    }
    c->have_prev2 = had_prev;
    c->prev2_radius_mm = prev_r;
    c->have_prev = 1;
    c->prev_angle_rev = angle_rev;
    c->prev_radius_mm = tool_radius_mm;
    if (!had_prev || angle_rev == prev_a) {
        return;           /* the first tick of a path, or the spindle at rest: no arc */
    }
    if (!(tool_radius_mm < c->top_mm) && !(prev_r < c->top_mm)) {
        return;           /* clear of the blank: nothing to cut */
    }
    /* the arc's bins, worked out once for the stock ahead and for the surface */
    arc.a0 = prev_a;
    arc.a1 = angle_rev;
    arc.g0 = cut_floor_i64(prev_a * nb);
    arc.g1 = cut_floor_i64(angle_rev * nb);
    arc.at1 = cut_bin_of(arc.g1, (int64_t)c->bins);
    if (lon_dir != 0 && feed_per_rev_mm > 0.0 && tool_radius_mm < c->top_mm) {
        lon = 1;
        cut_longitudinal(c, &arc, tool_radius_mm, z_mm, lon_dir, feed_per_rev_mm, &b_lon, &h_lon);
    }
    p.r0 = prev_r;
    p.r1 = tool_radius_mm;
    if (had_prev2) {   /* slopes per tick: central at the tick before, one-sided here */
        p.m0 = 0.5 * (tool_radius_mm - prev2_r);
        p.m1 = 0.5 * (3.0 * tool_radius_mm - 4.0 * prev_r + prev2_r);
    } else {
        p.m0 = p.m1 = tool_radius_mm - prev_r;
    }
    cut_surface(c, &arc, &p, z_mm, &acc);
    if (acc.width_mm > 0.0) {
        out->width_mm = acc.width_mm;
        out->chip_um = acc.area_mm2 / acc.width_mm * 1000.0;
        out->depth_um = acc.deepest_mm * 1000.0;
    }
    if (lon) {
        cut_force(c, b_lon, h_lon, out);
    } else {
        cut_force(c, out->width_mm, out->chip_um / 1000.0, out);
    }
}
