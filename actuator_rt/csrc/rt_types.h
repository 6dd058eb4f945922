/* Common definitions of the real-time core: sizes, status codes, small inline helpers.
 *
 * Everything the tick touches lives in fixed-size structs sized by the constants below, so the
 * tick never allocates.  Coefficients arrive as flat arrays of doubles ("download blocks", see
 * docs/realtime-loop.md); every loader validates its block and returns an rt_status.
 */
#ifndef RT_TYPES_H
#define RT_TYPES_H

#include <math.h>
#include <stddef.h>
#include <stdint.h>
#include <string.h>

#define RT_MAX_POLY 16      /* coefficients per polynomial (degree 15) */
#define RT_MAX_STATES 12    /* states of an observer or a reference model */
#define RT_MAX_PREVIEW 32   /* future set-points a ZPETC may look at */
#define RT_REP_MAX_BINS 1024 /* bins of the repetitive learning table per revolution */

typedef enum {
    RT_OK = 0,
    RT_ERR_SIZE = 1,   /* block too short, too long, or an order beyond the fixed maxima */
    RT_ERR_VALUE = 2,  /* a coefficient that is not finite or out of its range */
    RT_ERR_KIND = 3    /* unknown controller kind */
} rt_status;

static inline double rt_clamp(double v, double lo, double hi)
{
    /* NaN maps to lo: a non-finite command must never reach the amplifier as a large value. */
    if (v > hi) {
        return hi;
    }
    if (v >= lo) {
        return v;
    }
    return lo;
}

/* Finite test on the bits (exponent not all ones): plain C99 without <math.h> macros, and a
 * handful of instructions on every checked value of every tick. */
static inline int rt_finite(double v)
{
    uint64_t u;
    memcpy(&u, &v, sizeof u);
    return (u & 0x7FF0000000000000ull) != 0x7FF0000000000000ull;
}

/* floor(v), the same bits: by the integer conversion where that is exact (|v| < 2^52, where a
 * double's integer part fits int64), a handful of instructions on the tick's phase reductions
 * instead of the generic sequence; copysign keeps floor(-0.0) = -0.0; huge, inf and NaN go to
 * floor() itself. */
static inline double rt_floor(double v)
{
    if (v > -4503599627370496.0 && v < 4503599627370496.0) {
        const double t = (double)(int64_t)v;
        return t > v ? t - 1.0 : copysign(t, v);
    }
    return floor(v);
}

/* a / b rounded toward minus infinity (b != 0): the revolution of a count, the pass of a bin. */
static inline int64_t rt_floor_div(int64_t a, int64_t b)
{
    const int64_t q = a / b;
    return (a % b != 0 && ((a < 0) != (b < 0))) ? q - 1 : q;
}

/* The last RT_MAX_POLY values of a signal, newest first: window(h)[i] = the value pushed i
 * pushes ago.  A ring stored twice over, RT_MAX_POLY slots apart, so that the window is
 * contiguous wherever the ring stands: a push is two stores and an index step, where shifting
 * the window along was a memmove call per history per tick (the call also spilled the tick's
 * live registers).  No pointer inside: a state that holds one copies with memcpy. */
typedef struct {
    double v[2 * RT_MAX_POLY];
    unsigned at;   /* where the window starts, 0 .. RT_MAX_POLY - 1 */
} rt_hist;

/* The ring steps back by a mask: RT_MAX_POLY must be a power of two (this fails to compile if
 * it is not). */
typedef char rt_hist_size_is_a_power_of_two[(RT_MAX_POLY & (RT_MAX_POLY - 1)) == 0 ? 1 : -1];

static inline const double *rt_hist_window(const rt_hist *h)
{
    return h->v + h->at;
}

static inline void rt_hist_push(rt_hist *h, double x)
{
    const unsigned at = (h->at - 1u) & (RT_MAX_POLY - 1u);
    h->v[at] = x;
    h->v[at + RT_MAX_POLY] = x;
    h->at = at;
}

/* Every value x, as if x had always been pushed. */
static inline void rt_hist_fill(rt_hist *h, double x)
{
    int i;
    for (i = 0; i < 2 * RT_MAX_POLY; ++i) {
        h->v[i] = x;
    }
    h->at = 0u;
}

int rt_all_finite(const double *w, size_t n);

#endif
