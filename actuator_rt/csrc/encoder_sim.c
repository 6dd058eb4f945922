/* A simulated quadrature spindle encoder (see encoder_sim.h). */
#include "encoder_sim.h"

#include <math.h>

#include "rt_types.h"

/* The pulse of revolution k: 0 when dropped, else 1 with the count it latches. */
static int enc_pulse(const pt_encoder_spec *s, int64_t k, uint32_t *latch)
{
    int64_t shift = 0;
    size_t i;
    for (i = 0u; i < s->n_drop; ++i) {
        if (s->drop_revs[i] == k) {
            return 0;
        }
    }
    for (i = 0u; i < s->n_shift; ++i) {
        if (s->shift_revs[i] == k) {
            shift = s->shift_counts[i];
        }
    }
    *latch = (uint32_t)(uint64_t)(k * s->cpr + shift + s->count_offset);
    return 1;
}

/* The count at a cell, modulo 2^32. */
static uint32_t enc_count(const pt_encoder_spec *s, int64_t cell)
{
    return (uint32_t)(uint64_t)(cell + s->count_offset);
}

/* The encoder moved to cell: the index marks crossed since the last cell, then the count. */
static uint32_t enc_to_cell(pt_encoder *e, const pt_encoder_spec *s, int64_t cell)
{
    if (e->have_cell && cell != e->cell && !s->drop_all) {
        const int up = cell > e->cell;
        const int64_t lo = up ? e->cell : cell, hi = up ? cell : e->cell;
        /* index k is passed when the boundary at cell k cpr is crossed: lo < k cpr <= hi */
        const int64_t k_first = rt_floor_div(lo, s->cpr) + 1, k_last = rt_floor_div(hi, s->cpr);
        int64_t k;
        for (k = up ? k_first : k_last; up ? k <= k_last : k >= k_first; k += up ? 1 : -1) {
            e->serial += (uint32_t)enc_pulse(s, k, &e->latch);
        }
    }
    e->cell = cell;
    e->have_cell = 1;
    return enc_count(s, cell);
}

static int64_t enc_cell(const pt_encoder_spec *s, double angle_rev)
{
    return (int64_t)floor(angle_rev * (double)s->cpr);
}

uint32_t pt_encoder_sample(pt_encoder *e, const pt_encoder_spec *s, double angle_rev)
{
    return enc_to_cell(e, s, enc_cell(s, angle_rev));
}

void pt_encoder_run(pt_encoder *e, const pt_encoder_spec *s, const double *angle_rev, size_t n,
                    uint32_t *count, uint32_t *latch, uint32_t *serial)
{
    /* the revolution [rev_lo, rev_lo + cpr) of the last cell: a cell inside it has crossed no
     * index mark (lo < k cpr <= hi has no k when lo and hi are both in it), so the crossings'
     * divisions are skipped there */
    int64_t rev_lo = e->have_cell ? rt_floor_div(e->cell, s->cpr) * s->cpr : 0;
    size_t k;
    for (k = 0u; k < n; ++k) {
        const int64_t cell = enc_cell(s, angle_rev[k]);
        const int inside = e->have_cell && cell >= rev_lo && cell - rev_lo < s->cpr;
        if (inside) {
            e->cell = cell;
            count[k] = enc_count(s, cell);
        } else {
            count[k] = enc_to_cell(e, s, cell);
            rev_lo = rt_floor_div(cell, s->cpr) * s->cpr;
        }
        latch[k] = e->latch;
        serial[k] = e->serial;
    }
}
