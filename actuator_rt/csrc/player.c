/* Schedule player (see player.h for the op semantics). */
#include "player.h"
#include "rt_types.h"

#include <math.h>
#include <string.h>

#define PL_TWO_PI 6.28318530717958647692
/* Sanity bounds of the validation; the stroke itself is the supervisor's business. */
#define PL_MAX_ABS_UM 1.0e4
#define PL_MAX_REVS 1.0e6
#define PL_MAX_LOBES 1000u
#define PL_MAX_Z_MM 1.0e5
#define PL_MAX_SLOPE_UM_PER_MM 1.0e8

/* Doubles of a series block of h harmonics at k knots. */
static uint32_t pl_block_size(uint32_t h, uint32_t k)
{
    return 2u + k + k * 2u * (2u * h + 1u);
}

static int pl_bounded(const double *v, uint32_t n, double limit)
{
    uint32_t i;
    for (i = 0; i < n; ++i) {
        if (!rt_finite(v[i]) || fabs(v[i]) > limit) {
            return 0;
        }
    }
    return 1;
}

int pt_profile_block_check(const double *pool, uint32_t n_pool, uint32_t offset)
{
    const double *b = pool + offset;
    uint32_t h, k, j, width;
    if (n_pool < 2u || offset > n_pool - 2u) {
        return 0;
    }
    if (!(b[0] >= 1.0 && b[0] <= (double)PT_PROFILE_MAX_HARMONICS && b[0] == floor(b[0])
          && b[1] >= 1.0 && b[1] <= (double)PT_PROFILE_MAX_KNOTS && b[1] == floor(b[1]))) {
        return 0;
    }
    h = (uint32_t)b[0];
    k = (uint32_t)b[1];
    if (pl_block_size(h, k) > n_pool - offset || !pl_bounded(b + 2, k, PL_MAX_Z_MM)) {
        return 0;
    }
    for (j = 1u; j < k; ++j) {
        if (!(b[2u + j] > b[1u + j])) {
            return 0;
        }
    }
    width = 2u * h + 1u;
    for (j = 0u; j < k; ++j) {
        const double *row = b + 2u + k + 2u * width * j;
        if (!pl_bounded(row, width, PL_MAX_ABS_UM) || !pl_bounded(row + width, width, PL_MAX_SLOPE_UM_PER_MM)) {
            return 0;
        }
    }
    return 1;
}

double pt_profile_series_eval(const double *blk, double theta_rev, double z_mm)
{
    const uint32_t h_n = (uint32_t)blk[0];
    const uint32_t k_n = (uint32_t)blk[1];
    const uint32_t width = 2u * h_n + 1u;
    const double *z = blk + 2;
    const double *lo, *hi = NULL;
    double w00 = 1.0, w10 = 0.0, w01 = 0.0, w11 = 0.0;
    double x, cx, sx, c0, u1 = 0.0, u2 = 0.0, v1 = 0.0, v2 = 0.0;
    uint32_t k = 0u, j;

    /* The knot interval and its cubic Hermite weights (the end knot holds outside). */
    if (k_n > 1u && z_mm > z[0]) {
        if (!(z_mm < z[k_n - 1u])) {
            k = k_n - 1u;   /* also a NaN Z: the last knot, never an index outside the block */
        } else {
            double h, t;
            while (z_mm >= z[k + 1u]) {
                ++k;
            }
            h = z[k + 1u] - z[k];
            t = (z_mm - z[k]) / h;
            w00 = (1.0 + 2.0 * t) * ((1.0 - t) * (1.0 - t));
            w10 = t * ((1.0 - t) * (1.0 - t)) * h;
            w01 = t * t * (3.0 - 2.0 * t);
            w11 = t * t * (t - 1.0) * h;
            hi = blk + 2u + k_n + 2u * width * (k + 1u);
        }
    }
    lo = blk + 2u + k_n + 2u * width * k;
#define PL_COEF(i) (hi == NULL ? lo[i] \
                    : w00 * lo[i] + w10 * lo[width + (i)] + w01 * hi[i] + w11 * hi[width + (i)])
    /* Clenshaw: u_j = a_j + 2 cos(x) u_{j+1} - u_{j+2}, the cosine sum is u_1 cos x - u_2 and the
     * sine sum v_1 sin x; the angle within one revolution keeps the argument small. */
    x = theta_rev - rt_floor(theta_rev);
    cx = cos(PL_TWO_PI * x);
    sx = sin(PL_TWO_PI * x);
    for (j = h_n; j >= 1u; --j) {
        const double a = PL_COEF(2u * j - 1u);
        const double b = PL_COEF(2u * j);
        const double u0 = a + 2.0 * cx * u1 - u2;
        const double v0 = b + 2.0 * cx * v1 - v2;
        u2 = u1;
        u1 = u0;
        v2 = v1;
        v1 = v0;
    }
    c0 = PL_COEF(0u);
#undef PL_COEF
    return c0 + (u1 * cx - u2) + v1 * sx;
}

int pt_schedule_validate(const pt_schedule *s, uint32_t *bad_op)
{
    uint32_t i;
    int profile = 0;
    int after_wait = 0;
    uint32_t wait_sync = 0u;
    int st = PT_SCHED_OK;

    if (s->n_ops > PT_SCHEDULE_MAX_OPS || s->n_pool > PT_PROFILE_POOL_DOUBLES) {
        if (bad_op) {
            *bad_op = PT_SCHEDULE_MAX_OPS;
        }
        return PT_SCHED_ERR_SIZE;
    }
    for (i = 0; i < s->n_ops && st == PT_SCHED_OK; ++i) {
        const pt_op *op = &s->ops[i];
        if (op->kind < PT_OP_OFFSET || op->kind > PT_OP_TABLE_ON) {
            st = PT_SCHED_ERR_KIND;
            break;
        }
        if (!rt_finite(op->target_um) || !rt_finite(op->ramp_revs) || !rt_finite(op->amplitude_pp_um)
            || !rt_finite(op->phase_deg) || !rt_finite(op->rate_um_per_s) || !rt_finite(op->timeout_s)
            || op->align_index > 1u) {
            st = PT_SCHED_ERR_VALUE;
            break;
        }
        if ((i > 0 && op->sync_index < s->ops[i - 1].sync_index)
            || (after_wait && op->sync_index <= wait_sync)) {
            /* The op after a WAIT must belong to a later sync point: the WAIT ends only when the
             * CNC moves past it. */
            st = PT_SCHED_ERR_ORDER;
            break;
        }
        after_wait = 0;
        switch (op->kind) {
        case PT_OP_OFFSET:
            if (!(op->ramp_revs > 0.0 && op->ramp_revs <= PL_MAX_REVS && fabs(op->target_um) <= PL_MAX_ABS_UM)) {
                st = PT_SCHED_ERR_VALUE;
            }
            break;
        case PT_OP_PROFILE_ON:
            if (profile) {
                st = PT_SCHED_ERR_ORDER;
            } else if (!(op->ramp_revs > 0.0 && op->ramp_revs <= PL_MAX_REVS && op->lobes >= 1u
                         && op->lobes <= PL_MAX_LOBES && op->amplitude_pp_um >= 0.0
                         && op->amplitude_pp_um <= PL_MAX_ABS_UM && fabs(op->phase_deg) <= 3600.0)) {
                st = PT_SCHED_ERR_VALUE;
            }
            profile = 1;
            break;
        case PT_OP_TABLE_ON:
            if (profile) {
                st = PT_SCHED_ERR_ORDER;
            } else if (!(op->ramp_revs > 0.0 && op->ramp_revs <= PL_MAX_REVS && fabs(op->phase_deg) <= 3600.0
                         && pt_profile_block_check(s->pool, s->n_pool, op->lobes))) {
                st = PT_SCHED_ERR_VALUE;
            }
            profile = 1;
            break;
        case PT_OP_PROFILE_OFF:
            if (!profile) {
                st = PT_SCHED_ERR_ORDER;
            } else if (!(op->ramp_revs > 0.0 && op->ramp_revs <= PL_MAX_REVS)) {
                st = PT_SCHED_ERR_VALUE;
            }
            profile = 0;
            break;
        case PT_OP_RETRACT:
            if (!(op->target_um >= 0.0 && op->target_um <= PL_MAX_ABS_UM && op->rate_um_per_s > 0.0)) {
                st = PT_SCHED_ERR_VALUE;
            }
            profile = 0;
            break;
        default: /* PT_OP_WAIT */
            if (!(op->timeout_s > 0.0)) {
                st = PT_SCHED_ERR_VALUE;
            }
            after_wait = 1;
            wait_sync = op->sync_index;
            break;
        }
        if (st != PT_SCHED_OK) {
            break;
        }
    }
    if (st != PT_SCHED_OK && bad_op) {
        *bad_op = i;
    }
    return st;
}

static uint32_t pl_u32(const uint8_t *b)
{
    return (uint32_t)b[0] | ((uint32_t)b[1] << 8) | ((uint32_t)b[2] << 16) | ((uint32_t)b[3] << 24);
}

static double pl_f64(const uint8_t *b)
{
    uint64_t u = 0u;
    double d;
    int k;
    for (k = 7; k >= 0; --k) {
        u = (u << 8) | (uint64_t)b[k];
    }
    memcpy(&d, &u, sizeof d);
    return d;
}

int pt_schedule_unpack(pt_schedule *s, const uint8_t *buf, size_t len)
{
    uint32_t n, i, version, n_pool;
    const uint8_t *pool;
    s->n_ops = 0u;
    s->n_pool = 0u;
    if (len < PT_SCHEDULE_HEADER_SIZE) {
        return PT_SCHED_ERR_SIZE;
    }
    version = (uint32_t)buf[4] | ((uint32_t)buf[5] << 8);
    n_pool = pl_u32(buf + 8);
    if (memcmp(buf, PT_SCHEDULE_MAGIC, 4) != 0
        || !(version == PT_SCHEDULE_VERSION_POOL || (version == PT_SCHEDULE_VERSION && n_pool == 0u))) {
        return PT_SCHED_ERR_HEADER;
    }
    n = (uint32_t)buf[6] | ((uint32_t)buf[7] << 8);
    if (n > PT_SCHEDULE_MAX_OPS || n_pool > PT_PROFILE_POOL_DOUBLES
        || len != PT_SCHEDULE_HEADER_SIZE + (size_t)n * PT_OP_PACKED_SIZE + (size_t)n_pool * 8u) {
        return PT_SCHED_ERR_SIZE;
    }
    pool = buf + PT_SCHEDULE_HEADER_SIZE + (size_t)n * PT_OP_PACKED_SIZE;
    for (i = 0; i < n_pool; ++i) {
        s->pool[i] = pl_f64(pool + 8u * (size_t)i);
    }
    s->n_pool = n_pool;
    for (i = 0; i < n; ++i) {
        const uint8_t *r = buf + PT_SCHEDULE_HEADER_SIZE + (size_t)i * PT_OP_PACKED_SIZE;
        pt_op *op = &s->ops[i];
        op->kind = pl_u32(r);
        op->sync_index = pl_u32(r + 4);
        op->align_index = pl_u32(r + 8);
        op->lobes = pl_u32(r + 12);
        op->target_um = pl_f64(r + 16);
        op->ramp_revs = pl_f64(r + 24);
        op->amplitude_pp_um = pl_f64(r + 32);
        op->phase_deg = pl_f64(r + 40);
        op->rate_um_per_s = pl_f64(r + 48);
        op->timeout_s = pl_f64(r + 56);
    }
    s->n_ops = n;
    return pt_schedule_validate(s, NULL);
}

int pt_player_init(pt_player *p, const pt_schedule *s, double initial_um)
{
    memset(p, 0, sizeof *p);
    p->status = pt_schedule_validate(s, NULL);
    if (p->status == PT_SCHED_OK && !rt_finite(initial_um)) {
        p->status = PT_SCHED_ERR_VALUE;
    }
    p->op = 0u;
    p->state = PT_OPST_PENDING;
    p->dir = 1;
    p->base_um = rt_finite(initial_um) ? initial_um : 0.0;
    p->last_setpoint_um = p->base_um;
    return p->status;
}

static double pl_profile(const pt_player *p, const pt_schedule *s, double phase_rev, double z_mm)
{
    double lobe;
    if (!p->profile_on) {
        return 0.0;
    }
    if (p->table) {
        return p->gain * pt_profile_series_eval(s->pool + p->table_offset, phase_rev - p->crest_rev, z_mm);
    }
    /* the position within one lobe: the unwrapped phase grows without bound, and cos of a small
     * argument is both cheaper and exact to the last bits of the phase */
    lobe = (double)p->lobes * (phase_rev - p->crest_rev);
    lobe = lobe - rt_floor(lobe);
    return p->gain * (0.5 * p->amplitude_pp_um) * cos(PL_TWO_PI * lobe);
}

static void pl_begin(pt_player *p, const pt_schedule *s, const pt_op *op, const pt_player_in *in)
{
    p->start_base_um = p->base_um;
    p->start_gain = p->gain;
    switch (op->kind) {
    case PT_OP_TABLE_ON:
        p->profile_on = 1;
        p->table = 1;
        p->table_offset = op->lobes;
        p->phase_deg = op->phase_deg;
        p->crest_rev = op->phase_deg / 360.0;
        p->gain = 0.0;
        p->start_gain = 0.0;
        break;
    case PT_OP_PROFILE_ON:
        p->profile_on = 1;
        p->table = 0;
        p->lobes = op->lobes;
        p->amplitude_pp_um = op->amplitude_pp_um;
        p->phase_deg = op->phase_deg;
        p->crest_rev = op->phase_deg / 360.0;
        p->gain = 0.0;
        p->start_gain = 0.0;
        break;
    case PT_OP_RETRACT:
        /* The whole set-point (profile included) is withdrawn from where it is now, so cancelling
         * the profile can never step the tool toward the work. */
        p->start_total_um = p->base_um + pl_profile(p, s, in->phase_rev, in->z_mm);
        p->retract_target_um = -op->target_um < p->start_total_um ? -op->target_um : p->start_total_um;
        p->profile_on = 0;
        p->gain = 0.0;
        p->base_um = p->start_total_um;
        break;
    default:
        break;
    }
}

/* Progress of a phase ramp, clamped to 0..1. */
static double pl_progress(const pt_player *p, const pt_op *op, double phase_rev)
{
    double u = (double)p->dir * (phase_rev - p->start_phase) / op->ramp_revs;
    if (u < 0.0) {
        return 0.0;
    }
    if (u > 1.0) {
        return 1.0;
    }
    return u;
}

/* Advances the running op; returns 1 when it completed (free_phase / free_t then set). */
static int pl_run(pt_player *p, const pt_op *op, const pt_player_in *in)
{
    double u, elapsed_s, base;
    switch (op->kind) {
    case PT_OP_OFFSET:
        u = pl_progress(p, op, in->phase_rev);
        if (u >= 1.0) {
            p->base_um = op->target_um;
            break;
        }
        p->base_um = p->start_base_um + (op->target_um - p->start_base_um) * u;
        return 0;
    case PT_OP_PROFILE_ON:
    case PT_OP_TABLE_ON:
        u = pl_progress(p, op, in->phase_rev);
        if (u >= 1.0) {
            p->gain = 1.0;
            break;
        }
        p->gain = u;
        return 0;
    case PT_OP_PROFILE_OFF:
        u = pl_progress(p, op, in->phase_rev);
        if (u >= 1.0) {
            p->gain = 0.0;
            p->profile_on = 0;
            break;
        }
        p->gain = p->start_gain * (1.0 - u);
        return 0;
    case PT_OP_RETRACT:
        elapsed_s = in->t_s - p->start_t;
        if (elapsed_s < 0.0) {
            elapsed_s = 0.0;
        }
        base = p->start_total_um - op->rate_um_per_s * elapsed_s;
        if (base > p->retract_target_um) {
            p->base_um = base;
            return 0;
        }
        p->base_um = p->retract_target_um;
        p->free_valid = 1;
        p->free_phase = in->phase_rev;
        p->free_t = p->start_t + (p->start_total_um - p->retract_target_um) / op->rate_um_per_s;
        return 1;
    default: /* PT_OP_WAIT */
        if (in->cnc_sync_index > op->sync_index) {
            p->free_valid = 1;
            p->free_phase = in->phase_rev;
            p->free_t = in->t_s;
            return 1;
        }
        return 0;
    }
    /* A phase ramp ended: the next op may start at its ideal end. */
    p->free_valid = 1;
    p->free_phase = p->start_phase + (double)p->dir * op->ramp_revs;
    p->free_t = in->t_s;
    return 1;
}

static void pl_output(const pt_player *p, const pt_schedule *s, pt_player_out *out, double profile_um)
{
    out->setpoint_um = p->last_setpoint_um;
    out->base_um = p->base_um;
    out->profile_um = profile_um;
    out->gain = p->profile_on ? p->gain : 0.0;
    out->op_index = p->op;
    out->op_state = p->state;
    out->done = p->op >= s->n_ops
                || (s->ops[p->op].kind == PT_OP_WAIT && p->state == PT_OPST_RUNNING);
    out->error = p->status;
}

void pt_player_eval(pt_player *p, const pt_schedule *s, const pt_player_in *in, pt_player_out *out)
{
    uint32_t guard;
    double profile_um;
    int dir_now = in->speed_rps < 0.0 ? -1 : 1;

    p->free_valid = 0;
    if (p->status != PT_SCHED_OK || !in->phase_valid || !rt_finite(in->phase_rev)
        || !rt_finite(in->t_s) || !rt_finite(in->speed_rps)) {
        /* Nothing can move without a trustworthy phase: hold the last set-point. */
        pl_output(p, s, out, p->last_setpoint_um - p->base_um);
        out->done = p->status == PT_SCHED_OK ? out->done : 0;
        return;
    }
    for (guard = 0u; guard <= s->n_ops && p->op < s->n_ops; ++guard) {
        const pt_op *op = &s->ops[p->op];
        if (p->state == PT_OPST_PENDING) {
            double ref_phase = p->free_valid ? p->free_phase : in->phase_rev;
            double ref_t = p->free_valid ? p->free_t : in->t_s;
            if (in->cnc_sync_index < op->sync_index) {
                break;
            }
            p->dir = dir_now;
            p->start_t = ref_t;
            if (op->align_index) {
                p->start_phase = p->dir > 0 ? ceil(ref_phase) : floor(ref_phase);
                p->state = PT_OPST_ARMED;
            } else {
                p->start_phase = ref_phase;
                pl_begin(p, s, op, in);
                p->state = PT_OPST_RUNNING;
            }
        }
        if (p->state == PT_OPST_ARMED) {
            if ((double)p->dir * (in->phase_rev - p->start_phase) < 0.0) {
                break;
            }
            p->start_t = in->t_s;
            pl_begin(p, s, op, in);
            p->state = PT_OPST_RUNNING;
        }
        p->free_valid = 0;
        if (!pl_run(p, op, in)) {
            break;
        }
        p->op += 1u;
        p->state = PT_OPST_PENDING;
    }
    profile_um = pl_profile(p, s, in->phase_rev, in->z_mm);
    p->last_setpoint_um = p->base_um + profile_um;
    pl_output(p, s, out, profile_um);
}

int pt_player_preview(const pt_player *p, const pt_schedule *s, const pt_player_in *in,
                      double dt_s, int n, double *out_um)
{
    pt_player ahead = *p;
    pt_player_in in_k = *in;
    pt_player_out o;
    int k;
    if (n > PT_PLAYER_PREVIEW_MAX) {
        n = PT_PLAYER_PREVIEW_MAX;
    }
    for (k = 1; k <= n; ++k) {
        in_k.phase_rev = in->phase_rev + (double)k * in->speed_rps * dt_s;
        in_k.t_s = in->t_s + (double)k * dt_s;
        pt_player_eval(&ahead, s, &in_k, &o);
        out_um[k - 1] = o.setpoint_um;
    }
    return n < 0 ? 0 : n;
}

uint32_t pt_player_active(const pt_player_out *out)
{
    return out->op_state == PT_OPST_RUNNING ? out->op_index : out->op_index - 1u;
}

void pt_player_run(pt_player *p, const pt_schedule *s, size_t n, const pt_player_io *io)
{
    size_t k;
    for (k = 0; k < n; ++k) {
        pt_player_in in;
        pt_player_out o;
        in.phase_rev = io->phase_rev[k];
        in.speed_rps = io->speed_rps[k];
        in.t_s = io->t_s[k];
        in.cnc_sync_index = io->cnc_sync_index[k];
        in.phase_valid = io->phase_valid[k] != 0u;
        in.z_mm = io->z_mm != NULL ? io->z_mm[k] : 0.0;
        pt_player_eval(p, s, &in, &o);
        if (io->setpoint_um) io->setpoint_um[k] = o.setpoint_um;
        if (io->base_um) io->base_um[k] = o.base_um;
        if (io->profile_um) io->profile_um[k] = o.profile_um;
        if (io->gain) io->gain[k] = o.gain;
        if (io->op_index) io->op_index[k] = o.op_index;
        if (io->op_state) io->op_state[k] = (uint32_t)o.op_state;
        if (io->done) io->done[k] = (uint32_t)o.done;
        if (io->active) io->active[k] = pt_player_active(&o);
    }
}
