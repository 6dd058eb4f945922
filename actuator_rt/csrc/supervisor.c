/* Supervisor: latched named faults and the safe state (see supervisor.h). */
#include "supervisor.h"
#include "rt_types.h"

#include <math.h>

#define SUP_BIT(code) (1u << (unsigned)(code))
#define SUP_SLEW_TOL 1e-9
#define SUP_MAX_HOLD_S 60.0

const char *pt_fault_name(int code)
{
    static const char *const names[PT_FAULT_COUNT] = {
        "none", "estop", "deadline_overrun", "link_silence", "sensor_range", "missing_index",
        "misplaced_index", "amplifier_current", "stroke_limit", "slew_limit", "config"};
    if (code < 0 || code >= PT_FAULT_COUNT) {
        return "unknown";
    }
    return names[code];
}

static int sup_cfg_ok(const pt_supervisor_cfg *c)
{
    const double v[] = {c->dt_s, c->stroke_min_um, c->stroke_max_um, c->slew_limit_um_per_s,
                        c->sensor_range_um, c->capacitance_nf, c->capacitance_rise_per_v, c->bias_v,
                        c->current_limit_a, c->hold_s, c->retract_rate_um_per_s, c->standoff_um};
    unsigned k;
    for (k = 0; k < sizeof v / sizeof v[0]; ++k) {
        if (!rt_finite(v[k])) {
            return 0;
        }
    }
    return c->dt_s > 0.0 && c->stroke_min_um <= 0.0 && c->stroke_max_um >= 0.0
           && c->stroke_min_um < c->stroke_max_um && c->slew_limit_um_per_s > 0.0
           && c->sensor_range_um > 0.0 && c->capacitance_nf > 0.0 && c->capacitance_rise_per_v >= 0.0
           && c->current_limit_a > 0.0 && c->current_trip_ticks >= 1u && c->hold_s >= 0.0
           && c->hold_s <= SUP_MAX_HOLD_S && c->hold_s / c->dt_s < 4.0e9
           && c->retract_rate_um_per_s > 0.0 && c->standoff_um <= 0.0
           && c->standoff_um >= c->stroke_min_um;
}

int pt_supervisor_init(pt_supervisor *s, const pt_supervisor_cfg *cfg, double initial_um)
{
    int ok = sup_cfg_ok(cfg);
    s->cfg = *cfg;
    s->state = PT_SAFE_RUN;
    s->fault = PT_FAULT_NONE;
    s->fault_mask = 0u;
    s->setpoint_um = rt_finite(initial_um) ? initial_um : 0.0;
    s->hold_um = s->setpoint_um;
    s->hold_ticks = 0u;
    s->hold_elapsed = 0u;
    s->have_u = 0;
    s->u_prev_v = 0.0;
    s->current_a = 0.0;
    s->over_ticks = 0u;
    s->sensor_good = 0;
    s->sensor_last_um = 0.0;
    s->c0_f = cfg->capacitance_nf * 1e-9;
    s->slew_step_um = cfg->slew_limit_um_per_s * cfg->dt_s * (1.0 + SUP_SLEW_TOL);
    if (!ok || !rt_finite(initial_um)) {
        s->fault = PT_FAULT_CONFIG;
        s->fault_mask = SUP_BIT(PT_FAULT_CONFIG);
        s->state = PT_SAFE_SAFE;
        s->setpoint_um = s->setpoint_um < 0.0 ? s->setpoint_um : 0.0;
        s->hold_um = s->setpoint_um;
        return -1;
    }
    s->hold_ticks = (uint32_t)ceil(cfg->hold_s / cfg->dt_s - 1e-9);
    return 0;
}

/* Faults present in this tick's inputs, as a mask. */
static uint32_t sup_detect(pt_supervisor *s, const pt_supervisor_in *in)
{
    const pt_supervisor_cfg *c = &s->cfg;
    uint32_t mask = 0u;
    double u = in->amp_cmd_v;
    double cap_f;
    int over;

    /* i = C(U) dU/dt with the stack capacitance rising with the absolute voltage (Eq 3.24). */
    if (!rt_finite(u)) {
        over = 1;
    } else if (!s->have_u) {
        s->have_u = 1;
        s->u_prev_v = u;
        s->current_a = 0.0;
        over = 0;
    } else {
        cap_f = s->c0_f * (1.0 + c->capacitance_rise_per_v * (c->bias_v + u));
        s->current_a = cap_f * (u - s->u_prev_v) / c->dt_s;
        s->u_prev_v = u;
        over = fabs(s->current_a) > c->current_limit_a;
    }
    s->over_ticks = over ? s->over_ticks + 1u : 0u;

    if (in->estop) {
        mask |= SUP_BIT(PT_FAULT_ESTOP);
    }
    if (in->deadline_overrun) {
        mask |= SUP_BIT(PT_FAULT_DEADLINE_OVERRUN);
    }
    if (c->link_timeout_ticks > 0u && in->ticks_since_host_msg > c->link_timeout_ticks) {
        mask |= SUP_BIT(PT_FAULT_LINK_SILENCE);
    }
    if (!in->sensor_in_range || !rt_finite(in->sensor_um) || fabs(in->sensor_um) > c->sensor_range_um) {
        mask |= SUP_BIT(PT_FAULT_SENSOR_RANGE);
    }
    if (in->tracker_fault == 1) {
        mask |= SUP_BIT(PT_FAULT_MISSING_INDEX);
    } else if (in->tracker_fault != 0) {
        mask |= SUP_BIT(PT_FAULT_MISPLACED_INDEX);
    }
    if (s->over_ticks >= c->current_trip_ticks) {
        mask |= SUP_BIT(PT_FAULT_AMPLIFIER_CURRENT);
    }
    if (s->state == PT_SAFE_RUN) {
        double req = in->setpoint_um;
        if (!rt_finite(req) || req < c->stroke_min_um || req > c->stroke_max_um) {
            mask |= SUP_BIT(PT_FAULT_STROKE_LIMIT);
        } else if (fabs(req - s->setpoint_um) > s->slew_step_um) {
            mask |= SUP_BIT(PT_FAULT_SLEW_LIMIT);
        }
    }
    return mask;
}

static int sup_first(uint32_t mask)
{
    int code;
    for (code = 1; code < PT_FAULT_COUNT; ++code) {
        if (mask & SUP_BIT(code)) {
            return code;
        }
    }
    return PT_FAULT_NONE;
}

/* One tick toward the stand-off; a set-point already beyond it stays (never move in). */
static void sup_retract(pt_supervisor *s)
{
    double next;
    if (s->setpoint_um <= s->cfg.standoff_um) {
        s->state = PT_SAFE_SAFE;
        return;
    }
    next = s->setpoint_um - s->cfg.retract_rate_um_per_s * s->cfg.dt_s;
    if (next <= s->cfg.standoff_um) {
        s->setpoint_um = s->cfg.standoff_um;
        s->state = PT_SAFE_SAFE;
    } else {
        s->setpoint_um = next;
    }
}

/* The hold goes down to the measured position, but never beyond the stroke's end: a tool that
 * crept past it (an amplifier at its limit holding the stand-off) would otherwise leave a hold
 * set-point outside the stroke, which the first tick after a clear refuses as stroke_limit,
 * for ever.  Never above the present set-point either (never toward the work). */
static void sup_hold_at_reading(pt_supervisor *s, double reading_um)
{
    double r = reading_um < s->cfg.stroke_min_um ? s->cfg.stroke_min_um : reading_um;
    if (r < s->hold_um) {
        s->hold_um = r;
    }
}

void pt_supervisor_step(pt_supervisor *s, const pt_supervisor_in *in, pt_supervisor_out *out)
{
    uint32_t mask = sup_detect(s, in);

    s->fault_mask |= mask;
    switch (s->state) {
    case PT_SAFE_RUN:
        if (mask == 0u) {
            s->setpoint_um = in->setpoint_um;
            break;
        }
        s->fault = sup_first(mask);
        /* Stop where the tool is: a tool still travelling into the work is not sent on to the
         * old set-point. */
        s->hold_um = s->setpoint_um;
        if (!(mask & SUP_BIT(PT_FAULT_SENSOR_RANGE))) {
            sup_hold_at_reading(s, in->sensor_um);
        } else if (s->sensor_good) {
            sup_hold_at_reading(s, s->sensor_last_um);
        }
        s->setpoint_um = s->hold_um;
        s->hold_elapsed = 0u;
        s->state = PT_SAFE_HOLD;
        break;
    case PT_SAFE_HOLD:
        if (s->hold_elapsed < s->hold_ticks) {
            s->hold_elapsed += 1u;
            break;
        }
        s->state = PT_SAFE_RETRACT;
        sup_retract(s);   /* the retract starts on this tick */
        break;
    case PT_SAFE_RETRACT:
        sup_retract(s);
        break;
    default: /* PT_SAFE_SAFE */
        break;
    }
    if (!(mask & SUP_BIT(PT_FAULT_SENSOR_RANGE))) {
        s->sensor_good = 1;
        s->sensor_last_um = in->sensor_um;
    }
    out->setpoint_um = s->setpoint_um;
    out->current_a = s->current_a;
    out->fault = s->fault;
    out->fault_mask = s->fault_mask;
    out->state = s->state;
    out->use_feedback = (s->fault_mask & SUP_BIT(PT_FAULT_SENSOR_RANGE)) == 0u;
}

void pt_supervisor_clear(pt_supervisor *s)
{
    if (s->fault == PT_FAULT_CONFIG) {
        return;
    }
    s->state = PT_SAFE_RUN;
    s->fault = PT_FAULT_NONE;
    s->fault_mask = 0u;
    s->over_ticks = 0u;
    s->hold_elapsed = 0u;
}

double pt_supervisor_setpoint_um(const pt_supervisor *s)
{
    return s->setpoint_um;
}

int pt_supervisor_fault(const pt_supervisor *s)
{
    return s->fault;
}

double pt_supervisor_clamp_voltage(double u_v, double vmin_v, double vmax_v)
{
    if (!(u_v == u_v)) {
        u_v = 0.0;
    }
    if (u_v > vmax_v) {
        return vmax_v;
    }
    if (u_v < vmin_v) {
        return vmin_v;
    }
    return u_v;
}
