/* The full real-time tick (see rt_tick.h for the order). */
#include "rt_tick.h"

#include <string.h>

/* An exact integer in lo..hi stored as a double. */
static int tick_uint(double v, double lo, double hi, uint32_t *out)
{
    if (!rt_finite(v) || v < lo || v > hi) {
        return 0;
    }
    *out = (uint32_t)v;
    return (double)*out == v;
}

rt_status pt_rt_cfg_from_block(pt_rt_cfg *cfg, const double *w, size_t n)
{
    uint32_t cpr, tol, trip, link;
    if (n != PT_RT_CFG_BLOCK_LEN) {
        return RT_ERR_SIZE;
    }
    if (!rt_all_finite(w, n)) {
        return RT_ERR_VALUE;
    }
    if (!(w[PT_RT_CFG_DT_S] > 0.0) || !(w[PT_RT_CFG_U_MIN_V] < w[PT_RT_CFG_U_MAX_V])
        || !tick_uint(w[PT_RT_CFG_COUNTS_PER_REV], 4.0, 1073741824.0, &cpr)
        || !tick_uint(w[PT_RT_CFG_INDEX_TOLERANCE_COUNTS], 0.0, 1073741824.0, &tol)
        || !tick_uint(w[PT_RT_CFG_CURRENT_TRIP_TICKS], 1.0, 4294967295.0, &trip)
        || !tick_uint(w[PT_RT_CFG_LINK_TIMEOUT_TICKS], 0.0, 4294967295.0, &link)
        || !(w[PT_RT_CFG_LATENCY_LEAD_S] >= -1.0 && w[PT_RT_CFG_LATENCY_LEAD_S] <= 1.0)
        || !(w[PT_RT_CFG_OPEN_LOOP_GAIN_UM_PER_V] > 0.0)) {
        return RT_ERR_VALUE;
    }
    cfg->dt_s = w[PT_RT_CFG_DT_S];
    cfg->u_min_v = w[PT_RT_CFG_U_MIN_V];
    cfg->u_max_v = w[PT_RT_CFG_U_MAX_V];
    cfg->latency_lead_s = w[PT_RT_CFG_LATENCY_LEAD_S];
    cfg->open_loop_gain_um_per_v = w[PT_RT_CFG_OPEN_LOOP_GAIN_UM_PER_V];
    cfg->tracker.counts_per_rev = cpr;
    cfg->tracker.dt_s = cfg->dt_s;
    cfg->tracker.loop_freq_hz = w[PT_RT_CFG_LOOP_FREQ_HZ];
    cfg->tracker.index_tolerance_counts = tol;
    cfg->tracker.missing_index_revs = w[PT_RT_CFG_MISSING_INDEX_REVS];
    cfg->supervisor.dt_s = cfg->dt_s;
    cfg->supervisor.stroke_min_um = w[PT_RT_CFG_STROKE_MIN_UM];
    cfg->supervisor.stroke_max_um = w[PT_RT_CFG_STROKE_MAX_UM];
    cfg->supervisor.slew_limit_um_per_s = w[PT_RT_CFG_SLEW_LIMIT_UM_PER_S];
    cfg->supervisor.sensor_range_um = w[PT_RT_CFG_SENSOR_RANGE_UM];
    cfg->supervisor.capacitance_nf = w[PT_RT_CFG_CAPACITANCE_NF];
    cfg->supervisor.capacitance_rise_per_v = w[PT_RT_CFG_CAPACITANCE_RISE_PER_V];
    cfg->supervisor.bias_v = w[PT_RT_CFG_BIAS_V];
    cfg->supervisor.current_limit_a = w[PT_RT_CFG_CURRENT_LIMIT_A];
    cfg->supervisor.current_trip_ticks = trip;
    cfg->supervisor.link_timeout_ticks = link;
    cfg->supervisor.hold_s = w[PT_RT_CFG_HOLD_S];
    cfg->supervisor.retract_rate_um_per_s = w[PT_RT_CFG_RETRACT_RATE_UM_PER_S];
    cfg->supervisor.standoff_um = w[PT_RT_CFG_STANDOFF_UM];
    return RT_OK;
}

/* The preview ring of length len, every entry the set-point um and the player as it stands. */
static void tick_fill_ring(pt_rt *rt, int len, double um)
{
    const pt_player *p = &rt->player;
    int i;
    for (i = 0; i < RT_MAX_PREVIEW; ++i) {
        rt->ring[i].setpoint_um = um;
        rt->ring[i].op_index = p->op;
        rt->ring[i].op_state = p->state;
        rt->ring[i].done = p->op >= rt->schedule.n_ops
                           || (rt->schedule.ops[p->op].kind == PT_OP_WAIT
                               && p->state == PT_OPST_RUNNING);
    }
    rt->ring_len = len;
    rt->ring_pos = 0;
}

/* The player restarted at the supervisor's set-point (schedule already in rt->schedule). */
static int tick_start_player(pt_rt *rt)
{
    const double r = pt_supervisor_setpoint_um(&rt->supervisor);
    const int st = pt_player_init(&rt->player, &rt->schedule, r);
    tick_fill_ring(rt, rt_ctrl_preview(&rt->ctrl), r);
    rt->out_op_index = rt->player.op;
    rt->out_op_state = rt->player.state;
    return st;
}

/* The player on an empty schedule, holding the supervisor's set-point. */
static void tick_hold(pt_rt *rt)
{
    rt->schedule.n_ops = 0u;
    (void)tick_start_player(rt);
}

rt_status pt_rt_configure(pt_rt *rt, const double *w, size_t n)
{
    return pt_rt_configure_at(rt, w, n, 0.0);
}

rt_status pt_rt_configure_at(pt_rt *rt, const double *w, size_t n, double initial_um)
{
    rt_status s;
    pt_rt_cfg cfg;
    memset(rt, 0, sizeof(*rt));
    s = pt_rt_cfg_from_block(&cfg, w, n);
    if (s == RT_OK && !rt_finite(initial_um)) {
        s = RT_ERR_VALUE;
    }
    if (s != RT_OK) {
        /* Unusable: a supervisor with an invalid configuration latches `config` and stays safe;
         * the amplifier range stays empty (0 V), the tracker faulted. */
        memset(&cfg, 0, sizeof(cfg));
        cfg.open_loop_gain_um_per_v = 1.0;
    }
    rt->cfg = cfg;
    rt_ctrl_init(&rt->ctrl, cfg.u_min_v, cfg.u_max_v);
    if (pt_tracker_init(&rt->tracker, &cfg.tracker) != 0 && s == RT_OK) {
        s = RT_ERR_VALUE;
    }
    if (pt_supervisor_init(&rt->supervisor, &cfg.supervisor, s == RT_OK ? initial_um : 0.0) != 0
        && s == RT_OK) {
        s = RT_ERR_VALUE;
    }
    tick_hold(rt);
    rt->configured = s == RT_OK;
    rt->fault = pt_supervisor_fault(&rt->supervisor);
    rt->last_y_um = pt_supervisor_setpoint_um(&rt->supervisor);
    return s;
}

void pt_rt_set_link_timeout_ticks(pt_rt *rt, uint32_t ticks)
{
    rt->cfg.supervisor.link_timeout_ticks = ticks;
    rt->supervisor.cfg.link_timeout_ticks = ticks;
}

rt_status pt_rt_set_repetitive_mode(pt_rt *rt, int mode)
{
    if (mode != PT_REP_LEARN_ALWAYS && mode != PT_REP_LEARN_IN_PROFILE) {
        return RT_ERR_VALUE;
    }
    rt->rep_mode = mode;
    rt->rep_used = 0;
    return RT_OK;
}

int pt_rt_fault(const pt_rt *rt)
{
    return rt->fault;
}

const char *pt_rt_fault_name(int code)
{
    return code == PT_RT_FAULT_HOST_ABORT ? "host_abort" : pt_fault_name(code);
}

rt_status pt_rt_load_feedback(pt_rt *rt, int kind, const double *w, size_t n)
{
    return rt_ctrl_load_feedback(&rt->ctrl, kind, w, n);
}

rt_status pt_rt_load_zpetc(pt_rt *rt, const double *w, size_t n)
{
    return rt_ctrl_load_zpetc(&rt->ctrl, w, n);
}

rt_status pt_rt_load_repetitive(pt_rt *rt, const double *w, size_t n)
{
    return rt_ctrl_load_repetitive(&rt->ctrl, w, n);
}

int pt_rt_load_schedule(pt_rt *rt, const uint8_t *buf, size_t len)
{
    int st = pt_schedule_unpack(&rt->schedule, buf, len);
    if (st != PT_SCHED_OK) {
        tick_hold(rt);
        return st;
    }
    return tick_start_player(rt);
}

void pt_rt_clear_faults(pt_rt *rt)
{
    const int open_loop = (rt->supervisor.fault_mask & (1u << PT_FAULT_SENSOR_RANGE)) != 0u;
    pt_tracker_clear_fault(&rt->tracker);
    pt_supervisor_clear(&rt->supervisor);
    /* The controller is not reset: it has been tracking the safe set-point, and a reset would
     * restart it from rest (a command step at the stand-off).  After a sensor fault it has not
     * run while the command went on open loop: it restarts at the present command instead. */
    if (open_loop) {
        const double r = pt_supervisor_setpoint_um(&rt->supervisor);
        const double y = rt_finite(rt->last_y_um) ? rt->last_y_um : r;
        rt_ctrl_init_at(&rt->ctrl, rt->last_u_v, y, r);
        rt->ol_u_v = rt->last_u_v;
        rt->ol_r_um = r;
    }
    rt->host_aborted = 0;
    rt->estop_seen = 0;
    rt->abort_mask = 0u;
    rt->fault = pt_supervisor_fault(&rt->supervisor);
    rt->last_fault = rt->fault;
    tick_hold(rt);
}

void pt_rt_tick(pt_rt *rt, const pt_tick_in *in, pt_tick_out *out)
{
    const double dt = rt->cfg.dt_s;
    pt_player_in pin;
    pt_player_out pout;
    pt_supervisor_in sin;
    pt_supervisor_out sout;
    rt_ctrl_out cout;
    double r_ahead, r_request, u;
    uint32_t fault_mask;
    int running, fault;
    pt_rt_ring_entry now;
    const int preview = rt_ctrl_preview(&rt->ctrl);

    /* 1. phase and speed */
    pt_tracker_update(&rt->tracker, in->encoder_count, in->index_latch, in->index_serial);

    /* 2. the set-point at the phase the actuator will have reached when it responds, P ticks
     * ahead of the request for the ZPETC */
    pin.phase_rev = pt_tracker_predict_rev(&rt->tracker, rt->cfg.latency_lead_s + (double)preview * dt);
    pin.speed_rps = pt_tracker_speed_rps(&rt->tracker);
    pin.t_s = (double)(rt->tick + (uint64_t)preview) * dt;
    pin.cnc_sync_index = in->cnc_sync_index;
    pin.phase_valid = pt_tracker_homed(&rt->tracker);
    pin.z_mm = in->cnc_z_mm;
    pt_player_eval(&rt->player, &rt->schedule, &pin, &pout);
    r_ahead = pout.setpoint_um;
    now.setpoint_um = r_ahead;
    now.op_index = pout.op_index;
    now.op_state = pout.op_state;
    now.done = pout.done;
    if (preview > 0) {
        if (rt->ring_len != preview) {
            /* a ZPETC loaded after the schedule: the ring starts from the last set-point */
            tick_fill_ring(rt, preview, pt_supervisor_setpoint_um(&rt->supervisor));
        }
        {
            pt_rt_ring_entry *slot = &rt->ring[rt->ring_pos];
            const pt_rt_ring_entry due = *slot;
            *slot = now;
            now = due;
        }
        rt->ring_pos = rt->ring_pos + 1 == preview ? 0 : rt->ring_pos + 1;
    }
    r_request = now.setpoint_um;

    /* 3. faults and the safe set-point */
    sin.setpoint_um = r_request;
    sin.sensor_um = in->sensor_um;
    sin.sensor_in_range = in->sensor_in_range;
    sin.amp_cmd_v = rt->last_u_v;
    sin.tracker_fault = pt_tracker_fault(&rt->tracker);
    sin.deadline_overrun = in->deadline_overrun;
    sin.ticks_since_host_msg = in->ticks_since_host_msg;
    sin.estop = in->estop || in->host_abort;
    pt_supervisor_step(&rt->supervisor, &sin, &sout);
    running = sout.state == PT_SAFE_RUN;
    if (in->estop) {
        rt->estop_seen = 1;
    }
    if (in->host_abort) {
        rt->abort_mask = 1u << PT_RT_FAULT_HOST_ABORT;
        if (rt->last_fault == PT_FAULT_NONE && sout.fault == PT_FAULT_ESTOP && !in->estop) {
            rt->host_aborted = 1;
        }
    }
    fault = sout.fault;
    fault_mask = sout.fault_mask | rt->abort_mask;
    if (!rt->estop_seen) {
        fault_mask &= ~(1u << PT_FAULT_ESTOP);
    }
    if (rt->host_aborted && fault == PT_FAULT_ESTOP) {
        fault = PT_RT_FAULT_HOST_ABORT;
    }

    /* 4. the controller on the supervisor's set-point (no preview of a schedule that no longer
     * plays once faulted) */
    if (!running) {
        r_ahead = sout.setpoint_um;
    }
    /* Once faulted the feedback law tracks the safe set-point itself (no preview to invert); the
     * ZPETC keeps stepping on it, so that it is warm when the fault is cleared. */
    rt->ctrl.zpetc_direct = !running;
    if (rt->rep_mode == PT_REP_LEARN_IN_PROFILE && rt->ctrl.rep_on) {
        const int in_profile = rt->player.gain > 0.0;
        if (!in_profile && rt->rep_used) {
            rt_rep_reset(&rt->ctrl.rep);   /* the profile is over: forget what it learnt */
            rt->rep_used = 0;
        }
        if (in_profile) {
            rt->rep_used = 1;
        }
        rt->ctrl.rep_learning = in_profile;
    }
    if (sout.use_feedback) {
        rt_ctrl_step(&rt->ctrl, sout.setpoint_um, r_ahead, in->sensor_um,
                     pt_tracker_phase_rev(&rt->tracker), pin.speed_rps * dt,
                     running && pin.phase_valid, &cout);
        u = cout.u;
        rt->ol_u_v = u;
        rt->ol_r_um = sout.setpoint_um;
    } else {
        /* No trustworthy measurement: continue the last closed-loop command through the
         * plant's static gain, so the safe retract still retracts and nothing steps. */
        u = rt->ol_u_v + (sout.setpoint_um - rt->ol_r_um) / rt->cfg.open_loop_gain_um_per_v;
        cout.correction = 0.0;
        cout.error = sout.setpoint_um - in->sensor_um;
    }

    /* 5. the last word on the amplifier command */
    u = pt_supervisor_clamp_voltage(u, rt->cfg.u_min_v, rt->cfg.u_max_v);
    rt->last_u_v = u;

    if (in->deadline_overrun) {
        rt->overruns += 1u;
    }
    if (fault != PT_FAULT_NONE) {
        rt->faulted_ticks += 1u;
        if (rt->last_fault == PT_FAULT_NONE) {
            rt->fault_trips += 1u;
        }
    }
    rt->last_fault = fault;
    rt->fault = fault;
    rt->last_y_um = in->sensor_um;

    out->amp_cmd_v = u;
    out->setpoint_um = sout.setpoint_um;
    out->request_um = r_request;
    out->phase_rev = pt_tracker_phase_rev(&rt->tracker);
    out->speed_rps = pin.speed_rps;
    out->current_a = sout.current_a;
    out->correction = cout.correction;
    out->error_um = cout.error;
    out->tick = rt->tick;
    out->op_index = now.op_index;
    rt->out_op_index = now.op_index;
    rt->out_op_state = now.op_state;
    out->fault_mask = fault_mask;
    out->op_state = now.op_state;
    out->done = now.done && fault == PT_FAULT_NONE;
    out->fault = fault;
    out->safe_state = sout.state;
    out->homed = pin.phase_valid;
    out->use_feedback = sout.use_feedback;
    out->schedule_error = pout.error;
    rt->tick += 1u;
}
