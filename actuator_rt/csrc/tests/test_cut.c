/* The dry run's workpiece cut (cut.h): the surface a tool at a known radius leaves, the chip it
 * takes, whichever way and however fast the spindle turns, and the grid's edges (under ASan and
 * UBSan in tests/actuator_rt/test_c_sanitizers.py). */
#include <math.h>
#include <string.h>

#include "../cut.h"
#include "rt_check.h"

#define BINS 36
#define STATIONS 8
#define CELLS (BINS * STATIONS)
#define BLANK_MM 10.0

typedef struct {
    pt_cut cut;
    double r_mm[CELLS], before_mm[CELLS], lead_mm[BINS];
    int64_t last_pass[CELLS];
} grid;

/* A fresh blank of BLANK_MM, stations 0.1 mm wide from z = 0, a 0.25 mm tool: at z = 0.4 it
 * covers stations 2 and 5 in part and 3 and 4 whole. */
static void grid_init(grid *g, int sub_samples)
{
    double w[PT_CUT_CFG_BLOCK_LEN];
    int i;
    memset(w, 0, sizeof w);
    w[PT_CUT_CFG_BINS_PER_REV] = BINS;
    w[PT_CUT_CFG_N_STATIONS] = STATIONS;
    w[PT_CUT_CFG_STATION_WIDTH_MM] = 0.1;
    w[PT_CUT_CFG_Z_START_MM] = 0.0;
    w[PT_CUT_CFG_TOOL_WIDTH_MM] = 0.25;
    w[PT_CUT_CFG_FORCE_ON] = 1.0;
    w[PT_CUT_CFG_KT_N_PER_MM2] = 2000.0;
    w[PT_CUT_CFG_KTE_N_PER_MM] = 30.0;
    w[PT_CUT_CFG_KF] = 0.4;
    w[PT_CUT_CFG_KFE_N_PER_MM] = 20.0;
    w[PT_CUT_CFG_EDGE_CHIP_UM] = 2.0;
    w[PT_CUT_CFG_TOP_MM] = BLANK_MM + 1e-6;
    w[PT_CUT_CFG_SUB_SAMPLES] = sub_samples;
    for (i = 0; i < CELLS; ++i) {
        g->r_mm[i] = g->before_mm[i] = BLANK_MM;
        g->last_pass[i] = INT64_MIN;
    }
    for (i = 0; i < BINS; ++i) {
        g->lead_mm[i] = -INFINITY;
    }
    CHECK(pt_cut_init(&g->cut, w, PT_CUT_CFG_BLOCK_LEN, g->r_mm, g->before_mm, g->last_pass,
                      g->lead_mm) == RT_OK);
}

/* The tool held at radius_mm, z_mm while the spindle turns from a0 to a1 rev in steps of
 * step_rev (either sign); the mean chip of the ticks that cut. */
static double turn(grid *g, double a0, double a1, double step_rev, double radius_mm, double z_mm)
{
    const long n = (long)floor((a1 - a0) / step_rev + 0.5);
    double chip_sum = 0.0;
    long k, cutting = 0;
    for (k = 0; k <= n; ++k) {
        pt_cut_out o;
        pt_cut_tick(&g->cut, a0 + (double)k * step_rev, radius_mm, z_mm, 0, 0.0, &o);
        if (o.width_mm > 0.0) {
            chip_sum += o.chip_um;
            ++cutting;
        }
    }
    return cutting > 0 ? chip_sum / (double)cutting : 0.0;
}

/* The stations under the tool at the radius it held, every bin; the others untouched. */
static void check_surface(const grid *g, double radius_mm, int st_lo, int st_hi)
{
    int st, b, wrong = 0;
    for (st = 0; st < STATIONS; ++st) {
        for (b = 0; b < BINS; ++b) {
            const double want = st >= st_lo && st < st_hi ? radius_mm : BLANK_MM;
            wrong += g->r_mm[st * BINS + b] != want;
        }
    }
    CHECK_MSG(wrong == 0, "%d cells not at the expected radius", wrong);
    CHECK(g->cut.touched_lo == (uint32_t)st_lo && g->cut.touched_hi == (uint32_t)st_hi);
}

/* A revolution and a bit at a constant 20 um below the blank, at every speed and in both
 * directions: the same surface to the bit, and a chip of 20 um while the first revolution
 * cuts. */
static void test_constant_depth_any_speed_or_direction(void)
{
    static const double steps[] = {0.3 / BINS, 1.0 / BINS, 2.5 / BINS, -0.3 / BINS, -1.7 / BINS};
    const double r = BLANK_MM - 0.020;
    size_t i;
    for (i = 0; i < sizeof steps / sizeof steps[0]; ++i) {
        grid g;
        const double step = steps[i];
        double chip_um;
        grid_init(&g, 1);
        chip_um = step > 0.0 ? turn(&g, 0.013, 0.6, step, r, 0.4) : turn(&g, 0.587, 0.0, step, r, 0.4);
        CHECK_NEAR(chip_um, 20.0, 1e-6);
        if (step > 0.0) {
            (void)turn(&g, 0.6, 1.2, step, r, 0.4);
        } else {
            (void)turn(&g, 0.0, -0.6, step, r, 0.4);
        }
        check_surface(&g, r, 2, 6);
    }
}

/* The chip is the arc- and overlap-weighted mean depth: on a part whose radius differs from bin
 * to bin (an eccentric ring) and from station to station, each tick's chip is the mean over the
 * bins it sweeps, weighted by the length of its arc in each, of the overlap-weighted mean over
 * the stations under the tool (ends in part: 0.025, 0.1, 0.1, 0.025 mm) -- the same whichever
 * way the spindle sweeps the arc; the engaged width is the tool's. */
static void test_chip_weights(void)
{
    static const double overlap_mm[4] = {0.025, 0.1, 0.1, 0.025};
    const double r_tool = BLANK_MM - 0.050, step = 1.3 / BINS;
    double ring[BINS];
    int dir, st, b, k, worst_k = -1;
    double chips[2][20], worst = 0.0;
    pt_cut_blank_ring(BINS, BLANK_MM - 0.010, 0.008, 30.0, ring);
    for (dir = 0; dir < 2; ++dir) {
        grid g;
        pt_cut_out o;
        grid_init(&g, 1);
        for (st = 0; st < STATIONS; ++st) {
            for (b = 0; b < BINS; ++b) {
                g.r_mm[st * BINS + b] = g.before_mm[st * BINS + b] = ring[b] - 0.002 * st;
            }
        }
        for (k = 0; k < 20; ++k) {       /* arc k: [0.01 + k step, 0.01 + (k + 1) step] */
            const double x = 0.01 + k * step, y = x + step;
            pt_cut_break_path(&g.cut);
            pt_cut_tick(&g.cut, dir == 0 ? x : y, r_tool, 0.4, 0, 0.0, &o);
            pt_cut_tick(&g.cut, dir == 0 ? y : x, r_tool, 0.4, 0, 0.0, &o);
            chips[dir][k] = o.chip_um;
            CHECK_NEAR(o.width_mm, 0.25, 1e-12);     /* the tool's width, all of it engaged */
        }
    }
    for (k = 0; k < 20; ++k) {
        const double x = 0.01 + k * step, y = x + step;
        double want = 0.0;
        for (b = (int)floor(x * BINS); b <= (int)floor(y * BINS); ++b) {
            const double lo = fmax(x, (double)b / BINS), hi = fmin(y, (double)(b + 1) / BINS);
            double depth = 0.0, width = 0.0;
            for (st = 2; st < 6; ++st) {
                depth += (ring[b] - 0.002 * st - r_tool) * overlap_mm[st - 2];
                width += overlap_mm[st - 2];
            }
            want += (hi - lo) / step * depth / width * 1000.0;
        }
        if (fabs(chips[0][k] - want) > worst) {
            worst = fabs(chips[0][k] - want);
            worst_k = k;
        }
        CHECK_NEAR(chips[1][k], chips[0][k], 1e-9);
    }
    CHECK_MSG(worst < 1e-9, "arc %d: chip off the weighted mean by %g um", worst_k, worst);
}

/* More chip samples per bin segment: the chip integrates the same depth, the surface is
 * recorded at the bin centres just the same. */
static void test_sub_samples(void)
{
    grid g;
    const double r = BLANK_MM - 0.010;
    grid_init(&g, 3);
    CHECK_NEAR(turn(&g, 0.0, 1.2, 0.7 / BINS, r, 0.4), 10.0, 1e-6);
    check_surface(&g, r, 2, 6);
}

/* A tick that sweeps over a revolution cuts each bin once, the last revolution's. */
static void test_over_a_revolution_in_one_tick(void)
{
    grid g;
    pt_cut_out o;
    const double r = BLANK_MM - 0.005;
    grid_init(&g, 1);
    pt_cut_tick(&g.cut, 0.25, r, 0.4, 0, 0.0, &o);
    pt_cut_tick(&g.cut, 3.75, r, 0.4, 0, 0.0, &o);
    CHECK_NEAR(o.chip_um, 5.0, 1e-9);
    check_surface(&g, r, 2, 6);
}

/* Ticks exactly on bin edges: each bin centre recorded once, nothing outside the grid. */
static void test_ticks_on_bin_edges(void)
{
    grid g;
    const double r = BLANK_MM - 0.002;
    grid_init(&g, 1);
    (void)turn(&g, 0.0, 2.0, 1.0 / BINS, r, 0.4);
    check_surface(&g, r, 2, 6);
}

/* The tool over the part's ends: only the stations that exist are cut. */
static void test_tool_over_the_ends(void)
{
    grid g;
    const double r = BLANK_MM - 0.003;
    grid_init(&g, 1);
    (void)turn(&g, 0.0, 1.1, 0.4 / BINS, r, 0.03);     /* covers z -0.095 .. 0.155 */
    check_surface(&g, r, 0, 2);
    grid_init(&g, 1);
    (void)turn(&g, 0.0, 1.1, 0.4 / BINS, r, 0.78);     /* covers z 0.655 .. 0.905 */
    check_surface(&g, r, 6, 8);
    grid_init(&g, 1);
    (void)turn(&g, 0.0, 1.1, 0.4 / BINS, r, 5.0);      /* beyond the part */
    check_surface(&g, r, STATIONS, 0);
}

/* A non-finite input: nothing cut, no force, and the next tick starts a new path. */
static void test_non_finite_input(void)
{
    grid g;
    pt_cut_out o;
    grid_init(&g, 1);
    pt_cut_tick(&g.cut, 0.0, BLANK_MM - 0.01, 0.4, 0, 0.0, &o);
    pt_cut_tick(&g.cut, NAN, BLANK_MM - 0.01, 0.4, 0, 0.0, &o);
    CHECK(o.chip_um == 0.0 && o.feed_n == 0.0 && o.width_mm == 0.0);
    pt_cut_tick(&g.cut, 0.5, BLANK_MM - 0.01, 0.4, 0, 0.0, &o);
    CHECK(o.width_mm == 0.0);                /* the first tick of a new path: no arc */
    check_surface(&g, BLANK_MM, STATIONS, 0);    /* (touched: none) */
}

int main(void)
{
    test_constant_depth_any_speed_or_direction();
    test_chip_weights();
    test_sub_samples();
    test_over_a_revolution_in_one_tick();
    test_ticks_on_bin_edges();
    test_tool_over_the_ends();
    test_non_finite_input();
    return rt_check_report("test_cut");
}
