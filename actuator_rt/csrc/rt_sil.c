#include "rt_sil.h"

RT_FLATTEN void rt_sil_run(rt_ctrl *c, rt_plant *p, size_t n, const rt_sil_io *io)
{
    size_t k;
    for (k = 0; k < n; ++k) {
        rt_ctrl_out out;
        const double y = p->out.sensor_um;
        io->sensor_um[k] = y;
        io->position_um[k] = p->out.position_um;
        rt_ctrl_step(c, io->r_now[k], io->r_ahead[k], y, io->phase_rev[k], io->rev_per_tick[k],
                     io->phase_valid[k] != 0, &out);
        rt_plant_step(p, out.u, io->force_n[k]);
        io->u[k] = out.u;
        io->correction[k] = out.correction;
        io->error[k] = out.error;
    }
}

#ifdef RT_HAVE_TICK
/* The outputs of tick k; all: every output pointer is set (the caller checked), so that the
 * loop compiled for that case - the one the extension's run_sil and run_tick always ask for -
 * stores without testing sixteen pointers a tick. */
static inline void record(const pt_rt_io *io, size_t k, const pt_tick_out *o, int all)
{
    if (all || io->u_v) io->u_v[k] = o->amp_cmd_v;
    if (all || io->setpoint_um) io->setpoint_um[k] = o->setpoint_um;
    if (all || io->request_um) io->request_um[k] = o->request_um;
    if (all || io->phase_rev) io->phase_rev[k] = o->phase_rev;
    if (all || io->speed_rps) io->speed_rps[k] = o->speed_rps;
    if (all || io->correction) io->correction[k] = o->correction;
    if (all || io->error_um) io->error_um[k] = o->error_um;
    if (all || io->fault) io->fault[k] = (uint32_t)o->fault;
    if (all || io->fault_mask) io->fault_mask[k] = o->fault_mask;
    if (all || io->done) io->done[k] = (uint32_t)o->done;
    if (all || io->op_index) io->op_index[k] = o->op_index;
    if (all || io->op_state) io->op_state[k] = (uint32_t)o->op_state;
    if (all || io->safe_state) io->safe_state[k] = (uint32_t)o->safe_state;
}

/* Every output of record() and sensor_out_um, current_a and the host abort input present. */
static int all_set(const pt_rt_io *io)
{
    return io->u_v && io->setpoint_um && io->request_um && io->phase_rev && io->speed_rps
           && io->correction && io->error_um && io->fault && io->fault_mask && io->done
           && io->op_index && io->op_state && io->safe_state && io->sensor_out_um
           && io->current_a && io->host_abort;
}

static void tick_inputs(const pt_rt_io *io, size_t k, pt_tick_in *in, int all)
{
    in->encoder_count = io->encoder_count[k];
    in->index_latch = io->index_latch[k];
    in->index_serial = io->index_serial[k];
    in->cnc_sync_index = io->cnc_sync_index[k];
    in->estop = io->estop[k] != 0u;
    in->ticks_since_host_msg = io->ticks_since_host_msg[k];
    in->deadline_overrun = io->deadline_overrun[k] != 0u;
    in->host_abort = (all || io->host_abort != NULL) && io->host_abort[k] != 0u;
    in->cnc_z_mm = 0.0;   /* Loop.run_tick / run_sil: no Z input yet (issue 15) */
}

static inline void sil_ticks(pt_rt *rt, rt_plant *p, size_t n, const pt_rt_io *io, int all)
{
    size_t k;
    for (k = 0; k < n; ++k) {
        pt_tick_in in;
        pt_tick_out o;
        tick_inputs(io, k, &in, all);
        in.sensor_um = p->out.sensor_um;
        in.sensor_in_range = p->out.in_range && io->sensor_fault[k] == 0u;
        if (all || io->sensor_out_um) io->sensor_out_um[k] = in.sensor_um;
        if (io->position_um) io->position_um[k] = p->out.position_um;
        pt_rt_tick(rt, &in, &o);
        rt_plant_step(p, o.amp_cmd_v, io->force_n[k]);
        if (all || io->current_a) io->current_a[k] = p->out.current_a;
        record(io, k, &o, all);
    }
}

RT_FLATTEN void pt_rt_sil_run(pt_rt *rt, rt_plant *p, size_t n, const pt_rt_io *io)
{
    if (all_set(io)) {
        sil_ticks(rt, p, n, io, 1);
    } else {
        sil_ticks(rt, p, n, io, 0);
    }
}

static inline void sensor_ticks(pt_rt *rt, size_t n, const pt_rt_io *io, int all)
{
    size_t k;
    for (k = 0; k < n; ++k) {
        pt_tick_in in;
        pt_tick_out o;
        tick_inputs(io, k, &in, all);
        in.sensor_um = io->sensor_um[k];
        in.sensor_in_range = io->sensor_in_range[k] != 0u;
        if (all || io->sensor_out_um) io->sensor_out_um[k] = in.sensor_um;
        pt_rt_tick(rt, &in, &o);
        if (all || io->current_a) io->current_a[k] = o.current_a;
        record(io, k, &o, all);
    }
}

RT_FLATTEN void pt_rt_run(pt_rt *rt, size_t n, const pt_rt_io *io)
{
    if (all_set(io)) {
        sensor_ticks(rt, n, io, 1);
    } else {
        sensor_ticks(rt, n, io, 0);
    }
}
#endif
