/* The sim backend: the actuator plant simulator (csrc/plant.c), a quadrature encoder with
 * index pulse and the workpiece (csrc/cut.c), in process.  The spindle turns at the speed the
 * CNC side sets over the control channel ("speed_rpm 1280"); the same channel sets the CNC's
 * sync index, its tool position ("tool X Z SPAN FEED"), e-stop, a sensor failure, an extra
 * force and dropped index pulses (fault injection).
 *
 * Workpiece (a cut block in the configuration): each tick the tool -- the CNC's X minus the
 * actuator's position at the start of the tick -- cuts the part at the spindle angle of the
 * tick with the same routine as the dry run's batch (csrc/dry_run.c), and the force of the
 * chip enters the plant step of the tick.  The CNC's tool position arrives a few times per
 * revolution (the host relays the CNC's reports, each with the CNC time it spans): from each
 * report's arrival the tool moves in a straight line from where it was to the reported
 * position over that span, then holds -- it follows the CNC one report behind, never past
 * where the CNC has been (docs/daemon.md states the error).  The grid is allocated and filled
 * in `prepare` (I/O thread) in the slot the loop does not use and taken at `configure`: a new
 * configuration starts a fresh blank (the active one given again, a clear, keeps the part).
 *
 * Encoder: csrc/encoder_sim.h (the dry run's too), no offset; the control channel's
 * drop_index withholds every index pulse while it is set.
 *
 * Replay (rtd_backend_sim_replay, --replay): the world of a recorded dry run instead (csrc/
 * replay.h): each tick the record's encoder count, index, sync index and Z go to the tick and
 * its chip force into the plant step, in the order of the dry run's batch; every configuration
 * restarts the record at its first tick with a fresh plant, as a dry run starts; after the last
 * record the inputs hold at it.  What the tick made of each record is kept in memory (read and
 * allocated at start-up, written out after the last tick: rtd_backend_sim_replay_save).
 */
#define _POSIX_C_SOURCE 200809L

#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "cut.h"
#include "encoder_sim.h"
#include "link.h"
#include "plant.h"
#include "replay.h"
#include "rtd_backend.h"

/* A workpiece grid (csrc/cut.h): the loop uses one slot, prepare fills the other. */
typedef struct {
    double *r_mm, *before_pass_mm, *lead_top_mm;
    int64_t *last_pass;
    size_t cells, bins;
    pt_cut cut;            /* bound to these arrays by prepare */
} sim_grid;

/* The CNC's tool as last reported (control channel), published with a sequence lock. */
typedef struct {
    uint32_t seq;          /* odd while the I/O thread writes */
    int known;             /* 0: "tool away" (nothing reported yet): no cut */
    double x_mm, z_mm, span_s, lon_feed_mm_per_rev;
} sim_tool;

/* A replay: records and outputs allocated at start-up; pos is written by the real-time thread
 * only (atomic: the I/O thread reports it). */
typedef struct {
    pt_replay_in *in;
    pt_replay_out *out;
    uint32_t n;
    uint32_t pos;          /* next record of the running replay */
    int running;           /* a configuration has started it */
} sim_replay;

typedef struct {
    /* real-time thread only */
    rt_plant plant;
    int have_plant;
    double plant_block[RT_PLANT_BLOCK_LEN];
    uint64_t plant_seed;
    double dt_s;
    uint32_t cpr;
    double angle_rev;
    double speed_rpm_now;
    pt_encoder encoder;          /* the spindle's encoder (csrc/encoder_sim.h) */
    double position_at_read_um;  /* true tool position at the start of the tick */
    double angle_at_read_rev;    /* spindle angle of the tick */
    /* the workpiece: slot `active` in use by the loop (written by configure only) */
    sim_grid grid[2];
    int active;                  /* -1: no workpiece */
    int staged;                  /* slot prepared for the next configure, -1: none (no cut) */
    uint64_t tick;
    uint32_t tool_seq_seen;
    int tool_known;
    uint64_t tool_tick;          /* tick at which the report in use arrived */
    double tool_span_ticks;      /* ticks over which the tool goes to the reported position */
    double tool_from_x_mm, tool_from_z_mm, tool_x_mm, tool_z_mm, tool_feed;
    double cut_force_n;          /* of the last tick (atomic: sim_state reads it) */
    sim_tool tool_in;            /* written by the control channel */
    /* set by the control channel (I/O thread), read by the real-time thread: atomics */
    double speed_rpm;        /* target spindle speed, rpm (+ = the encoder counts up) */
    double accel_rpm_per_s;  /* 0: speed changes at once */
    double force_n;          /* force at the tool, N */
    uint32_t sync_index;     /* highest sync point the CNC has reached */
    int estop;
    int sensor_fault;        /* 1: the sensor reports out of range */
    int drop_index;          /* 1: index pulses are not delivered */
    /* fixed before the real-time thread starts */
    int replaying;
    sim_replay replay;
} sim_ctx;

static sim_ctx sim;

static double load_d(double *p)
{
    double v;
    __atomic_load(p, &v, __ATOMIC_RELAXED);
    return v;
}

static void store_d(double *p, double v)
{
    __atomic_store(p, &v, __ATOMIC_RELAXED);
}

static void grid_free(sim_grid *g)
{
    free(g->r_mm);
    free(g->before_pass_mm);
    free(g->lead_top_mm);
    free(g->last_pass);
    memset(g, 0, sizeof(*g));
}

/* I/O thread: the workpiece of the next configure in the slot the loop does not use. */
static int sim_prepare(rtd_backend *b, const rtd_backend_cfg *cfg, char *err, size_t cap)
{
    sim_ctx *s = (sim_ctx *)b->ctx;
    int slot = __atomic_load_n(&s->active, __ATOMIC_ACQUIRE) == 0 ? 1 : 0;
    sim_grid *g = &s->grid[slot];
    const double *w = cfg->cut_block;
    double cells;
    size_t bins, i;
    s->staged = -1;
    if (w == NULL) {
        return 0;
    }
    if (s->replaying) {
        snprintf(err, cap, "cut block: the replay gives the force on the tool (--replay); a "
                           "configuration for a replay has no workpiece");
        return -1;
    }
    cells = w[PT_CUT_CFG_BINS_PER_REV] * w[PT_CUT_CFG_N_STATIONS];
    if (!(cells >= 4.0 && cells <= 16777216.0) || !(w[PT_CUT_CFG_N_STATIONS] >= 1.0)
        || !(w[PT_CUT_CFG_BINS_PER_REV] >= 4.0)) {
        snprintf(err, cap, "cut block: %.17g cells (bins x stations), at most 2^24", cells);
        return -1;
    }
    bins = (size_t)w[PT_CUT_CFG_BINS_PER_REV];
    if (g->cells != (size_t)cells || g->bins != bins) {
        grid_free(g);
        g->r_mm = malloc((size_t)cells * sizeof(double));
        g->before_pass_mm = malloc((size_t)cells * sizeof(double));
        g->last_pass = malloc((size_t)cells * sizeof(int64_t));
        g->lead_top_mm = malloc(bins * sizeof(double));
        if (g->r_mm == NULL || g->before_pass_mm == NULL || g->last_pass == NULL
            || g->lead_top_mm == NULL) {
            grid_free(g);
            snprintf(err, cap, "cut block: no memory for %.17g cells", cells);
            return -1;
        }
        g->cells = (size_t)cells;
        g->bins = bins;
    }
    /* the block checked (whole bins and stations: cells = bins x stations) before a write */
    if (pt_cut_init(&g->cut, w, PT_CUT_CFG_BLOCK_LEN, g->r_mm, g->before_pass_mm, g->last_pass,
                    g->lead_top_mm) != RT_OK) {
        snprintf(err, cap, "cut block: refused (csrc/cut.h: bins 4..2^20, widths > 0, edge "
                           "chip > 0, sub-samples 1..64)");
        return -1;
    }
    /* a fresh blank: every station the ring of the blank about the spindle axis */
    pt_cut_blank_ring((uint32_t)bins, cfg->cut_blank[0], cfg->cut_blank[1], cfg->cut_blank[2],
                      g->r_mm);
    for (i = 0; i < g->cells; i++) {
        g->r_mm[i] = g->r_mm[i % bins];
        g->before_pass_mm[i] = g->r_mm[i];
        g->last_pass[i] = INT64_MIN;
    }
    for (i = 0; i < bins; i++) {
        g->lead_top_mm[i] = -HUGE_VAL;
    }
    s->staged = slot;
    return 0;
}

static int sim_configure(rtd_backend *b, const rtd_backend_cfg *cfg)
{
    sim_ctx *s = (sim_ctx *)b->ctx;
    if (cfg->plant_block == NULL || !(cfg->dt_s > 0.0) || cfg->counts_per_rev < 4u) {
        return -1;
    }
    /* the workpiece prepare made ready (none: no part, no cutting force) */
    __atomic_store_n(&s->active, cfg->cut_block != NULL ? s->staged : -1, __ATOMIC_RELEASE);
    /* The same plant keeps its state across a reconfiguration (the tool does not jump); a
     * replay starts again from its first record with a fresh plant, as a dry run starts. */
    if (s->replaying) {
        __atomic_store_n(&s->replay.pos, 0u, __ATOMIC_RELAXED);
        s->replay.running = 1;
    }
    if (s->replaying || !s->have_plant || s->plant_seed != cfg->plant_seed
        || memcmp(s->plant_block, cfg->plant_block, sizeof(s->plant_block)) != 0) {
        if (rt_plant_load(&s->plant, cfg->plant_block, RT_PLANT_BLOCK_LEN, cfg->plant_seed)
            != RT_OK) {
            return -1;
        }
        memcpy(s->plant_block, cfg->plant_block, sizeof(s->plant_block));
        s->plant_seed = cfg->plant_seed;
        s->have_plant = 1;
    }
    if (s->cpr != cfg->counts_per_rev) {
        s->cpr = cfg->counts_per_rev;
        s->encoder.have_cell = 0;
    }
    s->dt_s = cfg->dt_s;
    return 0;
}

static void sim_encoder(sim_ctx *s)
{
    pt_encoder_spec spec = {0, 0, NULL, 0u, NULL, NULL, 0u, 0};
    spec.cpr = (int64_t)s->cpr;
    spec.drop_all = __atomic_load_n(&s->drop_index, __ATOMIC_RELAXED);
    (void)pt_encoder_sample(&s->encoder, &spec, s->angle_rev);
}

/* The CNC's tool now: on the way from where it was when the last report arrived to that
 * report's position, covered in the report's span (then it holds there). */
static void sim_tool_now(const sim_ctx *s, double *x_mm, double *z_mm)
{
    double f = 1.0;
    if (s->tool_span_ticks > 0.0) {
        f = (double)(s->tick - s->tool_tick) / s->tool_span_ticks;
        f = f > 1.0 ? 1.0 : f;
    }
    *x_mm = s->tool_from_x_mm + (s->tool_x_mm - s->tool_from_x_mm) * f;
    *z_mm = s->tool_from_z_mm + (s->tool_z_mm - s->tool_from_z_mm) * f;
}

/* Real-time thread: a new tool report, if one was published whole since the last tick. */
static void sim_take_tool(sim_ctx *s)
{
    sim_tool *t = &s->tool_in;
    uint32_t q0 = __atomic_load_n(&t->seq, __ATOMIC_ACQUIRE), q1;
    int known;
    double x, z, span, feed;
    if ((q0 & 1u) || q0 == s->tool_seq_seen) {
        return;
    }
    known = __atomic_load_n(&t->known, __ATOMIC_RELAXED);
    x = load_d(&t->x_mm);
    z = load_d(&t->z_mm);
    span = load_d(&t->span_s);
    feed = load_d(&t->lon_feed_mm_per_rev);
    __atomic_thread_fence(__ATOMIC_ACQUIRE);
    q1 = __atomic_load_n(&t->seq, __ATOMIC_RELAXED);
    if (q1 != q0) {
        return;                  /* torn: the next tick takes it */
    }
    s->tool_seq_seen = q0;
    if (!known) {
        s->tool_known = 0;
        if (s->active >= 0) {
            pt_cut_break_path(&s->grid[s->active].cut);
        }
        return;
    }
    if (s->tool_known) {
        sim_tool_now(s, &s->tool_from_x_mm, &s->tool_from_z_mm);
    } else {
        s->tool_from_x_mm = x;
        s->tool_from_z_mm = z;
    }
    s->tool_known = 1;
    s->tool_tick = s->tick;
    s->tool_span_ticks = s->dt_s > 0.0 ? span / s->dt_s : 0.0;
    s->tool_x_mm = x;
    s->tool_z_mm = z;
    s->tool_feed = feed;
}

/* The record of this tick: the next one of a running replay, else where it stands (held at
 * the last one after the end). */
static const pt_replay_in *sim_replay_record(const sim_ctx *s)
{
    uint32_t k = s->replay.pos;
    return &s->replay.in[k < s->replay.n ? k : s->replay.n - 1u];
}

static void sim_read_inputs(rtd_backend *b, pt_tick_in *in)
{
    sim_ctx *s = (sim_ctx *)b->ctx;
    if (s->replaying) {
        const pt_replay_in *r = sim_replay_record(s);
        in->encoder_count = r->encoder_count;
        in->index_latch = r->index_latch;
        in->index_serial = r->index_serial;
        in->cnc_sync_index = r->cnc_sync_index;
        in->cnc_z_mm = r->z_mm;
    } else {
        if (s->cpr >= 4u) {
            sim_encoder(s);
        }
        in->encoder_count = (uint32_t)(uint64_t)s->encoder.cell;
        in->index_latch = s->encoder.latch;
        in->index_serial = s->encoder.serial;
    }
    if (s->have_plant) {
        in->sensor_um = s->plant.out.sensor_um;
        in->sensor_in_range = s->plant.out.in_range;
        s->position_at_read_um = s->plant.out.position_um;
    } else {
        in->sensor_um = 0.0;
        in->sensor_in_range = 1;
        s->position_at_read_um = 0.0;
    }
    if (__atomic_load_n(&s->sensor_fault, __ATOMIC_RELAXED)) {
        in->sensor_in_range = 0;
    }
    in->estop = __atomic_load_n(&s->estop, __ATOMIC_RELAXED);
    if (s->replaying) {
        return;          /* the record gave the CNC's side */
    }
    in->cnc_sync_index = __atomic_load_n(&s->sync_index, __ATOMIC_RELAXED);
    s->angle_at_read_rev = s->angle_rev;
    sim_take_tool(s);
    if (s->tool_known) {
        double x, z;
        sim_tool_now(s, &x, &z);
        in->cnc_z_mm = z;
    }
}

/* A replay's tick: keep what the tick made of the record, step the plant with its force (the
 * dry run's batch adds no other), go to the next record. */
static void sim_replay_outputs(sim_ctx *s, const pt_tick_out *out)
{
    sim_replay *r = &s->replay;
    const double extra_n = load_d(&s->force_n);
    double force_n = sim_replay_record(s)->force_n;
    if (extra_n != 0.0) {
        force_n += extra_n;
    }
    if (r->running && r->pos < r->n) {
        pt_replay_out *o = &r->out[r->pos];
        o->u_v = out->amp_cmd_v;
        o->done = (uint32_t)out->done;
        o->fault = (uint32_t)out->fault;
        __atomic_store_n(&r->pos, r->pos + 1u, __ATOMIC_RELEASE);
    }
    s->tick++;
    if (s->have_plant) {
        rt_plant_step(&s->plant, out->amp_cmd_v, force_n);
    }
}

static void sim_write_outputs(rtd_backend *b, const pt_tick_out *out)
{
    sim_ctx *s = (sim_ctx *)b->ctx;
    double target = load_d(&s->speed_rpm), accel = load_d(&s->accel_rpm_per_s);
    double cut_n = 0.0;
    if (s->replaying) {
        sim_replay_outputs(s, out);
        return;
    }
    if (s->active >= 0 && s->tool_known) {
        /* the order of the dry run's batch (csrc/dry_run.h): the tool where the plant was at
         * the start of the tick cuts at the tick's angle, then the plant steps with the force */
        pt_cut_out co = {0.0, 0.0, 0.0, 0.0, 0.0};
        double x, z, feed = s->tool_feed;
        sim_tool_now(s, &x, &z);
        pt_cut_tick(&s->grid[s->active].cut, s->angle_at_read_rev,
                    x - s->position_at_read_um / 1000.0, z,
                    feed > 0.0 ? 1 : (feed < 0.0 ? -1 : 0), feed < 0.0 ? -feed : feed, &co);
        cut_n = co.feed_n;
    }
    store_d(&s->cut_force_n, cut_n);
    s->tick++;
    if (s->have_plant) {
        rt_plant_step(&s->plant, out->amp_cmd_v, load_d(&s->force_n) + cut_n);
    }
    if (s->dt_s > 0.0) {
        if (accel > 0.0) {
            double step = accel * s->dt_s;
            double d = target - s->speed_rpm_now;
            s->speed_rpm_now += d > step ? step : (d < -step ? -step : d);
        } else {
            s->speed_rpm_now = target;
        }
        s->angle_rev += s->speed_rpm_now / 60.0 * s->dt_s;
    }
}

static int parse_flag(const char *v, int *out)
{
    char *end;
    long x = strtol(v, &end, 10);
    if (end == v || (x != 0 && x != 1)) {
        return -1;
    }
    *out = (int)x;
    return 0;
}

/* "tool away" | "tool X_MM Z_MM SPAN_S LON_FEED_MM_PER_REV" (I/O thread). */
static int sim_tool_command(sim_ctx *s, const char *args, char *reply, size_t cap)
{
    double v[4];
    char extra[2];
    sim_tool *t = &s->tool_in;
    uint32_t q;
    char away[8];
    int known = 1;
    int n = sscanf(args, " %lf %lf %lf %lf %1s", &v[0], &v[1], &v[2], &v[3], extra);
    if (n != 4) {
        if (sscanf(args, " %7s %1s", away, extra) == 1 && strcmp(away, "away") == 0) {
            known = 0;
            v[0] = v[1] = v[2] = v[3] = 0.0;
        } else {
            snprintf(reply, cap, "{\"event\": \"error\", \"error\": \"tool: expected "
                                 "X_MM Z_MM SPAN_S LON_FEED_MM_PER_REV, or away\"}");
            return -1;
        }
    }
    for (n = 0; n < 4; n++) {
        if (!(v[n] == v[n]) || v[n] - v[n] != 0.0 || fabs(v[n]) > 1.0e6
            || (n == 2 && !(v[n] >= 0.0 && v[n] <= 10.0))) {
            snprintf(reply, cap, "{\"event\": \"error\", \"error\": \"tool: bad number "
                                 "(span 0..10 s)\"}");
            return -1;
        }
    }
    q = __atomic_load_n(&t->seq, __ATOMIC_RELAXED);
    __atomic_store_n(&t->seq, q + 1u, __ATOMIC_RELAXED);
    __atomic_thread_fence(__ATOMIC_RELEASE);
    __atomic_store_n(&t->known, known, __ATOMIC_RELAXED);
    store_d(&t->x_mm, v[0]);
    store_d(&t->z_mm, v[1]);
    store_d(&t->span_s, v[2]);
    store_d(&t->lon_feed_mm_per_rev, v[3]);
    __atomic_store_n(&t->seq, q + 2u, __ATOMIC_RELEASE);
    snprintf(reply, cap, "{\"event\": \"ok\", \"set\": \"tool\", \"value\": \"%s\"}",
             known ? "reported" : "away");
    return 0;
}

/* "replay": how far the replay has got (I/O thread). */
static int sim_replay_state(sim_ctx *s, char *reply, size_t cap)
{
    if (!s->replaying) {
        snprintf(reply, cap, "{\"event\": \"error\", \"error\": \"replay: no replay "
                             "(piezoturn-rtd --replay FILE)\"}");
        return -1;
    }
    snprintf(reply, cap, "{\"event\": \"replay\", \"records\": %lu, \"played\": %lu}",
             (unsigned long)s->replay.n,
             (unsigned long)__atomic_load_n(&s->replay.pos, __ATOMIC_ACQUIRE));
    return 0;
}

static int sim_control(rtd_backend *b, const char *line, char *reply, size_t cap)
{
    sim_ctx *s = (sim_ctx *)b->ctx;
    char key[32];
    char val[64];
    char *end;
    int n = sscanf(line, "%31s %63s", key, val);
    if (n == 1 && strcmp(key, "sim_state") == 0) {
        snprintf(reply, cap,
                 "{\"event\": \"sim_state\", \"speed_rpm\": %.6g, \"sync_index\": %u, "
                 "\"estop\": %d, \"sensor_fault\": %d, \"force_n\": %.6g, \"drop_index\": %d, "
                 "\"workpiece\": %d, \"tool_known\": %d, \"tool_x_mm\": %.9g, "
                 "\"tool_z_mm\": %.9g, \"cut_force_n\": %.6g}",
                 load_d(&s->speed_rpm), __atomic_load_n(&s->sync_index, __ATOMIC_RELAXED),
                 __atomic_load_n(&s->estop, __ATOMIC_RELAXED),
                 __atomic_load_n(&s->sensor_fault, __ATOMIC_RELAXED), load_d(&s->force_n),
                 __atomic_load_n(&s->drop_index, __ATOMIC_RELAXED),
                 __atomic_load_n(&s->active, __ATOMIC_RELAXED) >= 0,
                 __atomic_load_n(&s->tool_in.known, __ATOMIC_RELAXED), load_d(&s->tool_in.x_mm),
                 load_d(&s->tool_in.z_mm), load_d(&s->cut_force_n));
        return 0;
    }
    if (n == 1 && strcmp(key, "replay") == 0) {
        return sim_replay_state(s, reply, cap);
    }
    if (s->replaying && (strcmp(key, "tool") == 0 || strcmp(key, "speed_rpm") == 0
                         || strcmp(key, "accel_rpm_per_s") == 0 || strcmp(key, "sync") == 0
                         || strcmp(key, "drop_index") == 0)) {
        snprintf(reply, cap, "{\"event\": \"error\", \"error\": \"%s: the replay gives the "
                             "spindle, the encoder and the CNC (--replay)\"}", key);
        return -1;
    }
    if (strncmp(line, "tool ", 5) == 0 || strcmp(line, "tool") == 0) {
        return sim_tool_command(s, line + 4, reply, cap);
    }
    if (n != 2) {
        snprintf(reply, cap, "{\"event\": \"error\", \"error\": \"expected: NAME VALUE\"}");
        return -1;
    }
    if (strcmp(key, "speed_rpm") == 0 || strcmp(key, "accel_rpm_per_s") == 0
        || strcmp(key, "force_n") == 0) {
        double x = strtod(val, &end);
        if (end == val || !(x == x) || x - x != 0.0
            || (strcmp(key, "accel_rpm_per_s") == 0 && x < 0.0)) {
            snprintf(reply, cap, "{\"event\": \"error\", \"error\": \"%s: bad number\"}", key);
            return -1;
        }
        store_d(key[0] == 's' ? &s->speed_rpm : key[0] == 'a' ? &s->accel_rpm_per_s : &s->force_n,
                x);
    } else if (strcmp(key, "sync") == 0) {
        unsigned long x = strtoul(val, &end, 10);
        if (end == val || x > 0xFFFFFFFFul) {
            snprintf(reply, cap, "{\"event\": \"error\", \"error\": \"sync: bad index\"}");
            return -1;
        }
        __atomic_store_n(&s->sync_index, (uint32_t)x, __ATOMIC_RELAXED);
    } else if (strcmp(key, "estop") == 0 || strcmp(key, "sensor_fault") == 0
               || strcmp(key, "drop_index") == 0) {
        int f;
        if (parse_flag(val, &f) != 0) {
            snprintf(reply, cap, "{\"event\": \"error\", \"error\": \"%s: expected 0 or 1\"}", key);
            return -1;
        }
        __atomic_store_n(key[0] == 'e' ? &s->estop : key[0] == 's' ? &s->sensor_fault
                                                                    : &s->drop_index,
                         f, __ATOMIC_RELAXED);
    } else {
        snprintf(reply, cap, "{\"event\": \"error\", \"error\": \"unknown sim input %s\"}", key);
        return -1;
    }
    snprintf(reply, cap, "{\"event\": \"ok\", \"set\": \"%s\", \"value\": \"%s\"}", key, val);
    return 0;
}

static void replay_free(sim_replay *r)
{
    free(r->in);
    free(r->out);
    memset(r, 0, sizeof(*r));
}

static void sim_close(rtd_backend *b)
{
    sim_ctx *s = (sim_ctx *)b->ctx;
    __atomic_store_n(&s->active, -1, __ATOMIC_RELEASE);
    grid_free(&s->grid[0]);
    grid_free(&s->grid[1]);
    replay_free(&s->replay);
    s->replaying = 0;
}

/* ---- the replay files (csrc/replay.h), read and written outside the real-time thread ---- */
/* the field accessors by the type names of replay.h's lists (GET_FIELD, PUT_FIELD) */
#define get_u32 link_get_u32
#define get_f64 link_get_f64
#define put_u32 link_put_u32
#define put_f64 link_put_f64

static void header_put(uint8_t *h, const char *magic, unsigned record_bytes, uint32_t n)
{
    memcpy(h, magic, 4);
    link_put_u16(h + 4, (uint16_t)PT_REPLAY_VERSION);
    link_put_u16(h + 6, (uint16_t)record_bytes);
    put_u32(h + 8, n);
    put_u32(h + 12, 0u);
}

/* Checks a header; the record count in *n, or -1 with the reason in err. */
static int header_check(const uint8_t *h, uint32_t *n, char *err, size_t cap)
{
    unsigned version = link_get_u16(h + 4);
    unsigned bytes = link_get_u16(h + 6);
    if (memcmp(h, PT_REPLAY_IN_MAGIC, 4) != 0) {
        snprintf(err, cap, "not a replay input (magic %s missing)", PT_REPLAY_IN_MAGIC);
        return -1;
    }
    if (version != PT_REPLAY_VERSION) {
        snprintf(err, cap, "replay version %u, this daemon reads %u", version, PT_REPLAY_VERSION);
        return -1;
    }
    if (bytes != PT_REPLAY_IN_BYTES || get_u32(h + 12) != 0u) {
        snprintf(err, cap, "records of %u bytes (reserved %lu), this daemon reads %u (reserved 0)",
                 bytes, (unsigned long)get_u32(h + 12), (unsigned)PT_REPLAY_IN_BYTES);
        return -1;
    }
    *n = get_u32(h + 8);
    if (*n < 1u || *n > PT_REPLAY_MAX_RECORDS) {
        snprintf(err, cap, "%lu records, expected 1..%lu", (unsigned long)*n,
                 (unsigned long)PT_REPLAY_MAX_RECORDS);
        return -1;
    }
    return 0;
}

/* Decodes record k of the file into r; -1 with the reason when a value is not usable. */
static int record_get(pt_replay_in *r, const uint8_t *p, uint32_t k, char *err, size_t cap)
{
#define GET_FIELD(name, type) r->name = get_##type(p); p += PT_REPLAY_SIZE_##type;
    PT_REPLAY_IN_FIELDS(GET_FIELD)
#undef GET_FIELD
    if (!rt_finite(r->z_mm) || !rt_finite(r->force_n)) {
        snprintf(err, cap, "record %lu: z_mm and force_n must be finite", (unsigned long)k);
        return -1;
    }
    return 0;
}

int rtd_backend_sim_replay(rtd_backend *b, const char *path, char *err, size_t cap)
{
    sim_ctx *s = (sim_ctx *)b->ctx;
    sim_replay *r = &s->replay;
    uint8_t h[PT_REPLAY_HEADER_BYTES], rec[PT_REPLAY_IN_BYTES];
    uint32_t n, k;
    int c;
    FILE *f = fopen(path, "rb");
    if (f == NULL) {
        snprintf(err, cap, "cannot open: %s", strerror(errno));
        return -1;
    }
    if (fread(h, 1, sizeof(h), f) != sizeof(h)) {
        snprintf(err, cap, "shorter than the %u-byte header", PT_REPLAY_HEADER_BYTES);
        fclose(f);
        return -1;
    }
    if (header_check(h, &n, err, cap) != 0) {
        fclose(f);
        return -1;
    }
    replay_free(r);
    r->in = malloc((size_t)n * sizeof(*r->in));
    r->out = calloc((size_t)n, sizeof(*r->out));
    if (r->in == NULL || r->out == NULL) {
        snprintf(err, cap, "no memory for %lu records", (unsigned long)n);
        replay_free(r);
        fclose(f);
        return -1;
    }
    for (k = 0; k < n; k++) {
        if (fread(rec, 1, sizeof(rec), f) != sizeof(rec)) {
            snprintf(err, cap, "truncated: %lu records announced, %lu there", (unsigned long)n,
                     (unsigned long)k);
            break;
        }
        if (record_get(&r->in[k], rec, k, err, cap) != 0) {
            break;
        }
    }
    c = k == n ? fgetc(f) : EOF;
    fclose(f);
    if (k == n && c != EOF) {
        snprintf(err, cap, "bytes after the last of its %lu records", (unsigned long)n);
        k = 0;
    }
    if (k != n) {
        replay_free(r);
        return -1;
    }
    r->n = n;
    s->replaying = 1;
    return 0;
}

int rtd_backend_sim_replay_save(rtd_backend *b, const char *path, char *err, size_t cap)
{
    sim_ctx *s = (sim_ctx *)b->ctx;
    const sim_replay *r = &s->replay;
    uint32_t played = __atomic_load_n(&r->pos, __ATOMIC_ACQUIRE), k;
    uint8_t h[PT_REPLAY_HEADER_BYTES], rec[PT_REPLAY_OUT_BYTES];
    int ok;
    FILE *f = fopen(path, "wb");
    if (f == NULL) {
        snprintf(err, cap, "cannot write: %s", strerror(errno));
        return -1;
    }
    header_put(h, PT_REPLAY_OUT_MAGIC, PT_REPLAY_OUT_BYTES, played);
    ok = fwrite(h, 1, sizeof(h), f) == sizeof(h);
    for (k = 0; ok && k < played; k++) {
        uint8_t *p = rec;
        const pt_replay_out *o = &r->out[k];
#define PUT_FIELD(name, type) put_##type(p, o->name); p += PT_REPLAY_SIZE_##type;
        PT_REPLAY_OUT_FIELDS(PUT_FIELD)
#undef PUT_FIELD
        ok = fwrite(rec, 1, sizeof(rec), f) == sizeof(rec);
    }
    if (fclose(f) != 0 || !ok) {
        snprintf(err, cap, "cannot write: %s", strerror(errno));
        return -1;
    }
    return 0;
}

static double sim_tool_position_um(rtd_backend *b)
{
    return ((sim_ctx *)b->ctx)->position_at_read_um;
}

int rtd_backend_sim_open(rtd_backend *b)
{
    /* a second open (the fuzz target's reset) gives back the grids of the first */
    grid_free(&sim.grid[0]);
    grid_free(&sim.grid[1]);
    replay_free(&sim.replay);
    memset(&sim, 0, sizeof(sim));
    sim.active = -1;
    sim.staged = -1;
    b->name = "sim";
    b->ctx = &sim;
    b->simulated_clock = 1;   /* the plant and the spindle only move when the loop ticks */
    b->prepare = sim_prepare;
    b->configure = sim_configure;
    b->read_inputs = sim_read_inputs;
    b->write_outputs = sim_write_outputs;
    b->control = sim_control;
    b->close = sim_close;
    b->tool_position_um = sim_tool_position_um;
    return 0;
}
