/* The dry run's batch: the full real-time tick closed around the plant simulator and the
 * workpiece, fed from the mock CNC's trace, one call per chunk (no Python per tick).
 *
 * Tick k, in this order (docs/simulate.md, "One path"):
 *   1. the tick (rt_tick.h) on the CNC's encoder count, index latch and serial, sync index and
 *      e-stop, and the plant's sensor reading of the start of tick k;
 *   2. the tool at the CNC's radius minus the actuator's position of the start of tick k cuts
 *      the part at the spindle angle of tick k (cut.h): chip, width, the force Ff;
 *   3. the plant steps with the tick's amplifier command and that force.
 * The same pt_rt_tick as the daemon and the LinuxCNC component: the dry run runs the code that
 * cuts the part.  Outputs may be NULL (not recorded).
 */
#ifndef PT_DRY_RUN_H
#define PT_DRY_RUN_H

#include <stddef.h>
#include <stdint.h>

#include "cut.h"
#include "plant.h"
#include "rt_tick.h"

/* Bits of pt_dry_io.limited: what the amplifier could not deliver during the tick. */
enum {
    PT_LIMIT_VOLTAGE = 1u,   /* the command was clamped to the voltage range */
    PT_LIMIT_CURRENT = 2u    /* the current limit bounded dU/dt */
};

typedef struct {
    /* inputs: the CNC and its encoder */
    const uint32_t *encoder_count, *index_latch, *index_serial, *cnc_sync_index;
    const uint32_t *estop;              /* may be NULL: never */
    const double *angle_rev;            /* true spindle angle, rev (the part turns with it) */
    const double *x_mm;                 /* CNC tool radius, mm */
    const double *z_mm;                 /* CNC tool Z, mm */
    const double *lon_feed_mm_per_rev;  /* longitudinal turning: signed Z feed per rev; 0 radial */
    /* outputs */
    double *u_v, *position_um, *sensor_um, *request_um, *setpoint_um, *phase_rev, *speed_rps,
        *current_a, *correction, *error_um, *force_n, *tangential_n, *chip_um, *gain;
    uint32_t *fault, *fault_mask, *done, *op_index, *op_state, *active, *limited;
} pt_dry_io;

/* When pt_dry_run returns early (bits of its stop argument). */
enum {
    PT_DRY_STOP_NEW_OP = 1u,  /* after the first tick at which a later op has begun (the caller
                               * looks at the part before the op changes it) */
    PT_DRY_STOP_DONE = 2u     /* after the first tick whose done output is 1 (a done probe) */
};

/* The signed Z feed per revolution where the tool turns along Z (it moves along Z more than
 * along X -- steps dx_mm, dz_mm on any common time base -- at a feed per revolution: path speed
 * speed_mm_per_s at rpm), 0 where it cuts radially, mm/rev: the one rule of the dry run and of
 * the live run's relay to the sim backend. */
/* The output arrays (pt_dry_io names) the batch's fast loop is compiled for, with a part and
 * no e-stop input; NULL-terminated.  Any other set runs correctly, more slowly. */
extern const char *const pt_dry_chunk_outputs[];

double pt_dry_lon_feed(double dx_mm, double dz_mm, double speed_mm_per_s, double rpm);

/* pt_dry_lon_feed along a trace of n ticks, the steps the trace's central differences (one-sided
 * at its ends, as numpy.gradient), into out. */
void pt_dry_lon_feed_trace(size_t n, const double *x_mm, const double *z_mm,
                           const double *speed_mm_per_s, const double *rpm, double *out);

/* The spindle's true phase on the loop's zero, what a dry run measures against: the centre of
 * the encoder cell the spindle is in, 0 at the first index crossed (before it, relative to
 * revolution 0), continued across calls. */
typedef struct {
    int64_t cpr;          /* encoder counts per revolution */
    int have_rev0;        /* rev0 = the revolution of the first sample */
    int64_t rev0;
    int have_origin;      /* origin = the revolution of the first index crossed */
    double origin_rev;
    int homed;            /* an index has been crossed */
} pt_true_phase;

/* n ticks of true angle angle_rev (rev): phase_rev, whether homed (valid, 0/1), and the speed
 * speed_rps = the phase's central differences (one-sided at the ends, as numpy.gradient) / dt_s
 * (0 for a single tick).  The origin found anywhere in the call applies to all its ticks. */
void pt_dry_true_phase(pt_true_phase *t, size_t n, const double *angle_rev, double dt_s,
                       double *phase_rev, double *speed_rps, uint32_t *valid);

/* Runs up to n ticks, fewer when a stop condition of the mask stop is met.  cut may be NULL (no
 * part: no force).  Returns the ticks run. */
size_t pt_dry_run(pt_rt *rt, rt_plant *p, pt_cut *cut, size_t n, const pt_dry_io *io,
                  unsigned stop);

#endif
