/* The dry run's batch (see dry_run.h). */
#include "dry_run.h"

#include <math.h>

double pt_dry_lon_feed(double dx_mm, double dz_mm, double speed_mm_per_s, double rpm)
{
    const double rps = fabs(rpm) / 60.0;
    const double fpr = rps > 0.0 ? fabs(speed_mm_per_s) / (rps > 1e-9 ? rps : 1e-9) : 0.0;
    if (!(fabs(dz_mm) > fabs(dx_mm)) || !(fpr > 0.0)) {
        return 0.0;
    }
    return dz_mm < 0.0 ? -fpr : fpr;
}

/* numpy.gradient(f)[k] of n >= 2 samples, its operations: the central difference / 2 inside,
 * the one-sided difference / 1 at the ends. */
static double dry_gradient_at(const double *f, size_t n, size_t k)
{
    const size_t lo = k == 0u ? 0u : k - 1u, hi = k + 1u == n ? k : k + 1u;
    return (f[hi] - f[lo]) / (hi - lo == 2u ? 2.0 : 1.0);
}

void pt_dry_lon_feed_trace(size_t n, const double *x_mm, const double *z_mm,
                           const double *speed_mm_per_s, const double *rpm, double *out)
{
    size_t k;
    for (k = 0u; k < n; ++k) {
        out[k] = n < 2u ? 0.0 : pt_dry_lon_feed(dry_gradient_at(x_mm, n, k),
                                                 dry_gradient_at(z_mm, n, k),
                                                 speed_mm_per_s[k], rpm[k]);
    }
}

void pt_dry_true_phase(pt_true_phase *t, size_t n, const double *angle_rev, double dt_s,
                       double *phase_rev, double *speed_rps, uint32_t *valid)
{
    const double cpr = (double)t->cpr;
    double origin;
    size_t k;
    if (n == 0u) {
        return;
    }
    if (!t->have_rev0) {
        t->rev0 = (int64_t)floor(floor(angle_rev[0] * cpr) / cpr);
        t->have_rev0 = 1;
    }
    for (k = 0u; k < n && !t->have_origin; ++k) {
        const double rev = floor(floor(angle_rev[k] * cpr) / cpr);
        if ((int64_t)rev != t->rev0) {
            t->origin_rev = rev;
            t->have_origin = 1;
        }
    }
    origin = t->have_origin ? t->origin_rev : 0.0;
    for (k = 0u; k < n; ++k) {
        const double cell = floor(angle_rev[k] * cpr);
        if (!t->homed && (int64_t)floor(cell / cpr) != t->rev0) {
            t->homed = 1;
        }
        valid[k] = (uint32_t)t->homed;
        phase_rev[k] = (cell + 0.5) / cpr - origin;
    }
    for (k = 0u; k < n; ++k) {
        speed_rps[k] = n < 2u ? 0.0 : dry_gradient_at(phase_rev, n, k) / dt_s;
    }
}

/* The op that has begun last: the current one while it runs, else the one before (-1: none). */
static int64_t dry_active(uint32_t op_index, int op_state)
{
    return op_state == PT_OPST_RUNNING ? (int64_t)op_index : (int64_t)op_index - 1;
}

/* What a batch is given beyond the required inputs: one bit per optional array of pt_dry_io
 * and one for the part.  The tick loop below is compiled once for the set the dry run passes on
 * every chunk (the mask a constant there, so that a tick stores without testing 21 pointers, the
 * e-stop and the part), and once for any other set (the mask then tested per tick). */
/* the outputs of the dry run's chunk record, each with its bit below */
#define DRY_CHUNK_OUTPUTS(X) X(DRY_PHASE, phase_rev) X(DRY_REQUEST, request_um) \
    X(DRY_POSITION, position_um) X(DRY_SENSOR, sensor_um) X(DRY_U_V, u_v) X(DRY_FORCE, force_n) \
    X(DRY_TANGENTIAL, tangential_n) X(DRY_CHIP, chip_um) X(DRY_ACTIVE, active) \
    X(DRY_DONE, done) X(DRY_CURRENT, current_a) X(DRY_LIMITED, limited) X(DRY_FAULT, fault)
#define DRY_OR_BIT(bit, name) | bit

enum {
    DRY_U_V = 1u << 0, DRY_POSITION = 1u << 1, DRY_SENSOR = 1u << 2, DRY_REQUEST = 1u << 3,
    DRY_SETPOINT = 1u << 4, DRY_PHASE = 1u << 5, DRY_SPEED = 1u << 6, DRY_CURRENT = 1u << 7,
    DRY_CORRECTION = 1u << 8, DRY_ERROR = 1u << 9, DRY_FORCE = 1u << 10,
    DRY_TANGENTIAL = 1u << 11, DRY_CHIP = 1u << 12, DRY_GAIN = 1u << 13, DRY_FAULT = 1u << 14,
    DRY_FAULT_MASK = 1u << 15, DRY_DONE = 1u << 16, DRY_OP_INDEX = 1u << 17,
    DRY_OP_STATE = 1u << 18, DRY_ACTIVE = 1u << 19, DRY_LIMITED = 1u << 20,
    DRY_ESTOP = 1u << 21, DRY_CUT = 1u << 22,
    /* the record of the dry run's chunk with a part and no e-stop input: the set nearly every
     * tick of a dry run runs with (its outputs: DRY_CHUNK_OUTPUTS below) */
    DRY_CHUNK = DRY_CUT DRY_CHUNK_OUTPUTS(DRY_OR_BIT)
};

/* exported as LAYOUT["dry_chunk_outputs"]: spindle_sync/dryrun.py's chunk record (_OUTPUTS) is
 * tested against it, so that the record and the fast loop cannot part silently */
#define DRY_NAME(bit, name) #name,
const char *const pt_dry_chunk_outputs[] = {DRY_CHUNK_OUTPUTS(DRY_NAME) NULL};

static unsigned dry_have(const pt_dry_io *io, const pt_cut *cut)
{
    const void *const opt[] = {
        io->u_v, io->position_um, io->sensor_um, io->request_um, io->setpoint_um, io->phase_rev,
        io->speed_rps, io->current_a, io->correction, io->error_um, io->force_n,
        io->tangential_n, io->chip_um, io->gain, io->fault, io->fault_mask, io->done,
        io->op_index, io->op_state, io->active, io->limited, io->estop, cut};
    unsigned have = 0u, i;
    for (i = 0u; i < sizeof opt / sizeof opt[0]; ++i) {
        have |= opt[i] != NULL ? 1u << i : 0u;
    }
    return have;
}

/* The batch's ticks with the arrays of the mask have (a constant where it is inlined). */
static inline size_t dry_ticks(pt_rt *rt, rt_plant *p, pt_cut *cut, size_t n,
                               const pt_dry_io *io, unsigned stop, const unsigned have)
{
    /* the op begun before tick k: the one after tick k - 1 (the tick leaves its op and state
     * in rt->out_op_index / out_op_state, what dry_active of its outputs reads) */
    int64_t active_before = dry_active(rt->out_op_index, rt->out_op_state);
    size_t k;
    for (k = 0; k < n; ++k) {
        pt_tick_in in;
        pt_tick_out o;
        pt_cut_out co = {0.0, 0.0, 0.0, 0.0, 0.0};
        const double position_um = p->out.position_um;
        int64_t active_after;
        in.encoder_count = io->encoder_count[k];
        in.index_latch = io->index_latch[k];
        in.index_serial = io->index_serial[k];
        in.cnc_sync_index = io->cnc_sync_index[k];
        in.estop = (have & DRY_ESTOP) && io->estop[k] != 0u;
        in.ticks_since_host_msg = 0u;
        in.deadline_overrun = 0;
        in.host_abort = 0;
        in.cnc_z_mm = io->z_mm[k];
        in.sensor_um = p->out.sensor_um;
        in.sensor_in_range = p->out.in_range;
        pt_rt_tick(rt, &in, &o);
        /* the tick's own outputs stored before the cut is called: a value held across the call
         * would be spilled and reloaded (the ABI saves no floating-point register) */
        if (have & DRY_SENSOR) io->sensor_um[k] = in.sensor_um;
        if (have & DRY_POSITION) io->position_um[k] = position_um;
        if (have & DRY_U_V) io->u_v[k] = o.amp_cmd_v;
        if (have & DRY_REQUEST) io->request_um[k] = o.request_um;
        if (have & DRY_SETPOINT) io->setpoint_um[k] = o.setpoint_um;
        if (have & DRY_PHASE) io->phase_rev[k] = o.phase_rev;
        if (have & DRY_SPEED) io->speed_rps[k] = o.speed_rps;
        if (have & DRY_CORRECTION) io->correction[k] = o.correction;
        if (have & DRY_ERROR) io->error_um[k] = o.error_um;
        if (have & DRY_GAIN) io->gain[k] = rt->player.profile_on ? rt->player.gain : 0.0;
        if (have & DRY_FAULT) io->fault[k] = (uint32_t)o.fault;
        if (have & DRY_FAULT_MASK) io->fault_mask[k] = o.fault_mask;
        if (have & DRY_DONE) io->done[k] = (uint32_t)o.done;
        if (have & DRY_OP_INDEX) io->op_index[k] = o.op_index;
        if (have & DRY_OP_STATE) io->op_state[k] = (uint32_t)o.op_state;
        active_after = dry_active(o.op_index, o.op_state);
        if (have & DRY_ACTIVE) io->active[k] = (uint32_t)active_after;
        if (have & DRY_CUT) {
            pt_cut_tick(cut, io->angle_rev[k], io->x_mm[k] - position_um / 1000.0, io->z_mm[k],
                        io->lon_feed_mm_per_rev[k] > 0.0 ? 1 : (io->lon_feed_mm_per_rev[k] < 0.0 ? -1 : 0),
                        io->lon_feed_mm_per_rev[k] < 0.0 ? -io->lon_feed_mm_per_rev[k]
                                                         : io->lon_feed_mm_per_rev[k],
                        &co);
        }
        rt_plant_step(p, o.amp_cmd_v, co.feed_n);
        if (have & DRY_CURRENT) io->current_a[k] = p->out.current_a;
        if (have & DRY_FORCE) io->force_n[k] = co.feed_n;
        if (have & DRY_TANGENTIAL) io->tangential_n[k] = co.tangential_n;
        if (have & DRY_CHIP) io->chip_um[k] = co.chip_um;
        if (have & DRY_LIMITED) {
            io->limited[k] = (p->out.voltage_saturated ? PT_LIMIT_VOLTAGE : 0u)
                             | (p->out.current_saturated ? PT_LIMIT_CURRENT : 0u);
        }
        if (((stop & PT_DRY_STOP_NEW_OP) && active_after > active_before)
            || ((stop & PT_DRY_STOP_DONE) && o.done)) {
            return k + 1;
        }
        active_before = active_after;
    }
    return n;
}

RT_FLATTEN size_t pt_dry_run(pt_rt *rt, rt_plant *p, pt_cut *cut, size_t n, const pt_dry_io *io,
                             unsigned stop)
{
    const unsigned have = dry_have(io, cut);
    if (have == DRY_CHUNK) {
        return dry_ticks(rt, p, cut, n, io, stop, DRY_CHUNK);
    }
    return dry_ticks(rt, p, cut, n, io, stop, have);
}
