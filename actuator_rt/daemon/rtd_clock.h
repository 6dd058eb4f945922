/* rtd_clock - the fixed-rate timing loop of piezoturn-rtd and its latency statistics.
 *
 * The loop sleeps with clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME) to absolute deadlines
 * t0 + k * period, so the rate does not drift with the work done per tick.  Each wake-up's
 * latency (actual wake-up time minus the deadline, what cyclictest reports) goes into a
 * histogram of 1 us bins.  A tick whose work ends after the next deadline is an overrun; when
 * whole periods were missed the loop skips them (it never tries to catch up with a burst of
 * ticks) and counts them as missed ticks.
 *
 * Real-time permissions (rtd_rt_setup): SCHED_FIFO for the calling thread and mlockall(); when
 * either is refused the loop still runs, in the recorded degraded mode.
 */
#ifndef RTD_CLOCK_H
#define RTD_CLOCK_H

#include <stddef.h>
#include <stdint.h>
#include <time.h>

#define RTD_HIST_BINS 1001u  /* bins 0..999 us of 1 us each; the last collects >= 1000 us */

typedef struct {
    uint32_t bins[RTD_HIST_BINS];
    uint64_t count;         /* wake-ups measured */
    uint64_t sum_ns;        /* for the mean */
    int64_t min_ns, max_ns; /* wake-up latency extremes, ns */
    uint64_t overruns;      /* ticks whose work ended after the next deadline */
    uint64_t missed_ticks;  /* deadlines skipped because they had already passed */
    int64_t max_work_ns;    /* longest tick (wake-up to end of work), ns */
    uint64_t caught_up_ticks; /* simulated clock: ticks run back to back after a late wake-up */
    uint64_t stalls;        /* wake-ups later than the stall threshold */
} rtd_hist;

void rtd_hist_init(rtd_hist *h);
void rtd_hist_add(rtd_hist *h, int64_t latency_ns);
/* Latency below which a fraction p (0..1) of the wake-ups fell, us (upper bin edge). */
double rtd_hist_percentile_us(const rtd_hist *h, double p);
double rtd_hist_mean_us(const rtd_hist *h);

typedef struct {
    int64_t period_ns;
    int64_t next_ns;        /* the next deadline, CLOCK_MONOTONIC ns */
} rtd_clock;

int64_t rtd_now_ns(void);
/* Starts the schedule: the first deadline is one period from now. */
void rtd_clock_start(rtd_clock *c, int64_t period_ns);
/* Sleeps until the present deadline; returns the wake-up latency, ns (>= 0 when on time). */
int64_t rtd_clock_wait(rtd_clock *c);
/* Moves to the next deadline after a tick whose work ended at end_ns.  Returns the number of
 * deadlines skipped (0 normally); *overrun is set to 1 when the work ended after the next
 * deadline. */
uint64_t rtd_clock_advance(rtd_clock *c, int64_t end_ns, int *overrun);
/* Simulated clock: moves to the next deadline that is still ahead of now_ns by running through
 * the ones already past.  Returns how many deadlines are past (each one a tick to run now, back
 * to back), at most max_ticks; the deadlines beyond that bound are skipped and their number
 * stored in *skipped. */
uint64_t rtd_clock_catch_up(rtd_clock *c, int64_t now_ns, uint64_t max_ticks, uint64_t *skipped);

/* What the real-time setup obtained (the degraded mode is any of these missing). */
typedef struct {
    int fifo;                /* SCHED_FIFO granted */
    int priority;            /* its priority */
    int locked;              /* mlockall succeeded */
    int cpu;                 /* pinned CPU, -1 = none */
    char fifo_error[96];     /* strerror of the refusal, "" when granted */
    char lock_error[96];
} rtd_rt_status;

/* mlockall(MCL_CURRENT | MCL_FUTURE); call once, before the threads start. */
void rtd_rt_lock_memory(rtd_rt_status *st);
/* SCHED_FIFO at `priority` (0 = do not ask) and CPU affinity (cpu < 0 = none) for the calling
 * thread; prefaults some stack.  Records what was granted. */
void rtd_rt_setup_thread(rtd_rt_status *st, int priority, int cpu);
int rtd_rt_degraded(const rtd_rt_status *st);

#endif
