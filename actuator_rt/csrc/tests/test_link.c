/*
 * test_link.c - standalone tests of the link codec (link.c): CRC vector, frame layout,
 * resynchronisation, and two link state machines exchanging messages over a simulated channel
 * that drops, corrupts, duplicates, reorders and stalls, with an injected clock.
 * Returns non-zero on the first failed check.
 */
#include "../link.h"

#include <stdio.h>
#include <string.h>

static int failures = 0;

#define CHECK(cond)                                                                   \
    do {                                                                              \
        if (!(cond)) {                                                                \
            fprintf(stderr, "%s:%d: check failed: %s\n", __FILE__, __LINE__, #cond); \
            failures++;                                                               \
        }                                                                             \
    } while (0)

static uint32_t rng_state = 12345u;

static uint32_t rnd(void)
{
    /* xorshift32: deterministic, so a failure can be replayed */
    rng_state ^= rng_state << 13;
    rng_state ^= rng_state >> 17;
    rng_state ^= rng_state << 5;
    return rng_state;
}

static void test_crc(void)
{
    const uint8_t v[] = "123456789";
    CHECK(link_crc16(v, 9) == 0x29B1u);
    CHECK(link_crc16(v, 0) == 0xFFFFu);
}

static void test_encode_layout(void)
{
    uint8_t out[LINK_MAX_FRAME];
    uint8_t big[LINK_MAX_PAYLOAD + 1];
    const uint8_t msg[1] = {0x23};
    size_t n = link_frame_encode(out, sizeof out, LINK_KIND_DATA, 3, 1, msg, 1);
    const uint8_t want[] = {0x08, 0x03, 0x01, 0x11, 0x23, 0x9B, 0x8E, 0x7E};
    CHECK(n == sizeof want);
    CHECK(memcmp(out, want, sizeof want) == 0);
    memset(big, 0xAB, sizeof big);
    CHECK(link_frame_encode(out, sizeof out, LINK_KIND_DATA, 0, 0, big, LINK_MAX_PAYLOAD) == 255u);
    CHECK(link_frame_encode(out, sizeof out, LINK_KIND_DATA, 0, 0, big, LINK_MAX_PAYLOAD + 1) == 0);
    CHECK(link_frame_encode(out, sizeof out, LINK_KIND_DATA, 0, 0, big, 0) == 0);
    CHECK(link_frame_encode(out, sizeof out, LINK_KIND_ACK, 0, 0, big, 1) == 0);
    CHECK(link_frame_encode(out, sizeof out, LINK_KIND_RST, 0, 0, big, 3) == 0);
    CHECK(link_frame_encode(out, sizeof out, 0x42u, 0, 0, big, 1) == 0);
    CHECK(link_frame_encode(out, 7, LINK_KIND_DATA, 0, 0, big, 1) == 0);
}

/* Feed a stream one byte at a time; collect the first payload byte of every frame. */
static size_t decode_all(const uint8_t *s, size_t n, uint8_t *firsts, size_t cap,
                         link_decoder_stats_t *stats)
{
    link_decoder_t d;
    size_t i, count = 0;
    link_decoder_init(&d);
    for (i = 0; i < n; i++) {
        size_t used;
        link_frame_t f;
        size_t pos = 0;
        while (link_decoder_feed(&d, s + i + pos, 1 - pos, &used, &f)) {
            pos += used;
            if (count < cap) {
                firsts[count] = f.payload_len ? f.payload[0] : 0xFFu;
            }
            count++;
        }
    }
    /* the line goes quiet: the partial frame at the end is given up */
    link_decoder_reset_partial(&d);
    {
        size_t used;
        link_frame_t f;
        while (link_decoder_feed(&d, 0, 0, &used, &f)) {
            if (count < cap) {
                firsts[count] = f.payload_len ? f.payload[0] : 0xFFu;
            }
            count++;
        }
    }
    *stats = d.stats;
    return count;
}

static void test_resync(void)
{
    uint8_t stream[2048];
    uint8_t firsts[32];
    uint8_t payload[200];
    size_t n = 0, k, got;
    link_decoder_stats_t st;
    unsigned i;
    /* Payloads full of sync bytes, a corrupt frame, garbage, a truncated frame. */
    memset(payload, LINK_SYNC, sizeof payload);
    payload[0] = 1;
    n += link_frame_encode(stream + n, sizeof stream - n, LINK_KIND_DATA, 0, 0, payload, 150);
    payload[0] = 2;
    k = link_frame_encode(stream + n, sizeof stream - n, LINK_KIND_DATA, 1, 0, payload, 100);
    stream[n + 50] ^= 0x04u;  /* one flipped bit: CRC error */
    n += k;
    payload[0] = 3;
    n += link_frame_encode(stream + n, sizeof stream - n, LINK_KIND_DATA, 2, 0, payload, 20);
    for (i = 0; i < 13; i++) {
        stream[n++] = (uint8_t)(rnd() & 0xFFu);
    }
    stream[n++] = LINK_SYNC;
    payload[0] = 4;
    k = link_frame_encode(stream + n, sizeof stream - n, LINK_KIND_DATA, 3, 0, payload, 60);
    n += k / 2;  /* truncated: the next frame is read as its tail, then found again */
    payload[0] = 5;
    n += link_frame_encode(stream + n, sizeof stream - n, LINK_KIND_DGRAM, 0, 0, payload, 10);
    payload[0] = 6;
    n += link_frame_encode(stream + n, sizeof stream - n, LINK_KIND_DATA, 4, 0, payload, 5);
    got = decode_all(stream, n, firsts, sizeof firsts, &st);
    CHECK(got == 4);
    CHECK(firsts[0] == 1);
    CHECK(firsts[1] == 3);
    CHECK(firsts[2] == 5);
    CHECK(firsts[3] == 6);
    CHECK(st.gap_resets == 1u);
    CHECK(st.frames == got);
    CHECK(st.crc_errors + st.header_errors + st.trailer_errors >= 2);
    for (i = 0; i < got; i++) {
        CHECK(firsts[i] != 2 && firsts[i] != 4);  /* damaged frames never come out */
    }
}

/* Random bytes: nothing may crash, and anything accepted must satisfy the frame rules. */
static void test_random_bytes(void)
{
    static uint8_t s[1u << 16];
    link_decoder_t d;
    size_t i, off = 0;
    link_frame_t f;
    size_t used;
    for (i = 0; i < sizeof s; i++) {
        s[i] = (uint8_t)(rnd() >> 7);
    }
    link_decoder_init(&d);
    while (link_decoder_feed(&d, s + off, sizeof s - off, &used, &f) || off + used < sizeof s) {
        off += used;
        CHECK(link_kind_length_ok(f.kind, (unsigned)f.payload_len + LINK_OVERHEAD));
    }
    CHECK(d.stats.discarded_bytes > 0);
}

/* ---- two links over a faulty channel ---------------------------------------------------- */

#define CH_MAX 64
typedef struct {
    uint8_t bytes[CH_MAX][LINK_MAX_FRAME * 4];
    size_t len[CH_MAX];
    uint32_t due_ms[CH_MAX];
    unsigned count;
} channel_t;

typedef struct {
    unsigned drop_pct, corrupt_pct, dup_pct, delay_max_ms;
    uint32_t stall_from_ms, stall_to_ms;  /* nothing delivered in [from, to) */
} faults_t;

static void ch_push(channel_t *c, const uint8_t *b, size_t n, uint32_t now, const faults_t *fl)
{
    unsigned copies = 1, k;
    if (n == 0) {
        return;
    }
    if (rnd() % 100u < fl->drop_pct) {
        return;
    }
    if (rnd() % 100u < fl->dup_pct) {
        copies = 2;
    }
    for (k = 0; k < copies && c->count < CH_MAX; k++) {
        memcpy(c->bytes[c->count], b, n);
        if (rnd() % 100u < fl->corrupt_pct) {
            c->bytes[c->count][rnd() % n] ^= (uint8_t)(1u << (rnd() % 8u));
        }
        c->len[c->count] = n;
        /* a random delay also reorders bursts */
        c->due_ms[c->count] = now + (fl->delay_max_ms ? rnd() % fl->delay_max_ms : 0u);
        c->count++;
    }
}

/* Deliver every due burst into `to`; hand delivered DATA to the checker. */
typedef struct {
    uint32_t next_expected;  /* next message number the receiver must see */
    unsigned errors;
    unsigned events_reset, events_connected;
} sink_t;

static void ch_deliver(channel_t *c, link_t *to, uint32_t now, const faults_t *fl, sink_t *sink)
{
    unsigned i = 0;
    if (now >= fl->stall_from_ms && now < fl->stall_to_ms) {
        return;
    }
    while (i < c->count) {
        if ((int32_t)(now - c->due_ms[i]) >= 0) {
            size_t off = 0, used;
            link_event_t ev;
            const uint8_t *p = c->bytes[i];
            size_t n = c->len[i];
            for (;;) {
                int got = link_input(to, p + off, n - off, now, &used, &ev);
                off += used;
                if (!got) {
                    break;
                }
                if (ev.type == LINK_EV_DATA) {
                    uint32_t num = link_get_u32(ev.payload);
                    if (num != sink->next_expected || ev.len != 4u + (num % 200u)) {
                        sink->errors++;
                    }
                    sink->next_expected = num + 1u;
                } else if (ev.type == LINK_EV_RESET) {
                    sink->events_reset++;
                } else if (ev.type == LINK_EV_CONNECTED) {
                    sink->events_connected++;
                }
            }
            c->count--;
            memmove(&c->bytes[i], &c->bytes[i + 1], (c->count - i) * sizeof c->bytes[0]);
            memmove(&c->len[i], &c->len[i + 1], (c->count - i) * sizeof c->len[0]);
            memmove(&c->due_ms[i], &c->due_ms[i + 1], (c->count - i) * sizeof c->due_ms[0]);
        } else {
            i++;
        }
    }
}

static link_t host, daemon_side;
static channel_t h2d, d2h;

static unsigned run_transfer(const faults_t *fl, uint32_t messages, uint32_t max_ms,
                             sink_t *at_daemon, uint32_t *elapsed_ms)
{
    link_params_t p;
    uint32_t now = 1000u, sent = 0;
    sink_t at_host;
    uint8_t out[LINK_MAX_FRAME * 4];
    memset(&at_host, 0, sizeof at_host);
    memset(at_daemon, 0, sizeof *at_daemon);
    memset(&h2d, 0, sizeof h2d);
    memset(&d2h, 0, sizeof d2h);
    link_params_default(&p);
    link_init(&host, &p, now);
    link_init(&daemon_side, &p, now);
    link_connect(&host, 0xC0FFEEu, now);
    for (; now < 1000u + max_ms; now++) {
        uint8_t msg[LINK_MAX_PAYLOAD];
        size_t k;
        while (host.state == LINK_UP && sent < messages && link_tx_space(&host) > 0) {
            size_t len = 4u + (sent % 200u);
            memset(msg, (int)(sent & 0xFFu), len);
            link_put_u32(msg, sent);
            CHECK(link_send(&host, msg, len, now) == LINK_OK);
            sent++;
        }
        k = link_output(&host, out, sizeof out, now);
        ch_push(&h2d, out, k, now, fl);
        k = link_output(&daemon_side, out, sizeof out, now);
        ch_push(&d2h, out, k, now, fl);
        ch_deliver(&h2d, &daemon_side, now, fl, at_daemon);
        ch_deliver(&d2h, &host, now, fl, &at_host);
        if (sent == messages && link_tx_in_flight(&host) == 0 && at_daemon->next_expected == messages) {
            break;
        }
    }
    *elapsed_ms = now - 1000u;
    CHECK(at_host.events_connected == 1u);
    return at_daemon->next_expected;
}

static void test_clean_transfer(void)
{
    faults_t fl;
    sink_t s;
    uint32_t ms;
    memset(&fl, 0, sizeof fl);
    CHECK(run_transfer(&fl, 3000u, 60000u, &s, &ms) == 3000u);
    CHECK(s.errors == 0);
    CHECK(s.events_reset == 1u);
    CHECK(host.stats.tx_retransmits == 0u);
    CHECK(daemon_side.stats.rx_duplicates == 0u);
}

static void test_faulty_transfer(void)
{
    faults_t fl;
    sink_t s;
    uint32_t ms;
    fl.drop_pct = 10;
    fl.corrupt_pct = 10;
    fl.dup_pct = 10;
    fl.delay_max_ms = 5;
    fl.stall_from_ms = 3000u;
    fl.stall_to_ms = 4000u;  /* a 1 s stall in both directions */
    CHECK(run_transfer(&fl, 3000u, 600000u, &s, &ms) == 3000u);
    CHECK(s.errors == 0);  /* exactly once, in order */
    CHECK(host.stats.tx_retransmits > 0u);
    CHECK(host.stats.tx_fast_retransmits > 0u);
    CHECK(daemon_side.stats.rx_duplicates > 0u);
    CHECK(daemon_side.stats.rx_out_of_order > 0u);
    CHECK(daemon_side.dec.stats.crc_errors + daemon_side.dec.stats.header_errors
          + daemon_side.dec.stats.trailer_errors > 0u);
}

static void test_backoff_and_silence(void)
{
    link_params_t p;
    link_t a, b;
    uint8_t out[LINK_MAX_FRAME * 4], msg[4] = {1, 2, 3, 4};
    uint32_t now = 50u, t;
    uint32_t resend_times[16];
    unsigned nres = 0;
    size_t used;
    link_event_t ev;
    link_params_default(&p);
    p.keepalive_ms = 0;
    link_init(&a, &p, now);
    link_init(&b, &p, now);
    /* connect: RST repeated with a doubling interval while unanswered */
    link_connect(&a, 77u, now);
    for (t = now; t < now + 2000u; t++) {
        size_t k = link_output(&a, out, sizeof out, t);
        if (k > 0 && nres < 16u) {
            CHECK(out[3] == LINK_KIND_RST);
            resend_times[nres++] = t;
        }
    }
    CHECK(nres >= 4u);
    CHECK(resend_times[1] - resend_times[0] == 100u);
    CHECK(resend_times[2] - resend_times[1] == 200u);
    CHECK(resend_times[3] - resend_times[2] == 400u);
    now += 2000u;
    /* answer it */
    {
        size_t k = link_output(&a, out, sizeof out, now + 1000u);
        int got;
        CHECK(k == 11u);
        got = link_input(&b, out, k, now, &used, &ev);
        CHECK(got == 1 && ev.type == LINK_EV_RESET && ev.nonce == 77u);
        /* the same RST again (a duplicate) is answered but does not reset the session */
        got = link_input(&b, out, k, now, &used, &ev);
        CHECK(got == 0 && b.stats.sessions == 1u);
        k = link_output(&b, out, sizeof out, now);
        CHECK(k == 11u && out[3] == LINK_KIND_RST_ACK);
        got = link_input(&a, out, k, now, &used, &ev);
        CHECK(got == 1 && ev.type == LINK_EV_CONNECTED && a.state == LINK_UP);
    }
    /* a DATA frame that is never acknowledged: retransmitted at 100, 200, 400, 800, 1000 ms */
    CHECK(link_send(&a, msg, sizeof msg, now) == LINK_OK);
    nres = 0;
    for (t = now; t < now + 4000u; t++) {
        size_t k = link_output(&a, out, sizeof out, t);
        if (k > 0 && nres < 16u) {
            resend_times[nres++] = t;
        }
    }
    CHECK(nres >= 6u);
    CHECK(resend_times[1] - resend_times[0] == 100u);
    CHECK(resend_times[2] - resend_times[1] == 200u);
    CHECK(resend_times[3] - resend_times[2] == 400u);
    CHECK(resend_times[4] - resend_times[3] == 800u);
    CHECK(resend_times[5] - resend_times[4] == 1000u);
    CHECK(link_unacked_age_ms(&a, now + 4000u) == 4000u);
    CHECK(link_rx_silence_ms(&a, now + 4000u) == 4000u);
    /* the peer's ACK ends it and restores the timeout */
    {
        uint8_t ackf[LINK_MAX_FRAME];
        size_t k = link_frame_encode(ackf, sizeof ackf, LINK_KIND_ACK, 0, 1, 0, 0);
        CHECK(link_input(&a, ackf, k, now + 4000u, &used, &ev) == 0);
        CHECK(link_tx_in_flight(&a) == 0u);
        CHECK(link_unacked_age_ms(&a, now + 4001u) == 0u);
        CHECK(link_rx_silence_ms(&a, now + 4001u) == 1u);
        /* an ACK for frames never sent is ignored */
        k = link_frame_encode(ackf, sizeof ackf, LINK_KIND_ACK, 0, 9, 0, 0);
        CHECK(link_input(&a, ackf, k, now + 4002u, &used, &ev) == 0);
        CHECK(a.tx_una == 1u);
    }
    /* window: only `window` messages may be in flight */
    for (t = 0; t < LINK_WINDOW; t++) {
        CHECK(link_send(&a, msg, sizeof msg, now) == LINK_OK);
    }
    CHECK(link_send(&a, msg, sizeof msg, now) == LINK_ERR_FULL);
    CHECK(link_send(&a, msg, 0, now) == LINK_ERR_SIZE);
    CHECK(link_send(&b, msg, sizeof msg, now) == LINK_OK);
}

static void test_data_before_session_ignored(void)
{
    link_params_t p;
    link_t d;
    uint8_t f[LINK_MAX_FRAME], one = 9;
    size_t used, k;
    link_event_t ev;
    link_params_default(&p);
    link_init(&d, &p, 0);
    k = link_frame_encode(f, sizeof f, LINK_KIND_DATA, 0, 0, &one, 1);
    CHECK(link_input(&d, f, k, 1, &used, &ev) == 0);
    CHECK(d.stats.rx_not_up == 1u && d.stats.rx_data == 0u);
    CHECK(link_send(&d, &one, 1, 1) == LINK_ERR_DOWN);
}

/* The inter-byte gap counts from when the receiver found nothing to read (link_note_idle): a
 * frame read in two parts 100 ms apart is accepted when the receiver found no pause between
 * (it was kept from running; the bytes waited), rejected when it did. */
static void test_gap_counts_from_an_idle_poll(void)
{
    int idle;
    for (idle = 0; idle <= 1; idle++) {
        link_params_t p;
        link_t a, b;
        uint8_t out[4 * LINK_MAX_FRAME], msg[20];
        size_t n, used, off;
        link_event_t ev;
        int dgrams = 0, got;
        memset(msg, 0x5A, sizeof msg);
        link_params_default(&p);
        link_init(&a, &p, 0);
        link_init(&b, &p, 0);
        link_connect(&a, 7u, 0);
        n = link_output(&a, out, sizeof out, 0);
        while (link_input(&b, out, n, 0, &used, &ev)) {
        }
        n = link_output(&b, out, sizeof out, 0);
        while (link_input(&a, out, n, 0, &used, &ev)) {
        }
        CHECK(link_send_dgram(&b, msg, sizeof msg) == LINK_OK);
        n = link_output(&b, out, sizeof out, 1000u);
        CHECK(n > 10u);
        got = link_input(&a, out, 10, 1000u, &used, &ev);
        CHECK(!got);
        if (idle) {
            link_note_idle(&a, 1005u);
        }
        off = 10;
        while (off < n) {
            got = link_input(&a, out + off, n - off, 1100u, &used, &ev);
            off += used;
            if (!got) {
                break;
            }
            dgrams += ev.type == LINK_EV_DGRAM;
        }
        CHECK(dgrams == (idle ? 0 : 1));
        CHECK(a.dec.stats.gap_resets == (idle ? 1u : 0u));
    }
}

int main(void)
{
    test_gap_counts_from_an_idle_poll();
    test_crc();
    test_encode_layout();
    test_resync();
    test_random_bytes();
    test_clean_transfer();
    test_faulty_transfer();
    test_backoff_and_silence();
    test_data_before_session_ignored();
    if (failures) {
        fprintf(stderr, "test_link: %d check(s) failed\n", failures);
        return 1;
    }
    printf("test_link: all checks passed\n");
    return 0;
}
