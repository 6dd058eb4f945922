/* A simulated quadrature spindle encoder sampled once per tick (software in the loop: the mock
 * CNC of a dry run through actuator_rt/encoder_sim.py, and the daemon's sim backend).  The
 * contract of tracker.h: at spindle angle a (rev, 0 = the index mark of revolution 0) the
 * count is n = floor(a cpr) + count_offset modulo 2^32; crossing the index mark of revolution
 * k (the boundary at cell k cpr, lo < k cpr <= hi of the cells sampled before and now) latches
 * k cpr + shift(k) + count_offset and counts one index pulse, in the order crossed, unless the
 * pulse is dropped.  Faults: drop_revs (pulses never sent), shift (revolution, counts) pairs
 * (misplaced pulses), drop_all (no pulse at all).  No allocation: the lists are the caller's. */
#ifndef PT_ENCODER_SIM_H
#define PT_ENCODER_SIM_H

#include <stddef.h>
#include <stdint.h>

typedef struct {
    int64_t cpr;                 /* counts per revolution (> 0) */
    int64_t count_offset;        /* count at angle 0 */
    const int64_t *drop_revs;    /* n_drop revolutions whose pulse is never sent */
    size_t n_drop;
    const int64_t *shift_revs;   /* n_shift revolutions whose pulse is misplaced ... */
    const int64_t *shift_counts; /* ... by these counts */
    size_t n_shift;
    int drop_all;                /* 1: no index pulse is delivered */
} pt_encoder_spec;

typedef struct {
    int have_cell;               /* 0 before the first sample */
    int64_t cell;                /* floor(angle cpr) of the last sample */
    uint32_t latch, serial;      /* index latch and serial delivered */
} pt_encoder;

/* Samples the encoder at angle_rev; returns the count (latch and serial are in e). */
uint32_t pt_encoder_sample(pt_encoder *e, const pt_encoder_spec *s, double angle_rev);

/* n samples, exactly as n calls of pt_encoder_sample: count[k], and latch[k], serial[k] after
 * sample k.  Between index marks (most ticks) no division is done. */
void pt_encoder_run(pt_encoder *e, const pt_encoder_spec *s, const double *angle_rev, size_t n,
                    uint32_t *count, uint32_t *latch, uint32_t *serial);

#endif
