/* Tests of the supervisor (acceptance 4 of issue 4): one test per named fault, each showing that
 * the safe state is reached, that neither the set-point nor a tool following it moves toward the
 * work after the fault, and that the fault stays latched until cleared.
 *
 * Without arguments: self-tests, exit 0 when all pass.
 * With --dump: reads the 14 cfg numbers (supervisor.h order) and initial_um, then per tick
 * "setpoint sensor in_range amp_v tracker_fault deadline ticks_since_msg estop" (or "C" to clear)
 * and prints "setpoint current fault mask state use_feedback" with 17 digits, for the comparison
 * with actuator_rt/reference_supervisor.py (tests/actuator_rt/test_supervisor.py).
 */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "supervisor.h"
#include "rt_check.h"


#define DT 0.0002
#define DC_UM_PER_V 0.0339   /* lathe actuator, Eq 4.43 */

/* The lathe actuator (configs/actuators/lathe.toml). */
static pt_supervisor_cfg lathe_cfg(void)
{
    pt_supervisor_cfg c;
    c.dt_s = DT;
    c.stroke_min_um = -16.9;
    c.stroke_max_um = 16.9;
    c.slew_limit_um_per_s = 40000.0;
    c.sensor_range_um = 60.0;
    c.capacitance_nf = 650.0;
    c.capacitance_rise_per_v = 0.0003;
    c.bias_v = 500.0;
    c.current_limit_a = 0.15;
    c.current_trip_ticks = 3u;
    c.link_timeout_ticks = 50u;
    c.hold_s = 0.002;
    c.retract_rate_um_per_s = 4000.0;
    c.standoff_um = -15.0;
    return c;
}

/* How a test injects its fault at tick k >= k0 (and removes the cause at k >= k1). */
typedef void (*inject_fn)(pt_supervisor_in *in, long k, long k0, long k1);

static void inj_estop(pt_supervisor_in *in, long k, long k0, long k1)
{
    in->estop = k >= k0 && k < k1;
}
static void inj_deadline(pt_supervisor_in *in, long k, long k0, long k1)
{
    (void)k1;
    in->deadline_overrun = k == k0;
}
static void inj_link(pt_supervisor_in *in, long k, long k0, long k1)
{
    /* the host falls silent at k0 - 51: 51 > link_timeout_ticks (50) at k0 */
    in->ticks_since_host_msg = (k >= k0 - 51 && k < k1) ? (uint32_t)(k - (k0 - 51)) : 0u;
}
static void inj_sensor(pt_supervisor_in *in, long k, long k0, long k1)
{
    if (k >= k0 && k < k1) {
        in->sensor_in_range = 0;
        in->sensor_um = 123.0;   /* garbage while out of range */
    }
}
static void inj_missing(pt_supervisor_in *in, long k, long k0, long k1)
{
    in->tracker_fault = (k >= k0 && k < k1) ? 1 : 0;
}
static void inj_misplaced(pt_supervisor_in *in, long k, long k0, long k1)
{
    in->tracker_fault = (k >= k0 && k < k1) ? 2 : 0;
}
static void inj_current(pt_supervisor_in *in, long k, long k0, long k1)
{
    (void)k1;
    if (k >= k0 && k < k0 + 5) {
        in->amp_cmd_v += 60.0 * (double)(k - k0 + 1);   /* 60 V per tick: ~0.2 A */
    }
}
static void inj_stroke(pt_supervisor_in *in, long k, long k0, long k1)
{
    (void)k1;
    if (k == k0) {
        in->setpoint_um = 17.5;
    }
}
static void inj_slew(pt_supervisor_in *in, long k, long k0, long k1)
{
    (void)k1;
    if (k == k0) {
        in->setpoint_um -= 10.0;   /* 10 um in one tick: 50,000 um/s (within the stroke) */
    }
}

/* The requested set-point: an ellipse at 1280 rpm (42.7 Hz, 10 um amplitude) about +3 um. */
static double request(long k)
{
    return 3.0 + 10.0 * sin(6.28318530717958647692 * 42.6667 * k * DT);
}

static void run_fault(const char *name, int code, inject_fn inject)
{
    pt_supervisor s;
    pt_supervisor_cfg cfg = lathe_cfg();
    pt_supervisor_out o;
    /* at k0 the request is rising: the tool is on its way into the work when the fault comes */
    const long k0 = 949, k1 = 1500, k_clear = 4000, n = 5000;
    double tool = 0.0, sp_prev = 0.0, tool_prev = 0.0, u_prev = 0.0;
    long k, k_fault = -1;
    int safe_reached = 0;
    CHECK_MSG(strcmp(pt_fault_name(code), name) == 0, "name %s vs %s", pt_fault_name(code), name);
    pt_supervisor_init(&s, &cfg, request(0));
    for (k = 0; k < n; ++k) {
        pt_supervisor_in in;
        in.setpoint_um = request(k);
        in.sensor_um = tool;
        in.sensor_in_range = 1;
        in.amp_cmd_v = u_prev;
        in.tracker_fault = 0;
        in.deadline_overrun = 0;
        in.ticks_since_host_msg = 0u;
        in.estop = 0;
        inject(&in, k, k0, k1);
        if (k == k_clear) {
            pt_supervisor_clear(&s);
            CHECK_MSG(pt_supervisor_fault(&s) == PT_FAULT_NONE, "%s: not cleared", name);
            /* the host restarts from where the supervisor left the tool */
        }
        if (k >= k_clear) {
            in.setpoint_um = pt_supervisor_setpoint_um(&s);
        }
        pt_supervisor_step(&s, &in, &o);
        /* a tool following its set-point with a lag (the closed loop, roughly) */
        tool += 0.2 * (o.setpoint_um - tool);
        u_prev = o.setpoint_um / DC_UM_PER_V;
        if (k < k0) {
            CHECK_MSG(o.fault == PT_FAULT_NONE && o.setpoint_um == in.setpoint_um, "%s: early fault %d at %ld",
                  name, o.fault, k);
        } else if (k < k_clear && o.fault == PT_FAULT_NONE) {
            CHECK_MSG(k < k0 + 3, "%s: not detected by tick %ld", name, k);
        } else if (k < k_clear) {
            if (k_fault < 0) {
                k_fault = k;
                printf("%-18s tripped %ld tick(s) after the cause\n", name, k - k0);
            }
            CHECK_MSG(o.fault == code, "%s: latched %s", name, pt_fault_name(o.fault));
            CHECK_MSG(o.fault_mask & (1u << code), "%s: mask", name);
            CHECK_MSG(o.setpoint_um <= sp_prev, "%s: set-point moved in at %ld: %g -> %g", name, k, sp_prev,
                  o.setpoint_um);
            CHECK_MSG(tool <= tool_prev + 1e-12, "%s: tool moved in at %ld: %g -> %g", name, k, tool_prev, tool);
            if (k > k_fault) {
                CHECK_MSG(sp_prev - o.setpoint_um <= cfg.retract_rate_um_per_s * DT * (1 + 1e-9),
                      "%s: retract too fast", name);
            }
            if (o.state == PT_SAFE_SAFE) {
                safe_reached = 1;
                CHECK_MSG(o.setpoint_um <= cfg.standoff_um + 1e-12, "%s: safe at %g", name, o.setpoint_um);
            }
            CHECK_MSG(o.use_feedback == (code != PT_FAULT_SENSOR_RANGE), "%s: use_feedback", name);
        } else {
            CHECK_MSG(o.fault == PT_FAULT_NONE && o.state == PT_SAFE_RUN, "%s: after clear fault %d", name, o.fault);
        }
        sp_prev = o.setpoint_um;
        tool_prev = tool;
    }
    CHECK_MSG(safe_reached, "%s: safe state not reached", name);
}

/* Hold first, at the tool's position if it lags below its set-point; then the limited retract. */
static void test_hold_then_retract_profile(void)
{
    pt_supervisor s;
    pt_supervisor_cfg cfg = lathe_cfg();
    pt_supervisor_in in;
    pt_supervisor_out o;
    int k;
    memset(&in, 0, sizeof in);
    in.sensor_in_range = 1;
    pt_supervisor_init(&s, &cfg, 5.0);
    in.setpoint_um = 5.0;
    in.sensor_um = 4.0;   /* still on its way in */
    pt_supervisor_step(&s, &in, &o);
    in.estop = 1;
    pt_supervisor_step(&s, &in, &o);
    CHECK_MSG(o.state == PT_SAFE_HOLD && o.setpoint_um == 4.0, "hold at the tool: %g", o.setpoint_um);
    for (k = 0; k < 10; ++k) {   /* hold_s = 2 ms = 10 ticks */
        pt_supervisor_step(&s, &in, &o);
        CHECK_MSG(o.state == PT_SAFE_HOLD && o.setpoint_um == 4.0, "held %d", k);
    }
    pt_supervisor_step(&s, &in, &o);
    CHECK_MSG(o.state == PT_SAFE_RETRACT && fabs(o.setpoint_um - 3.2) < 1e-12, "retract step %g", o.setpoint_um);
    for (k = 0; k < 30; ++k) {
        pt_supervisor_step(&s, &in, &o);
    }
    CHECK_MSG(o.state == PT_SAFE_SAFE && o.setpoint_um == -15.0, "safe %g", o.setpoint_um);
    /* e-stop still pressed: clearing re-trips at once */
    pt_supervisor_clear(&s);
    pt_supervisor_step(&s, &in, &o);
    CHECK_MSG(o.fault == PT_FAULT_ESTOP && o.state == PT_SAFE_HOLD, "re-trip");
}

/* A hold already beyond the stand-off stays there: the safe state never moves toward the work. */
static void test_beyond_standoff_stays(void)
{
    pt_supervisor s;
    pt_supervisor_cfg cfg = lathe_cfg();
    pt_supervisor_in in;
    pt_supervisor_out o;
    int k;
    memset(&in, 0, sizeof in);
    in.sensor_in_range = 1;
    in.setpoint_um = -16.5;
    in.sensor_um = -16.5;
    pt_supervisor_init(&s, &cfg, -16.5);
    in.deadline_overrun = 1;
    pt_supervisor_step(&s, &in, &o);
    in.deadline_overrun = 0;
    for (k = 0; k < 100; ++k) {
        pt_supervisor_step(&s, &in, &o);
        CHECK_MSG(o.setpoint_um == -16.5, "moved to %g", o.setpoint_um);
    }
    CHECK_MSG(o.state == PT_SAFE_SAFE && o.fault == PT_FAULT_DEADLINE_OVERRUN, "state %d", o.state);
}

/* A tool that crept past the stroke's end (the amplifier at its limit holding the stand-off):
 * a fault holds at the stroke's end, not at the reading, so the hold is a set-point the
 * supervisor accepts after a clear.  Abort, clear, abort, clear: no stroke_limit, ever. */
static void test_hold_never_beyond_the_stroke(void)
{
    pt_supervisor s;
    pt_supervisor_cfg cfg = lathe_cfg();
    pt_supervisor_in in;
    pt_supervisor_out o;
    int round, k;
    cfg.standoff_um = cfg.stroke_min_um;          /* the bundled lathe: stand-off = stroke end */
    memset(&in, 0, sizeof in);
    in.sensor_in_range = 1;
    pt_supervisor_init(&s, &cfg, cfg.stroke_min_um);
    for (round = 0; round < 3; ++round) {
        double before = pt_supervisor_setpoint_um(&s);
        in.setpoint_um = before;                  /* the player holds where the clear left it */
        in.sensor_um = cfg.stroke_min_um - 0.004; /* 4 nm beyond the end */
        for (k = 0; k < 20; ++k) {
            pt_supervisor_step(&s, &in, &o);
            CHECK_MSG(o.fault == PT_FAULT_NONE, "round %d: fault %d before the abort", round, o.fault);
        }
        in.estop = 1;                             /* the host abort enters as the e-stop */
        for (k = 0; k < 100; ++k) {
            pt_supervisor_step(&s, &in, &o);
            CHECK_MSG(o.setpoint_um >= cfg.stroke_min_um && o.setpoint_um <= before,
                      "round %d: safe set-point %.17g outside [stroke_min, %.17g]", round,
                      o.setpoint_um, before);
        }
        CHECK_MSG(o.fault == PT_FAULT_ESTOP && o.state == PT_SAFE_SAFE, "round %d: state %d", round,
                  o.state);
        in.estop = 0;
        pt_supervisor_clear(&s);
    }
    in.setpoint_um = pt_supervisor_setpoint_um(&s);
    pt_supervisor_step(&s, &in, &o);
    CHECK_MSG(o.fault == PT_FAULT_NONE && o.state == PT_SAFE_RUN, "after the last clear: fault %d",
              o.fault);
}

static void test_priority_and_mask(void)
{
    pt_supervisor s;
    pt_supervisor_cfg cfg = lathe_cfg();
    pt_supervisor_in in;
    pt_supervisor_out o;
    memset(&in, 0, sizeof in);
    in.sensor_in_range = 0;
    in.tracker_fault = 1;
    in.estop = 1;
    pt_supervisor_init(&s, &cfg, 0.0);
    pt_supervisor_step(&s, &in, &o);
    CHECK_MSG(o.fault == PT_FAULT_ESTOP, "first %d", o.fault);
    CHECK_MSG(o.fault_mask == ((1u << PT_FAULT_ESTOP) | (1u << PT_FAULT_SENSOR_RANGE) | (1u << PT_FAULT_MISSING_INDEX)),
          "mask %x", o.fault_mask);
    CHECK_MSG(!o.use_feedback, "feedback with a bad sensor");
    CHECK_MSG(strcmp(pt_fault_name(99), "unknown") == 0 && strcmp(pt_fault_name(0), "none") == 0, "names");
}

static void test_config_fault_cannot_be_cleared(void)
{
    pt_supervisor s;
    pt_supervisor_cfg cfg = lathe_cfg();
    pt_supervisor_in in;
    pt_supervisor_out o;
    memset(&in, 0, sizeof in);
    in.sensor_in_range = 1;
    cfg.standoff_um = 1.0;   /* into the work: refused */
    CHECK_MSG(pt_supervisor_init(&s, &cfg, 3.0) == -1, "accepted");
    pt_supervisor_clear(&s);
    in.setpoint_um = 3.0;
    pt_supervisor_step(&s, &in, &o);
    CHECK_MSG(o.fault == PT_FAULT_CONFIG && o.state == PT_SAFE_SAFE && o.setpoint_um == 0.0, "config %d %g", o.fault,
          o.setpoint_um);
    CHECK_MSG(strcmp(pt_fault_name(PT_FAULT_CONFIG), "config") == 0, "name");
    {
        volatile double zero = 0.0;
        CHECK_MSG(pt_supervisor_clamp_voltage(zero / zero, -500.0, 500.0) == 0.0, "nan");
    }
    CHECK_MSG(pt_supervisor_clamp_voltage(700.0, -500.0, 500.0) == 500.0, "clamp");
}

static int dump(void)
{
    pt_supervisor s;
    pt_supervisor_cfg c;
    pt_supervisor_out o;
    unsigned long trip, link;
    double initial_um;
    char line[512];
    if (scanf("%lf %lf %lf %lf %lf %lf %lf %lf %lf %lu %lu %lf %lf %lf %lf", &c.dt_s, &c.stroke_min_um,
              &c.stroke_max_um, &c.slew_limit_um_per_s, &c.sensor_range_um, &c.capacitance_nf,
              &c.capacitance_rise_per_v, &c.bias_v, &c.current_limit_a, &trip, &link, &c.hold_s,
              &c.retract_rate_um_per_s, &c.standoff_um, &initial_um) != 15) {
        return 2;
    }
    c.current_trip_ticks = (uint32_t)trip;
    c.link_timeout_ticks = (uint32_t)link;
    printf("init %d\n", pt_supervisor_init(&s, &c, initial_um));
    while (fgets(line, sizeof line, stdin)) {
        pt_supervisor_in in;
        int inr, dl, es;
        unsigned long ticks;
        if (line[0] == 'C') {
            pt_supervisor_clear(&s);
            continue;
        }
        if (sscanf(line, "%lf %lf %d %lf %d %d %lu %d", &in.setpoint_um, &in.sensor_um, &inr, &in.amp_cmd_v,
                   &in.tracker_fault, &dl, &ticks, &es) != 8) {
            continue;
        }
        in.sensor_in_range = inr;
        in.deadline_overrun = dl;
        in.ticks_since_host_msg = (uint32_t)ticks;
        in.estop = es;
        pt_supervisor_step(&s, &in, &o);
        printf("%.17g %.17g %d %u %d %d\n", o.setpoint_um, o.current_a, o.fault, o.fault_mask, o.state,
               o.use_feedback);
    }
    return 0;
}

int main(int argc, char **argv)
{
    if (argc > 1 && strcmp(argv[1], "--dump") == 0) {
        return dump();
    }
    run_fault("estop", PT_FAULT_ESTOP, inj_estop);
    run_fault("deadline_overrun", PT_FAULT_DEADLINE_OVERRUN, inj_deadline);
    run_fault("link_silence", PT_FAULT_LINK_SILENCE, inj_link);
    run_fault("sensor_range", PT_FAULT_SENSOR_RANGE, inj_sensor);
    run_fault("missing_index", PT_FAULT_MISSING_INDEX, inj_missing);
    run_fault("misplaced_index", PT_FAULT_MISPLACED_INDEX, inj_misplaced);
    run_fault("amplifier_current", PT_FAULT_AMPLIFIER_CURRENT, inj_current);
    run_fault("stroke_limit", PT_FAULT_STROKE_LIMIT, inj_stroke);
    run_fault("slew_limit", PT_FAULT_SLEW_LIMIT, inj_slew);
    test_hold_then_retract_profile();
    test_beyond_standoff_stays();
    test_hold_never_beyond_the_stroke();
    test_priority_and_mask();
    test_config_fault_cannot_be_cleared();
    return rt_check_report("test_supervisor");
}
