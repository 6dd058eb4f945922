/* The piezoturn HAL realtime component's logic, without HAL (pz_loop.h). */
#include "pz_loop.h"

#include <math.h>
#include <stdio.h>
#include <string.h>

void pz_loop_init(pz_loop *L)
{
    memset(L, 0, sizeof(*L));
    (void)pt_rt_configure(&L->rt, NULL, 0u);   /* unconfigured: `config` latched, 0 V */
    pz_encoder_init(&L->enc, 4u);
    pz_download_init(&L->dl);
}

/* ------------------------------------------------------------------------------ the job */
static int job_finished(const pz_loop *L)
{
    const pt_schedule *s = &L->rt.schedule;
    uint32_t op = L->last_op;
    if (!L->armed || op >= s->n_ops) {
        return 1;
    }
    /* standing at a last M159 whose sync point the CNC has reached counts as finished */
    return op + 1u == s->n_ops && s->ops[op].kind == PT_OP_WAIT
           && L->done_index >= (int32_t)s->ops[op].sync_index;
}

/* A job under way: armed, neither aborted nor faulted, not finished. */
static int job_running(const pz_loop *L)
{
    return L->armed && !L->aborted && pt_rt_fault(&L->rt) == PT_FAULT_NONE && !job_finished(L);
}

static int32_t done_index(const pz_loop *L, uint32_t op, int fault, int32_t withhold_from)
{
    const pt_schedule *s = &L->rt.schedule;
    int32_t di;
    if (!L->armed) {
        return 0;                  /* nothing armed: every published index > 0 is not done */
    }
    if (fault != PT_FAULT_NONE) {
        return -1;
    }
    if (op >= s->n_ops) {
        di = INT32_MAX - 1;
    } else if (s->ops[op].kind == PT_OP_WAIT) {
        di = (int32_t)s->ops[op].sync_index;      /* standing at an M159: its point is done */
    } else {
        di = (int32_t)s->ops[op].sync_index - 1;
    }
    if (withhold_from > 0 && di > withhold_from - 1) {
        di = withhold_from - 1;
    }
    return di;
}

static void clear(pz_loop *L)
{
    pt_rt_clear_faults(&L->rt);    /* holds the safe set-point on an empty schedule */
    L->armed = 0;
    L->aborted = 0;
    L->jitter_max_ns = 0;
}

/* A program that stopped with work unfinished retracts; a released e-stop ends the job. */
static void follow_job(pz_loop *L, const pz_in *in)
{
    if (L->armed && L->prev_running && !in->program_running && !L->aborted && !job_finished(L)) {
        L->aborted = 1;
    }
    L->prev_running = in->program_running;
    if (pt_rt_fault(&L->rt) == PT_FAULT_ESTOP && !in->estop && !L->aborted) {
        pt_rt_clear_faults(&L->rt);
        L->armed = 0;
    }
}

static int state_of(const pz_loop *L, const pt_tick_out *o)
{
    if (!L->configured) {
        return PZ_ST_IDLE;
    }
    if (o->fault != PT_FAULT_NONE) {
        return PZ_ST_SAFE;
    }
    if (!L->armed) {
        return PZ_ST_CONFIGURED;
    }
    if (job_finished(L)) {
        return PZ_ST_DONE;
    }
    return o->op_index == 0u && o->op_state == PT_OPST_PENDING ? PZ_ST_ARMED : PZ_ST_RUNNING;
}

/* --------------------------------------------------------------------------- commands */
static int refuse(pz_loop *L, int status, const char *why)
{
    snprintf(L->error, sizeof(L->error), "%s", why);
    return status;
}

static int same_law(const rtd_cfg_blob *a, const rtd_cfg_blob *b)
{
    return memcmp(a->loop, b->loop, sizeof(a->loop)) == 0 && a->fb_kind == b->fb_kind
           && a->fb_n == b->fb_n && memcmp(a->fb, b->fb, a->fb_n * sizeof(double)) == 0
           && a->have_z == b->have_z && a->z_n == b->z_n
           && memcmp(a->z, b->z, a->z_n * sizeof(double)) == 0;
}

/* The new job's repetitive feedforward on the running loop (the law unchanged). */
static int swap_repetitive(pz_loop *L, const rtd_cfg_blob *c)
{
    if (c->have_rep) {
        if (pt_rt_load_repetitive(&L->rt, c->rep, c->rep_n) != RT_OK) {
            return refuse(L, PZ_S_BAD_VALUE, "the repetitive block was refused");
        }
    } else {
        L->rt.ctrl.rep_on = 0;     /* rt_ctrl has no unload: this job has no feedforward */
    }
    (void)pt_rt_set_repetitive_mode(&L->rt, c->rep_mode);
    return PZ_S_OK;
}

/* A new loop at the present set-point: the daemon's install (rtd_loop.c), link watchdog off. */
static int install(pz_loop *L, const rtd_cfg_blob *c)
{
    double initial_um = L->configured ? pt_supervisor_setpoint_um(&L->rt.supervisor) : 0.0;
    uint32_t cpr = (uint32_t)c->loop[PT_RT_CFG_COUNTS_PER_REV];
    if (pt_rt_configure_at(&L->rt, c->loop, PT_RT_CFG_BLOCK_LEN, initial_um) != RT_OK
        || pt_rt_load_feedback(&L->rt, c->fb_kind, c->fb, c->fb_n) != RT_OK
        || (c->have_z && pt_rt_load_zpetc(&L->rt, c->z, c->z_n) != RT_OK)
        || (c->have_rep && pt_rt_load_repetitive(&L->rt, c->rep, c->rep_n) != RT_OK)
        || pt_rt_set_repetitive_mode(&L->rt, c->rep_mode) != RT_OK) {
        (void)pt_rt_configure(&L->rt, NULL, 0u);
        L->configured = 0;
        return refuse(L, PZ_S_BAD_VALUE, "the loop refused a block of the configuration");
    }
    pt_rt_set_link_timeout_ticks(&L->rt, 0u);
    if ((int64_t)cpr != L->enc.counts_per_rev) {
        pz_encoder_init(&L->enc, cpr);
    }
    L->configured = 1;
    return PZ_S_OK;
}

static int take_config(pz_loop *L, const pz_in *in)
{
    rtd_cfg_blob *c = &L->staged;
    double dt_s;
    int st;
    if (job_running(L)) {
        return refuse(L, PZ_S_BAD_STATE, "a job is running: a new configuration only between jobs");
    }
    if (rtd_cfg_decode(c, L->dl.buf, L->dl.total, L->error, sizeof(L->error)) != 0) {
        return PZ_S_BAD_VALUE;
    }
    if (L->configured && same_law(c, &L->active)) {
        st = swap_repetitive(L, c);
    } else {
        dt_s = c->loop[PT_RT_CFG_DT_S];
        if (!(fabs(dt_s * 1.0e9 / (double)in->period_ns - 1.0) < 1e-6)) {
            snprintf(L->error, sizeof(L->error), "the configuration is for a %.6g Hz loop, this "
                     "thread runs at %.6g Hz", 1.0 / dt_s, 1.0e9 / (double)in->period_ns);
            return PZ_S_BAD_VALUE;
        }
        if (L->configured && fabs(L->rt.last_u_v) > PZ_RECONFIGURE_MAX_V) {
            snprintf(L->error, sizeof(L->error), "a new controller starts from rest at 0 V; the "
                     "command is %.1f V now", L->rt.last_u_v);
            return PZ_S_BAD_STATE;
        }
        st = install(L, c);
    }
    if (st == PZ_S_OK) {
        memcpy(&L->active, c, sizeof(*c));
        L->config_crc = L->dl.crc;
        L->armed = 0;
    }
    return st;
}

static int take_schedule(pz_loop *L)
{
    if (job_running(L)) {
        return refuse(L, PZ_S_BAD_STATE, "a job is running: the next schedule only after it");
    }
    if (L->dl.total > sizeof(L->schedule)) {
        return refuse(L, PZ_S_TOO_LARGE, "the schedule has more operations than the player holds");
    }
    memcpy(L->schedule, L->dl.buf, L->dl.total);
    L->schedule_len = L->dl.total;
    L->schedule_crc = L->dl.crc;
    return PZ_S_OK;
}

static int sync_of(double sync_index)
{
    if (!(sync_index >= 0.5)) {
        return 0;                  /* NaN and negatives read as "no sync point yet" */
    }
    return sync_index >= 2147483646.0 ? INT32_MAX - 1 : (int)floor(sync_index + 0.5);
}

static int arm(pz_loop *L, uint32_t crc, const pz_in *in)
{
    int fault = pt_rt_fault(&L->rt), st;
    if (!L->configured) {
        return refuse(L, PZ_S_BAD_STATE, "not configured: download a configuration first");
    }
    if (job_running(L)) {
        return refuse(L, PZ_S_BAD_STATE, "a job is running: arm the next one after it");
    }
    if (L->schedule_len == 0u || crc != L->schedule_crc) {
        return refuse(L, PZ_S_CRC_MISMATCH, "no downloaded schedule has this CRC");
    }
    if (sync_of(in->sync_index) != 0) {
        return refuse(L, PZ_S_BAD_STATE, "the sync index is not 0: the last program left its "
                                         "index on the output (M68 E.. Q0 first)");
    }
    if (fault == PT_FAULT_ESTOP || fault == PT_RT_FAULT_HOST_ABORT) {
        if (in->estop) {
            return refuse(L, PZ_S_BAD_STATE, "the machine is in e-stop");
        }
        pt_rt_clear_faults(&L->rt);
    } else if (fault != PT_FAULT_NONE) {
        snprintf(L->error, sizeof(L->error), "fault %s is latched: clear it first (reset pin)",
                 pt_rt_fault_name(fault));
        return PZ_S_BAD_STATE;
    }
    st = pt_rt_load_schedule(&L->rt, L->schedule, L->schedule_len);
    if (st != 0) {
        snprintf(L->error, sizeof(L->error), "the player refused the schedule (status %d)", st);
        return PZ_S_BAD_VALUE;
    }
    L->armed = 1;
    L->aborted = 0;
    L->prev_running = in->program_running;
    L->last_op = 0u;
    L->done_index = 0;
    return PZ_S_OK;
}

int pz_loop_command(pz_loop *L, const uint32_t *w, const pz_in *in)
{
    int status = PZ_S_OK;
    pz_dl_result r = pz_download_feed(&L->dl, w, &status);
    if (r == PZ_DL_NOTHING) {
        return 0;
    }
    L->error[0] = '\0';
    if (r == PZ_DL_BLOB) {
        status = L->dl.kind == PZ_BLOB_CONFIG ? take_config(L, in) : take_schedule(L);
    } else if (r == PZ_DL_COMMAND) {
        if (w[0] == PZ_CMD_ARM) {
            status = arm(L, w[2], in);
        } else if (w[0] == PZ_CMD_CLEAR) {
            clear(L);
        } else {
            L->aborted = 1;        /* ABORT: the tick gets host_abort until ARM or CLEAR */
        }
    }
    L->cmd_status = status;
    L->cmd_tick = (uint32_t)L->periods;
    L->cmd_ack = w[1];
    return 1;
}

/* ------------------------------------------------------------------------------ a period */
static uint32_t flags_of(const pz_loop *L, const pz_in *in, const pt_tick_out *o, int overrun)
{
    return (in->estop ? PZ_FLAG_ESTOP : 0u) | (L->aborted ? PZ_FLAG_ABORTED : 0u)
           | (o->done ? PZ_FLAG_DONE : 0u) | (o->homed ? PZ_FLAG_HOMED : 0u)
           | (in->sensor_ok ? PZ_FLAG_SENSOR_OK : 0u) | (overrun ? PZ_FLAG_OVERRUN : 0u)
           | (L->armed ? PZ_FLAG_ARMED : 0u) | (L->enc.homed ? PZ_FLAG_ENCODER_HOMED : 0u);
}

/* The measured interval since the last period, ns (0 on the first); 1 in *overrun when it is
 * longer than the nominal period by more than the stall limit. */
static int32_t measure_period(pz_loop *L, const pz_in *in, int *overrun)
{
    int64_t dt = L->last_now_ns != 0 ? in->now_ns - L->last_now_ns : 0, jitter;
    L->last_now_ns = in->now_ns;
    *overrun = 0;
    if (dt == 0) {
        return 0;
    }
    jitter = dt > in->period_ns ? dt - in->period_ns : in->period_ns - dt;
    if (jitter > L->jitter_max_ns) {
        L->jitter_max_ns = jitter;
    }
    if (in->stall_limit_us > 0.0 && (double)(dt - in->period_ns) > in->stall_limit_us * 1.0e3) {
        *overrun = 1;
        L->overruns += 1u;
    }
    return dt > INT32_MAX ? INT32_MAX : (int32_t)dt;
}

void pz_loop_step(pz_loop *L, const pz_in *in, pz_out *out, pz_record *rec)
{
    pz_encoder_out e;
    pt_tick_in ti;
    pt_tick_out to;
    int overrun;
    int32_t period = measure_period(L, in, &overrun);

    pz_encoder_update(&L->enc, in->spindle_revs, in->index_enable, &e);
    if (in->reset && !L->prev_reset) {
        clear(L);
    }
    L->prev_reset = in->reset;
    follow_job(L, in);

    ti.encoder_count = e.count;
    ti.index_latch = e.index_latch;
    ti.index_serial = e.index_serial;
    ti.sensor_um = in->sensor_um;
    ti.sensor_in_range = in->sensor_ok;
    ti.cnc_sync_index = (uint32_t)sync_of(in->sync_index);
    ti.estop = in->estop;
    ti.ticks_since_host_msg = 0u;
    ti.deadline_overrun = overrun;
    ti.host_abort = L->aborted;
    ti.cnc_z_mm = 0.0;   /* no Z pin yet (issue 15): a profile series plays its Z = 0 section */
    pt_rt_tick(&L->rt, &ti, &to);

    L->last_op = to.op_index;
    L->last_fault = to.fault;
    L->done_index = done_index(L, to.op_index, to.fault, in->withhold_from);

    /* the pins the record does not carry (the others are written from the record) */
    out->error_um = to.error_um;
    out->speed_rps = to.speed_rps;
    out->index_enable = e.index_enable;
    out->fault_out = !L->configured || (to.fault != PT_FAULT_NONE && to.fault != PT_FAULT_ESTOP
                                        && to.fault != PT_RT_FAULT_HOST_ABORT);
    out->homed = to.homed;
    out->state = state_of(L, &to);
    out->jitter_max_ns = L->jitter_max_ns > INT32_MAX ? INT32_MAX : (int32_t)L->jitter_max_ns;

    rec->tick = (uint32_t)L->periods;
    rec->revs = e.revs;
    rec->request_um = to.request_um;
    rec->setpoint_um = to.setpoint_um;
    rec->sensor_um = in->sensor_um;
    rec->cmd_volts = to.amp_cmd_v;
    rec->current_a = to.current_a;
    rec->phase_rev = to.phase_rev;
    rec->count = e.count;
    rec->index_latch = e.index_latch;
    rec->index_serial = e.index_serial;
    rec->sync = (int32_t)ti.cnc_sync_index;
    rec->op_index = (int32_t)to.op_index;
    rec->op_state = to.op_state;
    rec->fault = to.fault;
    rec->safe_state = to.safe_state;
    rec->done_index = L->done_index;
    rec->flags = flags_of(L, in, &to, overrun);
    rec->period_ns = period;
    L->periods += 1u;
}

int pz_loop_done(const pz_loop *L, double sync_index)
{
    return L->done_index >= sync_of(sync_index);
}
