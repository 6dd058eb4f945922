/* The workpiece and the cutting force of a dry run: the part's radius over (Z station, spindle
 * angle bin), cut tick by tick by the tool where the plant put it, and the force of Eq 4.69
 * from the chip each tick removes (docs/cutting-and-surface.md).  Software in the loop only: it
 * is never part of the real-time tick, but it runs inside the dry run's batch (dry_run.h), so a
 * dry run costs no Python per tick.  spindle_sync/surface.py holds the grid and the metrics.
 *
 * Grid: cell key = station * bins_per_rev + bin; bin i holds the material that passes the tool
 * at spindle phase (i + 0.5) / bins_per_rev rev (phase 0 = the encoder index).  Per cell:
 *   r_mm            the present radius;
 *   before_pass_mm  the surface the pass in progress found (a pass = one revolution number);
 *   last_pass       the revolution that last cut the cell.
 * Between tick k-1 (angle a_{k-1}, tool radius r_{k-1}) and tick k the tool follows a cubic
 * Hermite path through the radii, with slopes from the ticks around (the actuator moves
 * smoothly, not in chords); under the flat tip (tool_width_mm, centred on z_k) every station it
 * overlaps is cut:
 *   the surface: each bin records the tool's radius where the spindle passes its centre
 *     (a new pass at the cell: before_pass = r), r = min(r, r_tool(centre)); so the part is
 *     sampled at exact angles, whatever the tick rate (no in-bin offset of one sample per tick);
 *   the chip: over the tick's arc, bin segment by bin segment (sub_samples points each), the
 *     depth below what the previous revolution left at that bin (before_pass while the pass is
 *     on, else r), overlap- and arc-weighted over the engaged width: so the chip and the force
 *     are smooth also at a slow spindle, where many ticks fall in one bin.
 *
 * Force (Eq 4.69, edge terms built up over the first edge_chip_um of chip, the ploughing of a
 * rounded edge):  ramp = clamp(h / edge_chip, 0, 1),  Ft = Kt b h + Kte b ramp,
 * Ff = Kf Ft + Kfe b ramp (0 unless b > 0 and h > 0).  Ff is the force on the actuator, positive
 * outward.  Radial cutting (a plunge, a dwell, the actuator's in-feed): b = engaged width,
 * h = chip.  Longitudinal turning (the tool moving along Z at a feed per revolution):
 * b = depth of the stock ahead of the leading edge (remembered per bin past the part's end),
 * h = the axial band the edge removes in a revolution within the part (so the chip builds up
 * and dies away over a revolution at the part's ends).
 * No allocation: the grid arrays belong to the caller.
 */
#ifndef PT_CUT_H
#define PT_CUT_H

#include <stddef.h>
#include <stdint.h>

#include "rt_types.h"

/* Configuration block: PT_CUT_CFG_BLOCK_LEN doubles (integers as exact doubles) in the order of
 * PT_CUT_CFG_FIELDS, the names the extension exports (actuator_rt.rt.CUT_FIELDS). */
#define PT_CUT_CFG_FIELDS(X) \
    X(BINS_PER_REV, bins_per_rev) \
    X(N_STATIONS, n_stations) \
    X(STATION_WIDTH_MM, station_width_mm) \
    X(Z_START_MM, z_start_mm) \
    X(TOOL_WIDTH_MM, tool_width_mm) \
    X(FORCE_ON, force_on) \
    X(KT_N_PER_MM2, kt_n_per_mm2) \
    X(KTE_N_PER_MM, kte_n_per_mm) \
    X(KF, kf) \
    X(KFE_N_PER_MM, kfe_n_per_mm) \
    X(EDGE_CHIP_UM, edge_chip_um) \
    X(TOP_MM, top_mm) \
    X(SUB_SAMPLES, sub_samples)

enum {
#define PT_CUT_CFG_ENUM(id, name) PT_CUT_CFG_##id,
    PT_CUT_CFG_FIELDS(PT_CUT_CFG_ENUM)
#undef PT_CUT_CFG_ENUM
    PT_CUT_CFG_BLOCK_LEN
};

typedef struct {
    uint32_t bins, stations;
    double station_width_mm, z_start_mm, half_tool_mm, z_lo_mm, z_hi_mm;
    int force_on;
    double kt, kte, kf, kfe, edge_chip_um;
    double top_mm;             /* highest radius of the blank: no sample above it cuts */
    /* the caller's arrays (stations * bins cells, lead_top: bins) */
    double *r_mm, *before_pass_mm, *lead_top_mm;
    int64_t *last_pass;
    uint32_t sub_samples;      /* chip samples per bin segment of a tick's arc */
    /* the ticks before, to join calls and shape the path between ticks */
    int have_prev, have_prev2;
    double prev_angle_rev, prev_radius_mm, prev2_radius_mm;
    /* stations cut since pt_cut_touched_reset (for the caller's per-station bounds) */
    uint32_t touched_lo, touched_hi;
} pt_cut;

typedef struct {
    double chip_um;       /* h: mean radial depth removed under the engaged width, um */
    double width_mm;      /* b: engaged width (arc-weighted), mm */
    double depth_um;      /* largest depth removed under the tool this tick, um */
    double feed_n;        /* Ff on the actuator, N, positive outward */
    double tangential_n;  /* Ft, N (it loads the spindle) */
} pt_cut_out;

/* Binds the grid (r_mm, before_pass_mm, last_pass: stations * bins cells; lead_top_mm: bins)
 * and checks the block: RT_OK, RT_ERR_SIZE or RT_ERR_VALUE. */
rt_status pt_cut_init(pt_cut *c, const double *w, size_t n, double *r_mm, double *before_pass_mm,
                      int64_t *last_pass, double *lead_top_mm);
/* One tick: the tool at tool_radius_mm, z_mm, spindle angle angle_rev.  lon_dir: 0 radial,
 * +1 / -1 longitudinal turning toward +Z / -Z at feed_per_rev_mm. */
void pt_cut_tick(pt_cut *c, double angle_rev, double tool_radius_mm, double z_mm, int lon_dir,
                 double feed_per_rev_mm, pt_cut_out *out);
/* The blank about the spindle axis: ring_mm[i] = the radius at the centre of bin i (spindle phase
 * (i + 0.5) / bins rev) of a circle of radius_mm whose centre is ecc_mm (>= 0, < radius_mm) off
 * the axis towards ecc_phase_deg -- every station of a fresh grid.  The one formula of the dry
 * run's surface (spindle_sync/surface.py) and the daemon's sim workpiece. */
void pt_cut_blank_ring(uint32_t bins, double radius_mm, double ecc_mm, double ecc_phase_deg,
                       double *ring_mm);
/* Forget the previous tick (the next one starts a new path, nothing swept before it). */
void pt_cut_break_path(pt_cut *c);
void pt_cut_touched_reset(pt_cut *c);

#endif
