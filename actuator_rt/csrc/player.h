/* Schedule player: the PhaseSchedule evaluated at a spindle phase, one tick at a time.
 *
 * A PhaseSchedule is a flat array of operations run in order on the actuator's own timeline
 * (docs/schedule.md; actuator_rt/schedule.py mirrors the structs and packs them to bytes).
 * Op i starts when the CNC has reached sync point ops[i].sync_index (cnc_sync_index >= it) and
 * op i-1 is complete; with align_index set it starts at the next index pulse (next whole
 * revolution in the direction of rotation).  Positions are um, + = into the work.
 *
 *   PT_OP_OFFSET       M150: base offset from its present value to target_um, linear in phase over
 *                      ramp_revs revolutions (an Archimedean spiral on the part).
 *   PT_OP_PROFILE_ON   M154: adds (amplitude_pp_um / 2) cos(2 pi lobes (phase - phase_deg / 360)),
 *                      its gain ramped 0 -> 1 over ramp_revs.
 *   PT_OP_TABLE_ON     M156: adds the profile series whose block starts at pool[lobes] (see
 *                      "Profile series" below), rotated by phase_deg, at the tick's Z, its gain
 *                      ramped 0 -> 1 over ramp_revs.  One profile (M154 or M156) at a time.
 *   PT_OP_PROFILE_OFF  M155: profile gain ramped to 0 over ramp_revs (either kind).
 *   PT_OP_RETRACT      M151: cancels the profile and withdraws the whole set-point to
 *                      -target_um (target_um = retract distance >= 0) at rate_um_per_s, in time;
 *                      never toward the work (a set-point already below -target_um stays).
 *   PT_OP_WAIT         M159: a barrier; while the player stands at it, done = 1; it completes
 *                      when the CNC moves past (cnc_sync_index > sync_index).  timeout_s is the
 *                      CNC-side alarm time, carried for the host, not acted on here.
 * Set-point = base + gain * (amplitude_pp_um / 2) * cos(2 pi lobes (phase_rev - phase_deg / 360)),
 * or base + gain * d(phase_rev - phase_deg / 360, z_mm) for a profile series d.
 *
 * Profile series (actuator_rt/profile_series.py writes them): a block of doubles in the
 * schedule's pool, H, K (exact integers), the knots z_0 < .. < z_{K-1} (mm), then per knot the
 * 2H + 1 values c_0, a_1, b_1, .., a_H, b_H (um) and their 2H + 1 Z slopes (um/mm):
 *     d(theta, z_k) = c_0 + sum_h a_h cos(2 pi h theta) + b_h sin(2 pi h theta),  theta in rev,
 * each coefficient cubic Hermite in Z between knots (the end knot outside them).
 * A chained op whose start condition already holds when its predecessor ends starts at the
 * predecessor's ideal end phase, so geometry does not depend on the tick rate.
 * No allocation, no system calls.  reference_player.py repeats every operation in the same order.
 */
#ifndef PT_PLAYER_H
#define PT_PLAYER_H

#include <stddef.h>
#include <stdint.h>

#define PT_SCHEDULE_MAX_OPS 256
#define PT_PLAYER_PREVIEW_MAX 32
/* Packed form (little-endian): header "PTSC", u16 version, u16 n_ops, u32 n_pool, then
 * n_ops records of PT_OP_PACKED_SIZE bytes: u32 kind, sync_index, align_index, lobes, then the
 * doubles target_um, ramp_revs, amplitude_pp_um, phase_deg, rate_um_per_s, timeout_s; then
 * n_pool doubles of the coefficient pool.  Version 1 has no pool (its n_pool word is 0);
 * version 2 carries one (the host writes version 1 whenever the pool is empty). */
#define PT_SCHEDULE_MAGIC "PTSC"
#define PT_SCHEDULE_VERSION 1u
#define PT_SCHEDULE_VERSION_POOL 2u
#define PT_SCHEDULE_HEADER_SIZE 12u
#define PT_OP_PACKED_SIZE 64u
#define PT_PROFILE_POOL_DOUBLES 2000u
#define PT_PROFILE_MAX_HARMONICS 400u
#define PT_PROFILE_MAX_KNOTS 64u
#define PT_SCHEDULE_MAX_PACKED_SIZE \
    (PT_SCHEDULE_HEADER_SIZE + PT_SCHEDULE_MAX_OPS * PT_OP_PACKED_SIZE + PT_PROFILE_POOL_DOUBLES * 8u)

typedef enum {
    PT_OP_OFFSET = 1,
    PT_OP_PROFILE_ON = 2,
    PT_OP_PROFILE_OFF = 3,
    PT_OP_RETRACT = 4,
    PT_OP_WAIT = 5,
    PT_OP_TABLE_ON = 6
} pt_op_kind;

typedef struct {
    uint32_t kind;            /* pt_op_kind */
    uint32_t sync_index;      /* CNC sync point that must be reached before the op starts */
    uint32_t align_index;     /* 1: start at the next index pulse */
    uint32_t lobes;           /* PROFILE_ON: Q, lobes per revolution, 1..1000; TABLE_ON: the
                               * offset of its series block in the pool, doubles */
    double target_um;         /* OFFSET: new base offset, um; RETRACT: retract distance, um >= 0 */
    double ramp_revs;         /* OFFSET, PROFILE_ON, TABLE_ON, PROFILE_OFF: ramp, rev > 0 */
    double amplitude_pp_um;   /* PROFILE_ON: P, peak-to-peak, um >= 0 */
    double phase_deg;         /* PROFILE_ON: R, deg; TABLE_ON: rotation of the table, deg */
    double rate_um_per_s;     /* RETRACT: withdraw rate, um/s > 0 */
    double timeout_s;         /* WAIT: CNC-side timeout, s > 0 */
} pt_op;

typedef struct {
    uint32_t n_ops;
    pt_op ops[PT_SCHEDULE_MAX_OPS];
    uint32_t n_pool;                          /* doubles used in pool */
    double pool[PT_PROFILE_POOL_DOUBLES];     /* the series blocks of the TABLE_ON ops */
} pt_schedule;

typedef enum {
    PT_SCHED_OK = 0,
    PT_SCHED_ERR_SIZE = 1,      /* too many ops or pool doubles, or a buffer of the wrong length */
    PT_SCHED_ERR_HEADER = 2,    /* bad magic or version */
    PT_SCHED_ERR_KIND = 3,      /* unknown op kind */
    PT_SCHED_ERR_VALUE = 4,     /* a field not finite or out of its range, a bad series block */
    PT_SCHED_ERR_ORDER = 5      /* sync_index decreasing, profile on while on / off while off */
} pt_schedule_status;

/* Op states. */
typedef enum {
    PT_OPST_PENDING = 0,   /* waiting for the CNC sync point */
    PT_OPST_ARMED = 1,     /* sync reached, waiting for the next index */
    PT_OPST_RUNNING = 2
} pt_op_state;

typedef struct {
    double phase_rev;          /* unwrapped phase at which to evaluate (normally the predicted one) */
    double speed_rps;          /* its sign is the direction of rotation */
    double t_s;                /* time, s (monotonic; only retracts use it) */
    uint32_t cnc_sync_index;   /* highest sync point the CNC has reached */
    int phase_valid;           /* 0 until the tracker is homed: nothing starts, the set-point holds */
    double z_mm;               /* the CNC's Z, mm (where a profile series varies along Z) */
} pt_player_in;

typedef struct {
    double setpoint_um;        /* base + profile */
    double base_um;
    double profile_um;
    double gain;               /* profile gain 0..1 (0 while no profile is on) */
    uint32_t op_index;         /* current op = ops completed (n_ops when finished) */
    int op_state;              /* pt_op_state of the current op */
    int done;                  /* standing at a WAIT, or every op complete */
    int error;                 /* pt_schedule_status of the loaded schedule (nothing runs unless 0) */
} pt_player_out;

typedef struct {
    int status;                /* pt_schedule_status from pt_player_init */
    uint32_t op;               /* current op index */
    int state;                 /* pt_op_state */
    int dir;                   /* +1 / -1 direction captured at op start */
    double start_phase;        /* phase at which the current op starts / started, rev */
    double start_t;            /* time at which the current op started, s */
    double start_base_um;      /* base offset at op start */
    double start_gain;         /* profile gain at op start */
    double start_total_um;     /* RETRACT: whole set-point at op start */
    double retract_target_um;  /* RETRACT: where it ends */
    int free_valid;            /* an op completed in this evaluation: free_phase / free_t valid */
    double free_phase;         /* ideal end phase of the op that just completed */
    double free_t;
    double base_um;
    double gain;               /* profile gain 0..1 */
    int profile_on;
    int table;                 /* the profile is the series at pool[table_offset] (TABLE_ON) */
    uint32_t table_offset;
    uint32_t lobes;
    double amplitude_pp_um;
    double phase_deg;
    double crest_rev;          /* phase_deg / 360: the first crest, rev (once per profile) */
    double last_setpoint_um;
} pt_player;

/* Checks every field and the op order; PT_SCHED_OK or the first problem (and its op in *bad_op
 * if bad_op is not NULL). */
int pt_schedule_validate(const pt_schedule *s, uint32_t *bad_op);
/* Decodes the packed form into s, then validates it. */
int pt_schedule_unpack(pt_schedule *s, const uint8_t *buf, size_t len);
/* 1 if a valid series block starts at pool[offset] within n_pool doubles, else 0. */
int pt_profile_block_check(const double *pool, uint32_t n_pool, uint32_t offset);
/* The depth d(theta_rev, z_mm), um, of the series block at blk (checked), by Clenshaw's
 * recurrence: one cos and one sin, O(H) multiply-adds, no allocation. */
double pt_profile_series_eval(const double *blk, double theta_rev, double z_mm);

/* Starts the player at op 0 with base offset initial_um and no profile; returns
 * pt_schedule_validate(s). */
int pt_player_init(pt_player *p, const pt_schedule *s, double initial_um);
/* One tick: advances the ops and evaluates the set-point. */
void pt_player_eval(pt_player *p, const pt_schedule *s, const pt_player_in *in, pt_player_out *out);
/* Per-tick arrays of pt_player_run; any output pointer may be NULL (not recorded). */
typedef struct {
    const double *phase_rev, *speed_rps, *t_s;
    const uint32_t *cnc_sync_index, *phase_valid;
    const double *z_mm;        /* NULL: Z = 0 */
    double *setpoint_um, *base_um, *profile_um, *gain;
    uint32_t *op_index, *op_state, *done, *active;
} pt_player_io;

/* The op that has begun last: op_index while it runs, else op_index - 1 (-1 before the first, as
 * the uint32 0xFFFFFFFF). */
uint32_t pt_player_active(const pt_player_out *out);
/* n evaluations of pt_player_eval on the arrays of io (the ideal set-point of a dry run, the
 * replay of a live log, the tests). */
void pt_player_run(pt_player *p, const pt_schedule *s, size_t n, const pt_player_io *io);

/* Set-points the player will produce at k = 1..n ticks ahead (phase + k speed dt, t + k dt, same
 * sync index), from its present state, which it does not change.  n <= PT_PLAYER_PREVIEW_MAX
 * (larger n is cut); out_um holds n doubles.  Returns the number written. */
int pt_player_preview(const pt_player *p, const pt_schedule *s, const pt_player_in *in,
                      double dt_s, int n, double *out_um);

#endif
