/*
 * link.c - see link.h and docs/protocol.md.  No allocation, no system calls, C99.
 */
#include "link.h"

#include <string.h>

/* ---- CRC-16/CCITT-FALSE ------------------------------------------------------------------ */

uint16_t link_crc16_update(uint16_t crc, uint8_t byte)
{
    int i;
    crc = (uint16_t)(crc ^ ((uint16_t)byte << 8));
    for (i = 0; i < 8; i++) {
        if (crc & 0x8000u) {
            crc = (uint16_t)((crc << 1) ^ 0x1021u);
        } else {
            crc = (uint16_t)(crc << 1);
        }
    }
    return crc;
}

uint16_t link_crc16(const uint8_t *data, size_t n)
{
    uint16_t crc = 0xFFFFu;
    size_t i;
    for (i = 0; i < n; i++) {
        crc = link_crc16_update(crc, data[i]);
    }
    return crc;
}

/* ---- frames ------------------------------------------------------------------------------ */

int link_kind_length_ok(uint8_t kind, unsigned frame_len)
{
    if (frame_len < LINK_MIN_FRAME || frame_len > LINK_MAX_FRAME) {
        return 0;
    }
    switch (kind) {
    case LINK_KIND_ACK:
    case LINK_KIND_NAK:
        return frame_len == LINK_OVERHEAD;
    case LINK_KIND_RST:
    case LINK_KIND_RST_ACK:
        return frame_len == LINK_OVERHEAD + LINK_RST_PAYLOAD;
    case LINK_KIND_DATA:
    case LINK_KIND_DGRAM:
        return frame_len > LINK_OVERHEAD;
    default:
        return 0;
    }
}

size_t link_frame_encode(uint8_t *out, size_t cap, uint8_t kind, uint8_t seq, uint8_t ack,
                         const uint8_t *payload, size_t payload_len)
{
    size_t len = payload_len + LINK_OVERHEAD;
    uint16_t crc;
    if (payload_len > LINK_MAX_PAYLOAD || len > cap || !link_kind_length_ok(kind, (unsigned)len)) {
        return 0;
    }
    out[0] = (uint8_t)len;
    out[1] = seq;
    out[2] = ack;
    out[3] = kind;
    if (payload_len > 0) {
        memcpy(out + 4, payload, payload_len);
    }
    crc = link_crc16(out, len - 3);
    out[len - 3] = (uint8_t)(crc >> 8);
    out[len - 2] = (uint8_t)(crc & 0xFFu);
    out[len - 1] = (uint8_t)LINK_SYNC;
    return len;
}

/* ---- decoder ----------------------------------------------------------------------------- */

void link_decoder_init(link_decoder_t *d)
{
    memset(d, 0, sizeof *d);
}

void link_decoder_reset_partial(link_decoder_t *d)
{
    /* The partial frame is given up like a rejected one: frames that arrived inside it are
     * still found by the resynchronisation at the next feed. */
    if (d->fill > 0) {
        d->stats.gap_resets++;
        d->flushing = 1;
    }
}

static void dec_drop(link_decoder_t *d, size_t k)
{
    if (k >= d->fill) {
        d->fill = 0;
        return;
    }
    memmove(d->buf, d->buf + k, d->fill - k);
    d->fill = (uint16_t)(d->fill - k);
}

/* Examine the buffer.  Returns 1 with a frame moved to d->frame, 0 when more bytes are needed
 * (then fill == 0 or fill < buf[0] <= 255, so one more byte always fits). */
static int dec_step(link_decoder_t *d, link_frame_t *out)
{
    for (;;) {
        unsigned len;
        uint16_t crc;
        if (d->hunting) {
            size_t i = 0;
            while (i < d->fill && d->buf[i] != LINK_SYNC) {
                i++;
            }
            if (i == d->fill) {
                d->stats.discarded_bytes += d->fill;
                d->fill = 0;
                d->flushing = 0;
                return 0;
            }
            d->stats.discarded_bytes += (uint32_t)(i + 1);
            dec_drop(d, i + 1);
            d->hunting = 0;
        }
        if (d->fill == 0) {
            d->flushing = 0;
            return 0;
        }
        len = d->buf[0];
        if (len < LINK_MIN_FRAME) {
            d->stats.header_errors++;
            goto reject;
        }
        if (d->fill >= 4 && !link_kind_length_ok(d->buf[3], len)) {
            d->stats.header_errors++;
            goto reject;
        }
        if (d->fill < len) {
            if (!d->flushing) {
                return 0;
            }
            goto reject;  /* no frame spans a gap: this one is dead */
        }
        if (d->buf[len - 1] != LINK_SYNC) {
            d->stats.trailer_errors++;
            goto reject;
        }
        crc = link_crc16(d->buf, len - 3);
        if (crc != (uint16_t)(((unsigned)d->buf[len - 3] << 8) | d->buf[len - 2])) {
            d->stats.crc_errors++;
            goto reject;
        }
        memcpy(d->frame, d->buf, len);
        dec_drop(d, len);
        d->stats.frames++;
        out->kind = d->frame[3];
        out->seq = d->frame[1];
        out->ack = d->frame[2];
        out->payload_len = (uint8_t)(len - LINK_OVERHEAD);
        out->payload = d->frame + 4;
        return 1;
    reject:
        /* The first byte was not the start of a frame.  The next candidate is the byte after
         * the first sync byte at or behind it (the first byte itself may be that sync byte),
         * searched in what is already buffered. */
        d->hunting = 1;
    }
}

int link_decoder_feed(link_decoder_t *d, const uint8_t *data, size_t n, size_t *consumed,
                      link_frame_t *out)
{
    size_t i = 0;
    if (dec_step(d, out)) {
        *consumed = 0;
        return 1;
    }
    while (i < n) {
        d->buf[d->fill++] = data[i++];
        if (dec_step(d, out)) {
            *consumed = i;
            return 1;
        }
    }
    *consumed = n;
    return 0;
}

/* ---- little-endian fields ---------------------------------------------------------------- */

void link_put_u16(uint8_t *p, uint16_t v)
{
    p[0] = (uint8_t)(v & 0xFFu);
    p[1] = (uint8_t)(v >> 8);
}

void link_put_u32(uint8_t *p, uint32_t v)
{
    p[0] = (uint8_t)(v & 0xFFu);
    p[1] = (uint8_t)((v >> 8) & 0xFFu);
    p[2] = (uint8_t)((v >> 16) & 0xFFu);
    p[3] = (uint8_t)(v >> 24);
}

void link_put_f32(uint8_t *p, float v)
{
    uint32_t u;
    memcpy(&u, &v, sizeof u);
    link_put_u32(p, u);
}

uint16_t link_get_u16(const uint8_t *p)
{
    return (uint16_t)(p[0] | ((unsigned)p[1] << 8));
}

uint32_t link_get_u32(const uint8_t *p)
{
    return (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) | ((uint32_t)p[3] << 24);
}

float link_get_f32(const uint8_t *p)
{
    uint32_t u = link_get_u32(p);
    float v;
    memcpy(&v, &u, sizeof v);
    return v;
}

void link_put_f64(uint8_t *p, double v)
{
    uint64_t u;
    memcpy(&u, &v, sizeof u);
    link_put_u32(p, (uint32_t)u);
    link_put_u32(p + 4, (uint32_t)(u >> 32));
}

double link_get_f64(const uint8_t *p)
{
    uint64_t u = (uint64_t)link_get_u32(p) | (uint64_t)link_get_u32(p + 4) << 32;
    double v;
    memcpy(&v, &u, sizeof v);
    return v;
}

/* ---- link state machine ------------------------------------------------------------------ */

void link_params_default(link_params_t *p)
{
    p->rto_initial_ms = 100u;
    p->rto_min_ms = 20u;
    p->rto_max_ms = 1000u;
    p->keepalive_ms = 100u;
    p->interbyte_gap_ms = 50u;
    p->window = (uint8_t)LINK_WINDOW;
}

static uint32_t clamp_u32(uint32_t v, uint32_t lo, uint32_t hi)
{
    return v < lo ? lo : (v > hi ? hi : v);
}

static void session_reset(link_t *l, uint32_t nonce, uint32_t now_ms)
{
    memset(l->tx, 0, sizeof l->tx);
    memset(l->rx_have, 0, sizeof l->rx_have);
    l->tx_next = 0;
    l->tx_una = 0;
    l->rx_expected = 0;
    l->timer_armed = 0;
    l->ack_due = 0;
    l->nak_due = 0;
    l->dgram_count = 0;
    l->dgram_head = 0;
    l->rto_ms = l->p.rto_initial_ms;
    l->have_rtt = 0;
    l->srtt_ms_x8 = 0;
    l->rttvar_ms_x4 = 0;
    l->nonce = nonce;
    l->state = LINK_UP;
    l->rst_due = 0;
    l->last_rx_ms = now_ms;
    l->stats.sessions++;
}

void link_init(link_t *l, const link_params_t *p, uint32_t now_ms)
{
    memset(l, 0, sizeof *l);
    l->p = *p;
    if (l->p.window < 1u) {
        l->p.window = 1u;
    }
    if (l->p.window > LINK_WINDOW) {
        l->p.window = (uint8_t)LINK_WINDOW;
    }
    if (l->p.rto_min_ms < 1u) {
        l->p.rto_min_ms = 1u;
    }
    if (l->p.rto_max_ms < l->p.rto_min_ms) {
        l->p.rto_max_ms = l->p.rto_min_ms;
    }
    l->p.rto_initial_ms = clamp_u32(l->p.rto_initial_ms, l->p.rto_min_ms, l->p.rto_max_ms);
    link_decoder_init(&l->dec);
    l->state = LINK_DOWN;
    l->rto_ms = l->p.rto_initial_ms;
    l->last_rx_ms = now_ms;
    l->last_rx_byte_ms = now_ms;
    l->last_tx_ms = now_ms;
}

void link_connect(link_t *l, uint32_t nonce, uint32_t now_ms)
{
    l->state = LINK_CONNECTING;
    l->nonce = nonce;
    l->rst_due = 1;
    l->rst_rto_ms = l->p.rto_initial_ms;
    l->rst_sent_ms = now_ms;
}

unsigned link_tx_in_flight(const link_t *l)
{
    return (unsigned)(uint8_t)(l->tx_next - l->tx_una);
}

unsigned link_tx_space(const link_t *l)
{
    unsigned used = link_tx_in_flight(l);
    if (l->state != LINK_UP || used >= l->p.window) {
        return 0;
    }
    return l->p.window - used;
}

int link_send(link_t *l, const uint8_t *msg, size_t n, uint32_t now_ms)
{
    link_tx_slot_t *s;
    (void)now_ms;
    if (n == 0 || n > LINK_MAX_PAYLOAD) {
        return LINK_ERR_SIZE;
    }
    if (l->state != LINK_UP) {
        return LINK_ERR_DOWN;
    }
    if (link_tx_space(l) == 0) {
        return LINK_ERR_FULL;
    }
    s = &l->tx[l->tx_next % LINK_WINDOW];
    memcpy(s->payload, msg, n);
    s->len = (uint8_t)n;
    s->state = 1;
    s->retransmits = 0;
    s->fast_done = 0;
    s->resend = 0;
    l->tx_next++;
    return LINK_OK;
}

int link_send_dgram(link_t *l, const uint8_t *msg, size_t n)
{
    unsigned slot;
    if (n == 0 || n > LINK_MAX_PAYLOAD) {
        return LINK_ERR_SIZE;
    }
    if (l->state != LINK_UP) {
        return LINK_ERR_DOWN;
    }
    if (l->dgram_count >= LINK_DGRAM_QUEUE) {
        l->stats.tx_dgram_dropped++;
        return LINK_ERR_FULL;
    }
    slot = (l->dgram_head + l->dgram_count) % LINK_DGRAM_QUEUE;
    memcpy(l->dgram[slot], msg, n);
    l->dgram_len[slot] = (uint8_t)n;
    l->dgram_count++;
    return LINK_OK;
}

static void rto_from_estimate(link_t *l)
{
    uint32_t rto = l->srtt_ms_x8 / 8u + (l->rttvar_ms_x4 > 1u ? l->rttvar_ms_x4 : 1u);
    l->rto_ms = clamp_u32(rto, l->p.rto_min_ms, l->p.rto_max_ms);
}

static void rtt_sample(link_t *l, uint32_t r_ms)
{
    /* RFC 6298 with the usual fixed-point scaling (srtt * 8, rttvar * 4). */
    if (!l->have_rtt) {
        l->srtt_ms_x8 = r_ms * 8u;
        l->rttvar_ms_x4 = r_ms * 2u;
        l->have_rtt = 1;
    } else {
        uint32_t srtt = l->srtt_ms_x8 / 8u;
        uint32_t err = r_ms > srtt ? r_ms - srtt : srtt - r_ms;
        l->rttvar_ms_x4 = l->rttvar_ms_x4 - l->rttvar_ms_x4 / 4u + err;
        l->srtt_ms_x8 = l->srtt_ms_x8 - l->srtt_ms_x8 / 8u + r_ms;
    }
    rto_from_estimate(l);
}

static void handle_ack(link_t *l, uint8_t ack, uint32_t now_ms)
{
    unsigned out = link_tx_in_flight(l);
    unsigned k = (unsigned)(uint8_t)(ack - l->tx_una);
    unsigned i;
    link_tx_slot_t *last;
    if (k == 0 || k > out) {
        return;  /* nothing new, or an acknowledgement of frames never sent */
    }
    last = &l->tx[(uint8_t)(ack - 1u) % LINK_WINDOW];
    if (last->state != 2) {
        return;  /* acknowledges a frame still queued: not from this session */
    }
    /* Karn: only frames sent once give a round-trip sample. */
    if (last->retransmits == 0) {
        rtt_sample(l, now_ms - last->sent_ms);
    } else if (l->have_rtt) {
        rto_from_estimate(l);  /* new data got through: undo the backoff */
    }
    for (i = 0; i < k; i++) {
        l->tx[(uint8_t)(l->tx_una + i) % LINK_WINDOW].state = 0;
    }
    l->tx_una = ack;
    if (l->tx_una != l->tx_next && l->tx[l->tx_una % LINK_WINDOW].state == 2) {
        l->timer_armed = 1;
        l->timer_start_ms = now_ms;
    } else {
        l->timer_armed = 0;
    }
}

static int rx_buffered_beyond(const link_t *l)
{
    unsigned i;
    for (i = 0; i < LINK_WINDOW; i++) {
        if (l->rx_have[i]) {
            return 1;
        }
    }
    return 0;
}

int link_input(link_t *l, const uint8_t *data, size_t n, uint32_t now_ms, size_t *consumed,
               link_event_t *ev)
{
    size_t off = 0;
    ev->type = LINK_EV_NONE;
    ev->len = 0;
    ev->payload = 0;
    ev->nonce = 0;
    /* Frames buffered ahead of a gap that has since been filled come out first, in order. */
    if (l->state == LINK_UP) {
        unsigned slot = l->rx_expected % LINK_WINDOW;
        if (l->rx_have[slot] && l->rx_seq[slot] == l->rx_expected) {
            l->rx_have[slot] = 0;
            l->rx_expected++;
            l->stats.rx_data++;
            l->ack_due = 1;
            if (!l->rx_have[l->rx_expected % LINK_WINDOW] && rx_buffered_beyond(l)) {
                l->nak_due = 1;
            }
            ev->type = LINK_EV_DATA;
            ev->len = l->rx_len[slot];
            ev->payload = l->rx_payload[slot];
            *consumed = 0;
            return 1;
        }
    }
    if (n > 0) {
        if (l->p.interbyte_gap_ms > 0u && l->dec.fill > 0u && l->idle_noted
            && (uint32_t)(now_ms - l->idle_since_ms) > l->p.interbyte_gap_ms) {
            link_decoder_reset_partial(&l->dec);
        }
        l->idle_noted = 0u;
        l->last_rx_byte_ms = now_ms;
    }
    for (;;) {
        link_frame_t f;
        size_t used = 0;
        int got = link_decoder_feed(&l->dec, data + off, n - off, &used, &f);
        off += used;
        if (!got) {
            break;
        }
        if (f.kind == LINK_KIND_RST) {
            uint32_t nonce = link_get_u32(f.payload);
            l->last_rx_ms = now_ms;
            l->rst_ack_due = 1;
            if (l->state == LINK_UP && nonce == l->nonce) {
                continue;  /* a repeated RST of this session: answer again, keep the session */
            }
            session_reset(l, nonce, now_ms);
            ev->type = LINK_EV_RESET;
            ev->nonce = nonce;
            *consumed = off;
            return 1;
        }
        if (f.kind == LINK_KIND_RST_ACK) {
            uint32_t nonce = link_get_u32(f.payload);
            l->last_rx_ms = now_ms;
            if (l->state == LINK_CONNECTING && nonce == l->nonce) {
                session_reset(l, nonce, now_ms);
                ev->type = LINK_EV_CONNECTED;
                ev->nonce = nonce;
                *consumed = off;
                return 1;
            }
            continue;
        }
        if (l->state != LINK_UP) {
            l->stats.rx_not_up++;
            continue;
        }
        l->last_rx_ms = now_ms;
        handle_ack(l, f.ack, now_ms);
        if (f.kind == LINK_KIND_NAK) {
            l->stats.rx_naks++;
            if (f.ack != l->tx_next) {
                link_tx_slot_t *s = &l->tx[f.ack % LINK_WINDOW];
                if (f.ack == l->tx_una && s->state == 2 && !s->fast_done) {
                    s->fast_done = 1;
                    s->resend = 1;
                    l->stats.tx_fast_retransmits++;
                }
            }
        } else if (f.kind == LINK_KIND_DATA) {
            unsigned d = (unsigned)(uint8_t)(f.seq - l->rx_expected);
            if (d == 0) {
                l->rx_expected++;
                l->stats.rx_data++;
                l->ack_due = 1;
                if (!l->rx_have[l->rx_expected % LINK_WINDOW] && rx_buffered_beyond(l)) {
                    l->nak_due = 1;
                }
                ev->type = LINK_EV_DATA;
                ev->len = f.payload_len;
                ev->payload = f.payload;
                *consumed = off;
                return 1;
            }
            if (d < LINK_WINDOW) {
                unsigned slot = f.seq % LINK_WINDOW;
                if (l->rx_have[slot] && l->rx_seq[slot] == f.seq) {
                    l->stats.rx_duplicates++;
                } else {
                    l->rx_have[slot] = 1;
                    l->rx_seq[slot] = f.seq;
                    l->rx_len[slot] = f.payload_len;
                    memcpy(l->rx_payload[slot], f.payload, f.payload_len);
                    l->stats.rx_out_of_order++;
                }
                l->nak_due = 1;
            } else if ((unsigned)(uint8_t)(l->rx_expected - f.seq) <= LINK_WINDOW) {
                l->stats.rx_duplicates++;  /* delivered before; its ACK was lost */
                l->ack_due = 1;
            } else {
                l->stats.rx_out_of_window++;
                l->ack_due = 1;
            }
        } else if (f.kind == LINK_KIND_DGRAM) {
            ev->type = LINK_EV_DGRAM;
            ev->len = f.payload_len;
            ev->payload = f.payload;
            *consumed = off;
            return 1;
        }
    }
    *consumed = n;
    return 0;
}

static int emit(link_t *l, uint8_t *out, size_t cap, size_t *written, uint8_t kind, uint8_t seq,
                const uint8_t *payload, size_t n, uint32_t now_ms)
{
    /* RST and RST_ACK belong to no session yet: their SEQ and ACK are 0. */
    uint8_t ack = (kind == LINK_KIND_RST || kind == LINK_KIND_RST_ACK) ? 0u : l->rx_expected;
    size_t k = link_frame_encode(out + *written, cap - *written, kind, seq, ack, payload, n);
    if (k == 0) {
        return 0;
    }
    *written += k;
    l->last_tx_ms = now_ms;
    l->stats.tx_frames++;
    return 1;
}

size_t link_output(link_t *l, uint8_t *out, size_t cap, uint32_t now_ms)
{
    size_t w = 0;
    unsigned i, n;
    uint8_t nonce[LINK_RST_PAYLOAD];
    int sent_ack = 0;

    if (l->rst_ack_due) {
        link_put_u32(nonce, l->nonce);
        if (!emit(l, out, cap, &w, LINK_KIND_RST_ACK, 0, nonce, sizeof nonce, now_ms)) {
            return w;
        }
        l->rst_ack_due = 0;
    }
    if (l->state == LINK_CONNECTING) {
        int timed_out = (uint32_t)(now_ms - l->rst_sent_ms) >= l->rst_rto_ms;
        if (l->rst_due || timed_out) {
            link_put_u32(nonce, l->nonce);
            if (emit(l, out, cap, &w, LINK_KIND_RST, 0, nonce, sizeof nonce, now_ms)) {
                if (timed_out && !l->rst_due) {
                    l->rst_rto_ms = l->rst_rto_ms * 2u > l->p.rto_max_ms ? l->p.rto_max_ms
                                                                         : l->rst_rto_ms * 2u;
                }
                l->rst_due = 0;
                l->rst_sent_ms = now_ms;
            }
        }
        return w;
    }
    if (l->state != LINK_UP) {
        return w;
    }

    n = link_tx_in_flight(l);
    /* Retransmit timer expired: resend every frame in flight (the receiver keeps those it
     * already has), then back off. */
    if (l->timer_armed && (uint32_t)(now_ms - l->timer_start_ms) >= l->rto_ms) {
        for (i = 0; i < n; i++) {
            link_tx_slot_t *s = &l->tx[(uint8_t)(l->tx_una + i) % LINK_WINDOW];
            if (s->state != 2) {
                break;
            }
            s->resend = 1;
        }
        l->stats.tx_timeouts++;
        l->rto_ms = l->rto_ms * 2u > l->p.rto_max_ms ? l->p.rto_max_ms : l->rto_ms * 2u;
        l->timer_start_ms = now_ms;
    }
    for (i = 0; i < n; i++) {
        uint8_t seq = (uint8_t)(l->tx_una + i);
        link_tx_slot_t *s = &l->tx[seq % LINK_WINDOW];
        if (s->state == 2 && s->resend) {
            if (!emit(l, out, cap, &w, LINK_KIND_DATA, seq, s->payload, s->len, now_ms)) {
                return w;
            }
            s->resend = 0;
            s->retransmits++;
            s->sent_ms = now_ms;
            l->stats.tx_retransmits++;
            sent_ack = 1;
        } else if (s->state == 1) {
            if (!emit(l, out, cap, &w, LINK_KIND_DATA, seq, s->payload, s->len, now_ms)) {
                return w;
            }
            s->state = 2;
            s->sent_ms = now_ms;
            s->first_sent_ms = now_ms;
            l->stats.tx_data++;
            if (!l->timer_armed) {
                l->timer_armed = 1;
                l->timer_start_ms = now_ms;
            }
            sent_ack = 1;
        }
    }
    while (l->dgram_count > 0) {
        if (!emit(l, out, cap, &w, LINK_KIND_DGRAM, 0, l->dgram[l->dgram_head],
                  l->dgram_len[l->dgram_head], now_ms)) {
            return w;
        }
        l->dgram_head = (uint8_t)((l->dgram_head + 1u) % LINK_DGRAM_QUEUE);
        l->dgram_count--;
        sent_ack = 1;
    }
    if (sent_ack) {
        l->ack_due = 0;  /* every frame carries the cumulative ACK */
    }
    if (l->nak_due) {
        if (!emit(l, out, cap, &w, LINK_KIND_NAK, 0, 0, 0, now_ms)) {
            return w;
        }
        l->nak_due = 0;
        l->ack_due = 0;
    }
    if (l->ack_due
        || (l->p.keepalive_ms > 0u && (uint32_t)(now_ms - l->last_tx_ms) >= l->p.keepalive_ms)) {
        if (emit(l, out, cap, &w, LINK_KIND_ACK, 0, 0, 0, now_ms)) {
            l->ack_due = 0;
        }
    }
    return w;
}

void link_note_idle(link_t *l, uint32_t now_ms)
{
    if (!l->idle_noted) {
        l->idle_noted = 1u;
        l->idle_since_ms = now_ms;
    }
}

uint32_t link_rx_silence_ms(const link_t *l, uint32_t now_ms)
{
    return now_ms - l->last_rx_ms;
}

uint32_t link_unacked_age_ms(const link_t *l, uint32_t now_ms)
{
    const link_tx_slot_t *s;
    if (l->tx_una == l->tx_next) {
        return 0;
    }
    s = &l->tx[l->tx_una % LINK_WINDOW];
    if (s->state != 2) {
        return 0;
    }
    return now_ms - s->first_sent_ms;
}

uint32_t link_rto_ms(const link_t *l)
{
    return l->rto_ms;
}
