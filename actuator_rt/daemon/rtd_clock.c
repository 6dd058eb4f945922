/* The fixed-rate timing loop and its latency histogram (see rtd_clock.h). */
#define _GNU_SOURCE 1 /* sched_setaffinity, CPU_SET */

#include "rtd_clock.h"

#include <errno.h>
#include <pthread.h>
#include <sched.h>
#include <string.h>
#include <sys/mman.h>

void rtd_hist_init(rtd_hist *h)
{
    memset(h, 0, sizeof(*h));
    h->min_ns = INT64_MAX;
    h->max_ns = INT64_MIN;
}

void rtd_hist_add(rtd_hist *h, int64_t latency_ns)
{
    int64_t us = latency_ns > 0 ? latency_ns / 1000 : 0;
    uint32_t bin = us >= (int64_t)(RTD_HIST_BINS - 1u) ? RTD_HIST_BINS - 1u : (uint32_t)us;
    h->bins[bin]++;
    h->count++;
    h->sum_ns += (uint64_t)(latency_ns > 0 ? latency_ns : 0);
    if (latency_ns < h->min_ns) {
        h->min_ns = latency_ns;
    }
    if (latency_ns > h->max_ns) {
        h->max_ns = latency_ns;
    }
}

double rtd_hist_percentile_us(const rtd_hist *h, double p)
{
    uint64_t need, seen = 0;
    uint32_t i;
    if (h->count == 0u) {
        return 0.0;
    }
    /* the smallest bin edge with at least ceil(p * count) wake-ups at or below it */
    need = (uint64_t)(p * (double)h->count);
    if ((double)need < p * (double)h->count) {
        need++;
    }
    if (need == 0u) {
        need = 1u;
    }
    for (i = 0; i < RTD_HIST_BINS; i++) {
        seen += h->bins[i];
        if (seen >= need) {
            if (i == RTD_HIST_BINS - 1u) {
                return (double)h->max_ns / 1000.0;  /* beyond the table: the true maximum */
            }
            return (double)(i + 1u);
        }
    }
    return (double)h->max_ns / 1000.0;
}

double rtd_hist_mean_us(const rtd_hist *h)
{
    return h->count ? (double)h->sum_ns / (double)h->count / 1000.0 : 0.0;
}

int64_t rtd_now_ns(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (int64_t)ts.tv_sec * 1000000000LL + (int64_t)ts.tv_nsec;
}

void rtd_clock_start(rtd_clock *c, int64_t period_ns)
{
    c->period_ns = period_ns;
    c->next_ns = rtd_now_ns() + period_ns;
}

int64_t rtd_clock_wait(rtd_clock *c)
{
    struct timespec ts;
    int rc;
    ts.tv_sec = (time_t)(c->next_ns / 1000000000LL);
    ts.tv_nsec = (long)(c->next_ns % 1000000000LL);
    do {
        rc = clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, NULL);
    } while (rc == EINTR);
    return rtd_now_ns() - c->next_ns;
}

uint64_t rtd_clock_advance(rtd_clock *c, int64_t end_ns, int *overrun)
{
    uint64_t skipped = 0;
    c->next_ns += c->period_ns;
    *overrun = end_ns > c->next_ns;
    if (*overrun) {
        /* Deadlines already in the past are skipped, never run back to back. */
        int64_t behind = end_ns - c->next_ns;
        skipped = (uint64_t)(behind / c->period_ns) + 1u;
        c->next_ns += (int64_t)skipped * c->period_ns;
    }
    return skipped;
}

uint64_t rtd_clock_catch_up(rtd_clock *c, int64_t now_ns, uint64_t max_ticks, uint64_t *skipped)
{
    uint64_t due = 0;
    *skipped = 0;
    if (now_ns >= c->next_ns) {
        due = (uint64_t)((now_ns - c->next_ns) / c->period_ns) + 1u;
    }
    if (due > max_ticks) {
        *skipped = due - max_ticks;
        c->next_ns += (int64_t)*skipped * c->period_ns;
        due = max_ticks;
    }
    return due;
}

void rtd_rt_lock_memory(rtd_rt_status *st)
{
    if (mlockall(MCL_CURRENT | MCL_FUTURE) == 0) {
        st->locked = 1;
        st->lock_error[0] = '\0';
    } else {
        st->locked = 0;
        strncpy(st->lock_error, strerror(errno), sizeof(st->lock_error) - 1u);
        st->lock_error[sizeof(st->lock_error) - 1u] = '\0';
    }
}

void rtd_rt_setup_thread(rtd_rt_status *st, int priority, int cpu)
{
    volatile unsigned char stack[64 * 1024];
    size_t i;
    st->fifo = 0;
    st->priority = 0;
    st->cpu = -1;
    st->fifo_error[0] = '\0';
    if (priority > 0) {
        struct sched_param sp;
        int rc;
        memset(&sp, 0, sizeof(sp));
        sp.sched_priority = priority;
        rc = pthread_setschedparam(pthread_self(), SCHED_FIFO, &sp);
        if (rc == 0) {
            st->fifo = 1;
            st->priority = priority;
        } else {
            strncpy(st->fifo_error, strerror(rc), sizeof(st->fifo_error) - 1u);
            st->fifo_error[sizeof(st->fifo_error) - 1u] = '\0';
        }
    } else {
        strncpy(st->fifo_error, "not requested", sizeof(st->fifo_error) - 1u);
    }
    if (cpu >= 0) {
        cpu_set_t set;
        CPU_ZERO(&set);
        CPU_SET(cpu, &set);
        if (pthread_setaffinity_np(pthread_self(), sizeof(set), &set) == 0) {
            st->cpu = cpu;
        }
    }
    /* Touch the stack the loop will use, so no page fault happens inside it later. */
    for (i = 0; i < sizeof(stack); i += 512u) {
        stack[i] = 0u;
    }
}

int rtd_rt_degraded(const rtd_rt_status *st)
{
    return !(st->fifo && st->locked);
}
