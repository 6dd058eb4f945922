/* The full real-time tick: tracker -> player -> supervisor -> controller -> voltage clamp.
 *
 * pt_rt holds every state of one loop in fixed-size structs; pt_rt_tick neither allocates nor
 * makes a system call.  Per tick, in this order (docs/realtime-loop.md, "The full tick"):
 *   1. pt_tracker_update(count, index_latch, index_serial)
 *   2. player at pt_tracker_predict_rev(latency_lead_s + P dt), speed, t = (tick + P) dt, the
 *      CNC's sync index, phase_valid = homed, where P is the ZPETC preview (0 without): its
 *      set-point is r_ahead, and the request of this tick (r_now) is the one it gave P ticks
 *      ago (a ring of P set-points), so the ZPETC sees exactly the future it will be asked to
 *      track, for one player evaluation per tick (pt_player_preview would cost P); the op
 *      index, op state and done flag go through the same ring, so the tick reports the op
 *      progress of the set-point the controller tracks (done means done there)
 *   3. pt_supervisor_step(request = player set-point, sensor, last U, tracker fault, ...)
 *   4. controller on r = supervisor set-point; once faulted r_ahead = r and the repetitive
 *      feedforward is off; without feedback (sensor fault) the command continues open loop
 *      from the last closed-loop one: u = u_f + (r - r_f) / open_loop_gain_um_per_v
 *   5. u = pt_supervisor_clamp_voltage(u), kept as next tick's U_prev
 * A host abort (pt_tick_in.host_abort) enters the supervisor as an e-stop and is reported as its
 * own fault, PT_RT_FAULT_HOST_ABORT ("host_abort"), when it was the cause.  Clearing after a
 * sensor_range fault re-initialises the feedback law at the present command, reading and
 * set-point (rt_ctrl_init_at): the command ran open loop meanwhile, and the law's memory would
 * otherwise step it back to where the sensor went (an amplifier_current trip).
 * actuator_rt/reference_tick.py (ReferenceLoop) repeats every operation in the same order.
 */
#ifndef PT_RT_TICK_H
#define PT_RT_TICK_H

#include <stddef.h>
#include <stdint.h>

#include "player.h"
#include "rt_ctrl.h"
#include "rt_types.h"
#include "supervisor.h"
#include "tracker.h"

/* Configuration block: PT_RT_CFG_BLOCK_LEN doubles, integers as exact doubles, in the order
 * of PT_RT_CFG_FIELDS (the one list of its fields: the enum and the names the extension
 * exports to Python, actuator_rt.rt.CONFIG_FIELDS, are made from it). */
#define PT_RT_CFG_FIELDS(X) \
    X(DT_S, dt_s) \
    X(U_MIN_V, u_min_v) \
    X(U_MAX_V, u_max_v) \
    X(COUNTS_PER_REV, counts_per_rev) \
    X(LOOP_FREQ_HZ, loop_freq_hz) \
    X(INDEX_TOLERANCE_COUNTS, index_tolerance_counts) \
    X(MISSING_INDEX_REVS, missing_index_revs) \
    X(STROKE_MIN_UM, stroke_min_um) \
    X(STROKE_MAX_UM, stroke_max_um) \
    X(SLEW_LIMIT_UM_PER_S, slew_limit_um_per_s) \
    X(SENSOR_RANGE_UM, sensor_range_um) \
    X(CAPACITANCE_NF, capacitance_nf) \
    X(CAPACITANCE_RISE_PER_V, capacitance_rise_per_v) \
    X(BIAS_V, bias_v) \
    X(CURRENT_LIMIT_A, current_limit_a) \
    X(CURRENT_TRIP_TICKS, current_trip_ticks) \
    X(LINK_TIMEOUT_TICKS, link_timeout_ticks) \
    X(HOLD_S, hold_s) \
    X(RETRACT_RATE_UM_PER_S, retract_rate_um_per_s) \
    X(STANDOFF_UM, standoff_um) \
    X(LATENCY_LEAD_S, latency_lead_s) \
    X(OPEN_LOOP_GAIN_UM_PER_V, open_loop_gain_um_per_v)

enum {
#define PT_RT_CFG_ENUM(id, name) PT_RT_CFG_##id,
    PT_RT_CFG_FIELDS(PT_RT_CFG_ENUM)
#undef PT_RT_CFG_ENUM
    PT_RT_CFG_BLOCK_LEN
};

typedef struct {
    uint32_t encoder_count;        /* free-running quadrature count, wraps modulo 2^32 */
    uint32_t index_latch;          /* count latched at the latest index pulse */
    uint32_t index_serial;         /* index pulses since power-on (wraps) */
    double sensor_um;              /* measured tool position, um (+ = into the work) */
    int sensor_in_range;           /* the sensor's own in-range flag */
    uint32_t cnc_sync_index;       /* highest sync point the CNC has reached */
    int estop;                     /* e-stop input */
    uint32_t ticks_since_host_msg; /* link watchdog, ticks */
    int deadline_overrun;          /* the previous tick missed its deadline */
    int host_abort;                /* the host aborted: safe state, reported as host_abort */
    double cnc_z_mm;               /* the CNC's Z, mm: where a profile series varies along Z
                                    * (taken as it is, not predicted: Z moves microns in the
                                    * lead time) */
} pt_tick_in;

/* When the repetitive feedforward learns (pt_rt_set_repetitive_mode). */
enum {
    PT_REP_LEARN_ALWAYS = 0,    /* while running with a valid phase (spindle-periodic errors) */
    PT_REP_LEARN_IN_PROFILE = 1 /* only while a profile is on (gain > 0); forgets when it ends */
};

/* Fault codes of the tick: the supervisor's pt_fault_code, and the host abort. */
enum { PT_RT_FAULT_HOST_ABORT = PT_FAULT_COUNT, PT_RT_FAULT_COUNT };

typedef struct {
    double amp_cmd_v;      /* amplifier command, V relative to the bias (clamped) */
    double setpoint_um;    /* what the controller tracked (after the supervisor), um */
    double request_um;     /* the player's set-point at the predicted phase, um */
    double phase_rev;      /* tracker phase (not the predicted one), rev */
    double speed_rps;      /* tracker speed, rev/s */
    double current_a;      /* supervisor's amplifier current estimate, A */
    double correction;     /* repetitive output (um or V) */
    double error_um;       /* setpoint_um - sensor_um */
    uint64_t tick;         /* index of this tick since configuration */
    uint32_t op_index;     /* op of the tracked set-point (n_ops when finished); the player is P
                            * ticks ahead of it */
    uint32_t fault_mask;   /* every fault seen since the last clear, bit 1u << code */
    int op_state;          /* pt_op_state */
    int done;              /* player done and no fault latched */
    int fault;             /* latched pt_fault_code or PT_RT_FAULT_HOST_ABORT (pt_rt_fault_name) */
    int safe_state;        /* pt_safe_state */
    int homed;             /* the tracker has seen an index */
    int use_feedback;      /* 0 while a sensor fault is latched (open-loop command) */
    int schedule_error;    /* pt_schedule_status of the loaded schedule */
} pt_tick_out;

/* The bits of a telemetry record's flags byte (docs/protocol.md; LAYOUT["telemetry_flags"] names
 * them in bit order for the host). */
#define PT_TLM_FLAG_HOMED 1u            /* pt_tick_out.homed */
#define PT_TLM_FLAG_SENSOR_IN_RANGE 2u  /* pt_tick_in.sensor_in_range */
#define PT_TLM_FLAG_DONE 4u             /* pt_tick_out.done */

/* What the player gave one tick, kept for the P ticks of the preview: the tick reports the op
 * progress of the set-point the controller tracks (done when it has got there). */
typedef struct {
    double setpoint_um;
    uint32_t op_index;
    int op_state;
    int done;
} pt_rt_ring_entry;

typedef struct {
    double dt_s, u_min_v, u_max_v, latency_lead_s, open_loop_gain_um_per_v;
    pt_tracker_cfg tracker;
    pt_supervisor_cfg supervisor;
} pt_rt_cfg;

typedef struct {
    pt_rt_cfg cfg;
    int configured;          /* pt_rt_configure accepted the block */
    pt_tracker tracker;
    pt_schedule schedule;
    pt_player player;
    pt_supervisor supervisor;
    rt_ctrl ctrl;
    double last_u_v;         /* amplifier command of the previous tick (clamped), V */
    double ol_u_v, ol_r_um;  /* anchor: last closed-loop command and its set-point */
    uint64_t tick;           /* ticks run since configuration */
    uint64_t faulted_ticks;  /* ticks with a fault latched */
    uint64_t overruns;       /* ticks that reported a deadline overrun */
    uint32_t fault_trips;    /* faults latched since configuration */
    int last_fault;          /* fault of the previous tick (to count trips) */
    int fault;               /* the tick's fault code of the last tick (pt_rt_fault) */
    double last_y_um;        /* sensor reading of the last tick, um */
    int host_aborted;        /* the latched e-stop came from the host abort */
    int estop_seen;          /* the e-stop input was set since the last clear */
    uint32_t abort_mask;     /* bit PT_RT_FAULT_HOST_ABORT once the host aborted */
    int rep_mode;            /* PT_REP_LEARN_* */
    int rep_used;            /* PT_REP_LEARN_IN_PROFILE: the table learnt in this profile */
    pt_rt_ring_entry ring[RT_MAX_PREVIEW]; /* the player's last P outputs (r_now .. r_ahead) */
    int ring_len, ring_pos;
    uint32_t out_op_index;   /* op index and state the last tick reported (before the first: */
    int out_op_state;        /* those the first will report unless it starts an op) */
} pt_rt;

/* Decodes and checks a configuration block into cfg; RT_OK, RT_ERR_SIZE or RT_ERR_VALUE. */
rt_status pt_rt_cfg_from_block(pt_rt_cfg *cfg, const double *w, size_t n);
/* Initialises the whole loop from a configuration block: tracker, supervisor (set-point 0),
 * empty schedule, no controller (the command holds 0 V until pt_rt_load_feedback).  On a bad
 * block the loop still initialises, faulted and safe (the supervisor latches config), and the
 * status says why. */
rt_status pt_rt_configure(pt_rt *rt, const double *w, size_t n);
/* pt_rt_configure with the supervisor's set-point (and the player's hold) starting at initial_um
 * instead of 0: a new configuration continues where the tool is held.  A non-finite initial_um
 * is refused (RT_ERR_VALUE, the loop faulted as for a bad block). */
rt_status pt_rt_configure_at(pt_rt *rt, const double *w, size_t n, double initial_um);
/* Host silence that trips link_silence, ticks (0 = no link expected); takes effect at once. */
void pt_rt_set_link_timeout_ticks(pt_rt *rt, uint32_t ticks);
/* PT_REP_LEARN_ALWAYS (default) or PT_REP_LEARN_IN_PROFILE: the table then learns only while
 * the player's profile gain (at the set-point P ticks ahead) is above 0 and is cleared at the
 * first tick without a profile after one, as the dry run does; RT_ERR_VALUE for another mode. */
rt_status pt_rt_set_repetitive_mode(pt_rt *rt, int mode);
/* The tick's fault code now (pt_fault_code or PT_RT_FAULT_HOST_ABORT). */
int pt_rt_fault(const pt_rt *rt);
/* Name of a tick fault code: pt_fault_name, and "host_abort". */
const char *pt_rt_fault_name(int code);
rt_status pt_rt_load_feedback(pt_rt *rt, int kind, const double *w, size_t n);
rt_status pt_rt_load_zpetc(pt_rt *rt, const double *w, size_t n);
rt_status pt_rt_load_repetitive(pt_rt *rt, const double *w, size_t n);
/* Packed PhaseSchedule (player.h); the player restarts at op 0 from the supervisor's present
 * set-point.  A refused schedule is replaced by the empty one; returns pt_schedule_status. */
int pt_rt_load_schedule(pt_rt *rt, const uint8_t *buf, size_t len);
/* Clears the tracker's and the supervisor's latch (and the host abort) and holds the
 * supervisor's set-point on an empty schedule (load the next one afterwards).  The controller
 * keeps its state (it has been tracking the safe set-point), except after a sensor fault: then
 * the law restarts bumpless at the last command, reading and set-point (rt_ctrl_init_at). */
void pt_rt_clear_faults(pt_rt *rt);
void pt_rt_tick(pt_rt *rt, const pt_tick_in *in, pt_tick_out *out);

#endif
