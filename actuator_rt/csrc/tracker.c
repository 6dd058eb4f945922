/* Spindle phase tracker (see tracker.h for the contract and the update order). */
#include "tracker.h"
#include "rt_types.h"

#include <math.h>

/* Nearest whole number of revolutions in a signed count distance, ties away from zero. */
static int64_t trk_round_revs(int64_t dist, int64_t cpr)
{
    if (dist >= 0) {
        return (dist + cpr / 2) / cpr;
    }
    return -((-dist + cpr / 2) / cpr);
}

static int64_t trk_abs64(int64_t v)
{
    return v < 0 ? -v : v;
}

pt_tracker_cfg pt_tracker_default_cfg(uint32_t counts_per_rev, double dt_s)
{
    pt_tracker_cfg c;
    c.counts_per_rev = counts_per_rev;
    c.dt_s = dt_s;
    c.loop_freq_hz = 200.0;
    c.index_tolerance_counts = 4u;
    c.missing_index_revs = 1.25;
    return c;
}

static int trk_cfg_ok(const pt_tracker_cfg *c)
{
    if (c->counts_per_rev < 4u || c->counts_per_rev > 0x40000000u) {
        return 0;
    }
    if (!rt_finite(c->dt_s) || c->dt_s <= 0.0) {
        return 0;
    }
    if (!rt_finite(c->loop_freq_hz) || c->loop_freq_hz <= 0.0 || c->loop_freq_hz * c->dt_s >= 0.25) {
        return 0;
    }
    if (c->index_tolerance_counts >= c->counts_per_rev / 4u) {
        return 0;
    }
    if (!rt_finite(c->missing_index_revs) || c->missing_index_revs <= 1.0
        || c->missing_index_revs > 1000.0) {
        return 0;
    }
    return 1;
}

int pt_tracker_init(pt_tracker *t, const pt_tracker_cfg *cfg)
{
    double wn, zeta, r, wd;
    int ok = trk_cfg_ok(cfg);

    t->cfg = *cfg;
    t->alpha = 0.0;
    t->beta = 0.0;
    t->beta_per_dt = 0.0;
    t->started = 0;
    t->homed = 0;
    t->fault = PT_TRK_OK;
    t->cfg_ok = ok;
    t->ref_is_index = 0;
    t->count_prev = 0u;
    t->serial_prev = 0u;
    t->pos = 0;
    t->pos0 = 0;
    t->origin = 0;
    t->last_ref = 0;
    t->theta = 0.0;
    t->omega = 0.0;
    t->origin_rev = 0.0;
    t->index_count = 0u;
    t->last_index_error = 0;
    if (!ok) {
        /* Unusable configuration: keep a valid (if meaningless) cpr so nothing divides by 0. */
        t->cfg.counts_per_rev = 4u;
        t->cfg.dt_s = 1.0;
        t->fault = PT_TRK_MISPLACED_INDEX;
        return -1;
    }
    /* The continuous pole pair s = wn (-zeta +- j sqrt(1 - zeta^2)) mapped with z = exp(s dt)
     * gives the alpha-beta characteristic polynomial z^2 - (2 - alpha - beta) z + (1 - alpha). */
    wn = 2.0 * 3.14159265358979323846 * cfg->loop_freq_hz;
    zeta = 0.70710678118654752440;
    r = exp(-zeta * wn * cfg->dt_s);
    wd = wn * sqrt(1.0 - zeta * zeta);
    t->alpha = 1.0 - r * r;
    t->beta = 2.0 - t->alpha - 2.0 * r * cos(wd * cfg->dt_s);
    t->beta_per_dt = t->beta / cfg->dt_s;
    return 0;
}

static void trk_index(pt_tracker *t, uint32_t count, uint32_t index_latch, uint32_t index_serial)
{
    const int64_t cpr = (int64_t)t->cfg.counts_per_rev;
    const int64_t tol = (int64_t)t->cfg.index_tolerance_counts;
    uint32_t n_pulses = index_serial - t->serial_prev;
    /* The latch happened within the last tick, so it is within 2^31 counts of the present count. */
    int64_t latch_pos = t->pos + (int64_t)(int32_t)(index_latch - count);
    int64_t from_origin, err, n_revs;
    int counted;

    t->serial_prev = index_serial;
    if (!t->homed) {
        t->homed = 1;
        t->origin = latch_pos;
        t->origin_rev = (double)(t->origin - t->pos0) / (double)cpr;
        t->last_ref = latch_pos;
        t->ref_is_index = 1;
        t->index_count = 1u;
        t->last_index_error = 0;
        return;
    }
    /* Position is judged against the first index, so one bad pulse does not condemn the next. */
    from_origin = latch_pos - t->origin;
    err = from_origin - trk_round_revs(from_origin, cpr) * cpr;
    n_revs = trk_abs64(trk_round_revs(latch_pos - t->last_ref, cpr));
    counted = t->ref_is_index;
    t->last_index_error = (int32_t)err;
    t->last_ref = latch_pos;
    t->ref_is_index = 1;
    t->index_count += 1u;
    if (t->fault != PT_TRK_OK) {
        return;
    }
    /* A pulse at the right place is harmless even when it repeats (a shaft at rest dithering
     * over the mark); fewer pulses than whole revolutions means one was lost. */
    if (trk_abs64(err) > tol) {
        t->fault = PT_TRK_MISPLACED_INDEX;
    } else if (counted && n_revs > (int64_t)n_pulses) {
        t->fault = PT_TRK_MISSING_INDEX;
    }
}

void pt_tracker_update(pt_tracker *t, uint32_t count, uint32_t index_latch, uint32_t index_serial)
{
    const double cpr = (double)t->cfg.counts_per_rev;
    double meas, pred, e;
    int64_t travel;

    if (!t->started) {
        t->started = 1;
        t->count_prev = count;
        t->serial_prev = index_serial;
        t->pos = 0;
        t->pos0 = 0;
        t->last_ref = 0;
        t->theta = 0.5 / cpr;
        t->omega = 0.0;
        return;
    }
    t->pos += (int64_t)(int32_t)(count - t->count_prev);
    t->count_prev = count;
    meas = ((double)(t->pos - t->pos0) + 0.5) / cpr;
    pred = t->theta + t->omega * t->cfg.dt_s;
    e = meas - pred;
    t->theta = pred + t->alpha * e;
    t->omega = t->omega + t->beta_per_dt * e;

    if (index_serial != t->serial_prev) {
        trk_index(t, count, index_latch, index_serial);
    }
    if (t->fault == PT_TRK_OK) {
        travel = trk_abs64(t->pos - t->last_ref);
        if ((double)travel > t->cfg.missing_index_revs * cpr) {
            t->fault = PT_TRK_MISSING_INDEX;
        }
    }
}

int pt_tracker_homed(const pt_tracker *t)
{
    return t->homed;
}

double pt_tracker_phase_rev(const pt_tracker *t)
{
    return t->theta - t->origin_rev;
}

double pt_tracker_predict_rev(const pt_tracker *t, double ahead_s)
{
    return (t->theta - t->origin_rev) + t->omega * ahead_s;
}

double pt_tracker_speed_rps(const pt_tracker *t)
{
    return t->omega;
}

int64_t pt_tracker_revolution(const pt_tracker *t)
{
    return (int64_t)rt_floor(t->theta - t->origin_rev);
}

double pt_tracker_count_phase_rev(const pt_tracker *t)
{
    return ((double)(t->pos - t->pos0) + 0.5) / (double)t->cfg.counts_per_rev - t->origin_rev;
}

int pt_tracker_fault(const pt_tracker *t)
{
    return t->fault;
}

void pt_tracker_clear_fault(pt_tracker *t)
{
    if (!t->cfg_ok) {
        return;
    }
    t->fault = PT_TRK_OK;
    t->last_ref = t->pos;
    t->ref_is_index = 0;
}
