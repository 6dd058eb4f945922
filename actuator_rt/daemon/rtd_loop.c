/* The real-time thread's tick: mailbox exchange, backend inputs, pt_rt_tick, backend outputs,
 * telemetry (see rtd_session.h).  Nothing here blocks: the mailbox is only try-locked. */
#define _POSIX_C_SOURCE 200809L

#include <string.h>

#include "rtd_session.h"

void rtd_shared_init(rtd_shared *sh)
{
    memset(sh, 0, sizeof(*sh));
    pthread_mutex_init(&sh->lock, NULL);
    sh->last_rx_ns = rtd_now_ns();
}

void rtd_loop_init(rtd_loop *l, rtd_shared *sh, rtd_backend *b, int64_t period_ns,
                   int64_t stall_fault_ns)
{
    memset(l, 0, sizeof(*l));
    l->sh = sh;
    l->backend = b;
    l->period_ns = period_ns;
    l->stall_fault_ns = stall_fault_ns;
    /* Unconfigured: the supervisor holds `config` latched, the command stays 0 V. */
    (void)pt_rt_configure(&l->rt, NULL, 0u);
    rtd_hist_init(&l->hist);
}

static void set_link_timeout(rtd_loop *l)
{
    if (l->configured) {
        pt_rt_set_link_timeout_ticks(&l->rt, l->link_timeout_ticks);
    }
}

/* Installs the staged configuration (checked by the session) at a tick boundary: a new loop
 * that continues at the present set-point (never a step); bounded work, no allocation. */
static int install(rtd_loop *l, const rtd_cfg_blob *c, double initial_um)
{
    if (pt_rt_configure_at(&l->rt, c->loop, PT_RT_CFG_BLOCK_LEN, initial_um) != RT_OK
        || pt_rt_load_feedback(&l->rt, c->fb_kind, c->fb, c->fb_n) != RT_OK
        || (c->have_z && pt_rt_load_zpetc(&l->rt, c->z, c->z_n) != RT_OK)
        || (c->have_rep && pt_rt_load_repetitive(&l->rt, c->rep, c->rep_n) != RT_OK)
        || pt_rt_set_repetitive_mode(&l->rt, c->rep_mode) != RT_OK) {
        (void)pt_rt_configure(&l->rt, NULL, 0u);
        return -1;
    }
    return 0;
}

static void exchange(rtd_loop *l)
{
    rtd_shared *sh = l->sh;
    l->decimation = sh->decimation;
    l->abort_latched = sh->abort_latched;
    if (sh->req != RTD_REQ_NONE && sh->req_seq != sh->ack_seq && !l->pending) {
        int status = 0;
        if (sh->req == RTD_REQ_CONFIGURE) {
            double prev_um = pt_supervisor_setpoint_um(&l->rt.supervisor);
            if (!l->configured || !(prev_um == prev_um)) {
                prev_um = 0.0;
            }
            if (l->backend->configure(l->backend, &sh->staged_bcfg) != 0
                || install(l, sh->staged, prev_um) != 0) {
                status = -1;
                l->configured = 0;
            } else {
                l->configured = 1;
                l->n_ops = 0u;
                l->last_fault = PT_FAULT_NONE;
            }
        } else if (sh->req == RTD_REQ_CLEAR) {
            pt_rt_clear_faults(&l->rt);
            l->n_ops = 0u;
            l->last_fault = pt_rt_fault(&l->rt);
        } else if (sh->req == RTD_REQ_START) {
            status = pt_rt_load_schedule(&l->rt, sh->sched, sh->sched_len);
            l->n_ops = status == 0 ? l->rt.schedule.n_ops : 0u;
        }
        l->pending = 1;
        l->pending_seq = sh->req_seq;
        l->pending_status = status;
    }
    l->link_timeout_ticks = sh->link_timeout_ticks;
    set_link_timeout(l);
    if (sh->hist_request) {
        memcpy(&sh->hist_copy, &l->hist, sizeof(l->hist));
        sh->hist_seq++;
        sh->hist_request = 0;
    }
}

static void publish(rtd_loop *l, const pt_tick_in *in, const pt_tick_out *out)
{
    rtd_shared *sh = l->sh;
    rtd_snapshot *s = &sh->snap;
    s->tick = out->tick;
    s->configured = l->configured;
    s->fault = out->fault;
    s->fault_mask = out->fault_mask;
    s->safe_state = out->safe_state;
    s->done = out->done;
    s->op_index = out->op_index;
    s->n_ops = l->n_ops;
    s->homed = out->homed;
    s->setpoint_um = out->setpoint_um;
    s->sensor_um = in->sensor_um;
    s->amp_cmd_v = out->amp_cmd_v;
    s->speed_rps = out->speed_rps;
    s->silence_ticks_at_fault = l->silence_at_fault;
    s->fault_tick = l->fault_tick;
    s->overruns = l->hist.overruns;
    s->missed_ticks = l->hist.missed_ticks;
    s->stalls = l->hist.stalls;
    s->caught_up_ticks = l->hist.caught_up_ticks;
    s->max_latency_ns = l->hist.max_ns;
    if (l->pending) {
        sh->req_status = l->pending_status;
        sh->ack_seq = l->pending_seq;
        sh->req = RTD_REQ_NONE;
        l->pending = 0;
    }
}

static uint8_t record_flags(const pt_tick_in *in, const pt_tick_out *out)
{
    return (uint8_t)((out->homed ? PT_TLM_FLAG_HOMED : 0u)
                     | (in->sensor_in_range ? PT_TLM_FLAG_SENSOR_IN_RANGE : 0u)
                     | (out->done ? PT_TLM_FLAG_DONE : 0u));
}

void rtd_loop_tick(rtd_loop *l, int64_t now_ns, int64_t late_ns)
{
    rtd_shared *sh = l->sh;
    pt_tick_in in;
    pt_tick_out out;
    int64_t silent_ns;

    if (pthread_mutex_trylock(&sh->lock) == 0) {
        exchange(l);
        pthread_mutex_unlock(&sh->lock);
    }
    memset(&in, 0, sizeof(in));
    l->backend->read_inputs(l->backend, &in);
    in.host_abort = l->abort_latched;
    silent_ns = now_ns - __atomic_load_n(&sh->last_rx_ns, __ATOMIC_RELAXED);
    if (l->configured && silent_ns > 0) {
        int64_t t = silent_ns / l->period_ns;
        in.ticks_since_host_msg = t > (int64_t)UINT32_MAX ? UINT32_MAX : (uint32_t)t;
    }
    in.deadline_overrun = l->stall_fault_ns > 0 && late_ns > l->stall_fault_ns;

    pt_rt_tick(&l->rt, &in, &out);
    l->backend->write_outputs(l->backend, &out);

    if (out.fault != PT_FAULT_NONE && l->last_fault == PT_FAULT_NONE) {
        l->fault_tick = out.tick;
        l->silence_at_fault = in.ticks_since_host_msg;
    }
    l->last_fault = out.fault;

    if (l->decimation > 0u && out.tick % l->decimation == 0u) {
        rtd_record *r = &sh->ring[l->seq & (RTD_TELEMETRY_RING - 1u)];
        double ph = out.phase_rev - (double)(int64_t)out.phase_rev;
        if (ph < 0.0) {
            ph += 1.0;
        }
        r->tick = (uint32_t)out.tick;
        r->phase_rev = (float)ph;
        r->setpoint_um = (float)out.setpoint_um;
        r->position_um = (float)(l->backend->tool_position_um != NULL
                                     ? l->backend->tool_position_um(l->backend) : in.sensor_um);
        r->command_v = (float)out.amp_cmd_v;
        r->fault = rtd_fault_to_link(l->configured ? out.fault : PT_FAULT_NONE, l->abort_latched);
        r->flags = record_flags(&in, &out);
        r->op_index = (uint16_t)(out.op_index > 0xFFFFu ? 0xFFFFu : out.op_index);
        l->seq++;
        __atomic_store_n(&sh->ring_head, l->seq, __ATOMIC_RELEASE);
    }

    if (pthread_mutex_trylock(&sh->lock) == 0) {
        publish(l, &in, &out);
        pthread_mutex_unlock(&sh->lock);
    }
}
