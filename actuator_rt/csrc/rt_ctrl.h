/* The controller stage of the tick: one feedback law (PID, RST or state feedback servo), an
 * optional ZPETC prefilter in front of it and an optional repetitive feedforward beside it.
 *
 * Per tick, in this order:
 *   r_loop = ZPETC on ? zpetc(r_ahead) : r_now          (r_ahead = set-point preview ticks ahead)
 *            (with zpetc_direct set the ZPETC is stepped but r_loop = r_now: the full tick's
 *            safe state, where there is no preview to invert)
 *   c      = repetitive on and phase valid ? table(theta + lead omega) : 0
 *   r_loop += c                                          (inject = reference)
 *   u      = feedback(r_loop, y), clamped to [u_min, u_max]
 *   u      = clamp(u + c, u_min, u_max)                  (inject = command)
 *   learn the error e = r_now - y at theta               (repetitive on and phase valid)
 * Where the amplifier cannot deliver what the profile needs, the table's clamp (limit) is what
 * bounds it: it winds up only to the limit, at those phases.
 */
#ifndef RT_CTRL_H
#define RT_CTRL_H

#include "pid.h"
#include "repetitive.h"
#include "rst.h"
#include "ssf.h"
#include "zpetc.h"

/* On a batch entry point (a loop of ticks): every call inside it inlined (GCC and clang), so that
 * a tick is one body the compiler schedules as a whole, its stages' in/out structs in registers
 * rather than passed through memory across calls.  The stages stay separate functions in the
 * source, for their own callers and tests.  bench_sil's full tick with the plant: 1,712 -> 1,454
 * instructions per tick.  Not on pt_rt_tick itself: with every law's code in one body the
 * PID and RST ticks (bench_tick_instructions) spill more than they save. */
#if defined(__GNUC__)
#define RT_FLATTEN __attribute__((flatten))
#else
#define RT_FLATTEN
#endif

typedef enum { RT_CTRL_NONE = 0, RT_CTRL_PID = 1, RT_CTRL_RST = 2, RT_CTRL_SSF = 3 } rt_ctrl_kind;

typedef struct {
    int kind, zpetc_on, rep_on, rep_learning;
    int zpetc_direct;  /* 1: the ZPETC keeps stepping (warm), the feedback law gets r_now */
    double u_min, u_max;
    rt_pid pid;
    rt_rst rst;
    rt_ssf ssf;
    rt_zpetc zpetc;
    rt_rep rep;
} rt_ctrl;

typedef struct {
    double u;          /* command, V */
    double r_loop;     /* reference handed to the feedback law, um */
    double correction; /* repetitive output (um or V, see inject) */
    double error;      /* r_now - y, um */
} rt_ctrl_out;

void rt_ctrl_init(rt_ctrl *c, double u_min, double u_max);
rt_status rt_ctrl_load_feedback(rt_ctrl *c, int kind, const double *w, size_t n);
rt_status rt_ctrl_load_zpetc(rt_ctrl *c, const double *w, size_t n);
rt_status rt_ctrl_load_repetitive(rt_ctrl *c, const double *w, size_t n);
void rt_ctrl_reset(rt_ctrl *c);
/* Bumpless re-initialisation of the feedback law at command u (V), measurement y and set-point r
 * (um), as if the loop had rested there: PID I = u - kp (r - y), D = 0, y_prev = y; RST every
 * history at r, y and u; state feedback at the fixed point of its observer and reference model,
 * xa = (I - Fa)^-1 (Ga u + Ha y), xm = (I - Fm)^-1 Gm r (Gaussian elimination with partial
 * pivoting; a singular system leaves that state as it was); the ZPETC at rest on r (inputs r,
 * outputs sum(C) r / sum(D)).  The repetitive table is not touched.  Bounded work (at most 12 x 12), no allocation: callable at a tick boundary.
 * Used after a sensor fault, when the command has run open loop away from the law's memory. */
void rt_ctrl_init_at(rt_ctrl *c, double u, double y, double r);
int rt_ctrl_preview(const rt_ctrl *c);
void rt_ctrl_step(rt_ctrl *c, double r_now, double r_ahead, double y, double phase_rev,
                  double rev_per_tick, int phase_valid, rt_ctrl_out *out);

#endif
