/*
 * link.h - host <-> real-time loop serial link: CRC-16, framing, an incremental decoder that
 * resynchronises on the sync byte, and a windowed, acknowledged, retransmitting link state
 * machine.  The specification is docs/protocol.md; spindle_sync/link/framing.py is the Python
 * codec that produces byte-identical frames.
 *
 * Made for a fixed-rate loop: no allocation, no system calls, no global state.  Time is
 * injected: every call that needs it takes `now_ms`, a free-running millisecond counter that
 * may wrap (all comparisons use unsigned differences).  Bytes come in through link_input() and
 * go out through link_output(); the caller moves them to and from the serial port.
 *
 * C99.  Every external name starts with link_ / LINK_ so the file links beside the rest of the
 * real-time core.
 */
#ifndef PIEZOTURN_LINK_H
#define PIEZOTURN_LINK_H

#include <stddef.h>
#include <stdint.h>

/* ---- framing constants (docs/protocol.md, "Frame") ---------------------------------------- */
#define LINK_SYNC 0x7Eu          /* last byte of every frame */
#define LINK_VERSION 1u          /* high nibble of the kind byte */
#define LINK_OVERHEAD 7u         /* LEN SEQ ACK KIND + CRC16 (2) + SYNC */
#define LINK_MIN_FRAME 7u        /* a frame with an empty payload */
#define LINK_MAX_FRAME 255u      /* LEN is one byte and counts the whole frame */
#define LINK_MAX_PAYLOAD 248u    /* LINK_MAX_FRAME - LINK_OVERHEAD */
#define LINK_WINDOW 8u           /* frames in flight per direction, and the receive buffer */
#define LINK_RST_PAYLOAD 4u      /* RST / RST_ACK carry a 32-bit session nonce */
#define LINK_DGRAM_QUEUE 4u      /* datagrams waiting for link_output() */

/* Frame kinds: LINK_VERSION in the high nibble, the kind in the low nibble. */
#define LINK_KIND_DATA 0x11u     /* reliable, sequenced, carries one message */
#define LINK_KIND_ACK 0x12u      /* empty; ACK field = next sequence number expected */
#define LINK_KIND_NAK 0x13u      /* empty; as ACK, and "frame ACK is missing, resend it now" */
#define LINK_KIND_DGRAM 0x14u    /* unreliable, unsequenced (telemetry, heartbeats) */
#define LINK_KIND_RST 0x15u      /* start a session: payload = nonce (u32 little-endian) */
#define LINK_KIND_RST_ACK 0x16u  /* accept a session: payload = the nonce of the RST */

/* ---- message dictionary (docs/protocol.md, "Message dictionary") ---------------------------
 * Message ids are the first payload byte of DATA and DGRAM frames.  LINK_DICT_CRC32 is the
 * CRC-32 of the canonical dictionary text that spindle_sync/link/messages.py builds; the test
 * tests/spindle_sync/link/test_c_codec_agrees.py checks that both sides agree. */
#define LINK_DICT_VERSION 2u
#define LINK_DICT_CRC32 0xB56C74AAuL

#define LINK_MSG_HELLO 0x01u
#define LINK_MSG_CONFIGURE 0x02u
#define LINK_MSG_UPLOAD_BEGIN 0x10u
#define LINK_MSG_UPLOAD_CHUNK 0x11u
#define LINK_MSG_UPLOAD_COMMIT 0x12u
#define LINK_MSG_ARM 0x20u
#define LINK_MSG_START 0x21u
#define LINK_MSG_ABORT 0x22u
#define LINK_MSG_STATUS_REQUEST 0x23u
#define LINK_MSG_CONTROL 0x24u
#define LINK_MSG_HEARTBEAT 0x30u
#define LINK_MSG_HELLO_REPLY 0x81u
#define LINK_MSG_CONFIGURE_REPLY 0x82u
#define LINK_MSG_UPLOAD_BEGIN_REPLY 0x90u
#define LINK_MSG_UPLOAD_RESULT 0x92u
#define LINK_MSG_COMMAND_REPLY 0xA0u
#define LINK_MSG_FAULT 0xA1u
#define LINK_MSG_STATUS 0xA3u
#define LINK_MSG_CONTROL_REPLY 0xA4u
#define LINK_MSG_HEARTBEAT_ECHO 0xB0u
#define LINK_MSG_TELEMETRY 0xC0u
#define LINK_MSG_ERROR 0xFEu

#define LINK_TELEMETRY_RECORD_BYTES 24u
#define LINK_TELEMETRY_HEADER_BYTES 12u
#define LINK_TELEMETRY_MAX_RECORDS 9u

/* ---- CRC and frames --------------------------------------------------------------------- */

/* CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, no final xor).
 * link_crc16("123456789", 9) == 0x29B1. */
uint16_t link_crc16(const uint8_t *data, size_t n);
uint16_t link_crc16_update(uint16_t crc, uint8_t byte);

/* Encode one frame into out[0..cap).  Returns the frame length (payload_len + LINK_OVERHEAD),
 * or 0 if the kind is unknown, the payload length does not fit the kind, or cap is too small. */
size_t link_frame_encode(uint8_t *out, size_t cap, uint8_t kind, uint8_t seq, uint8_t ack,
                         const uint8_t *payload, size_t payload_len);

/* 1 if a frame of this kind may have this total length, else 0. */
int link_kind_length_ok(uint8_t kind, unsigned frame_len);

typedef struct link_frame {
    uint8_t kind;
    uint8_t seq;
    uint8_t ack;
    uint8_t payload_len;
    const uint8_t *payload;  /* points into the decoder; valid until its next feed */
} link_frame_t;

typedef struct link_decoder_stats {
    uint32_t frames;           /* valid frames produced */
    uint32_t header_errors;    /* LEN below 7, or unknown kind / kind-length mismatch */
    uint32_t trailer_errors;   /* last byte of the frame is not LINK_SYNC */
    uint32_t crc_errors;       /* sync in place but the CRC does not match */
    uint32_t discarded_bytes;  /* bytes thrown away while resynchronising */
    uint32_t gap_resets;       /* partial frames dropped by link_decoder_reset_partial() */
} link_decoder_stats_t;

typedef struct link_decoder {
    uint8_t buf[LINK_MAX_FRAME];
    uint8_t frame[LINK_MAX_FRAME];
    uint16_t fill;
    uint8_t hunting;   /* after an error: discard up to and including the next LINK_SYNC */
    uint8_t flushing;  /* after a gap: every incomplete frame in the buffer is rejected */
    link_decoder_stats_t stats;
} link_decoder_t;

void link_decoder_init(link_decoder_t *d);

/* Give up the partial frame (the caller saw an inter-byte gap, and no frame spans one): it
 * is rejected, and so is every incomplete frame found behind it, until the buffer is empty;
 * complete frames buffered behind it come out of the next link_decoder_feed calls (call with
 * n == 0 to drain). */
void link_decoder_reset_partial(link_decoder_t *d);

/* Consume bytes from data[0..n) until one valid frame is complete or the input is used up.
 * *consumed is set to the bytes taken.  Returns 1 with *out filled when a frame is complete,
 * else 0 (then *consumed == n).  Bytes left over from a resynchronisation are examined first,
 * so call again with the rest of the input (or n == 0) until it returns 0. */
int link_decoder_feed(link_decoder_t *d, const uint8_t *data, size_t n, size_t *consumed,
                      link_frame_t *out);

/* ---- link state machine ----------------------------------------------------------------- */

typedef struct link_params {
    uint32_t rto_initial_ms;    /* retransmit timeout before any round trip was measured */
    uint32_t rto_min_ms;        /* lower clamp of the computed timeout */
    uint32_t rto_max_ms;        /* upper clamp, also of the backed-off timeout */
    uint32_t keepalive_ms;      /* send an ACK when nothing was sent for this long; 0 = never */
    uint32_t interbyte_gap_ms;  /* drop a partial frame after this silence inside it; 0 = never */
    uint8_t window;             /* frames in flight, 1..LINK_WINDOW */
} link_params_t;

enum link_state { LINK_DOWN = 0, LINK_CONNECTING = 1, LINK_UP = 2 };

enum link_result {
    LINK_OK = 0,
    LINK_ERR_FULL = -1,   /* window (or datagram queue) full: try again after link_output */
    LINK_ERR_SIZE = -2,   /* payload empty or longer than LINK_MAX_PAYLOAD */
    LINK_ERR_DOWN = -3    /* no session */
};

enum link_event_type {
    LINK_EV_NONE = 0,
    LINK_EV_DATA = 1,       /* a reliable message, in order, exactly once per session */
    LINK_EV_DGRAM = 2,      /* a datagram */
    LINK_EV_RESET = 3,      /* the peer started a new session (its RST); state is now UP */
    LINK_EV_CONNECTED = 4   /* our RST was accepted; state is now UP */
};

typedef struct link_event {
    uint8_t type;
    uint8_t len;
    const uint8_t *payload;  /* valid until the next link_input() call */
    uint32_t nonce;          /* session nonce for RESET / CONNECTED */
} link_event_t;

typedef struct link_stats {
    uint32_t tx_frames;
    uint32_t tx_data;
    uint32_t tx_retransmits;
    uint32_t tx_timeouts;        /* retransmit timer expiries */
    uint32_t tx_fast_retransmits;
    uint32_t tx_dgram_dropped;   /* datagram queue full */
    uint32_t rx_data;            /* delivered reliable messages */
    uint32_t rx_duplicates;      /* DATA already delivered or already buffered */
    uint32_t rx_out_of_order;    /* DATA buffered ahead of a gap */
    uint32_t rx_out_of_window;   /* DATA too far ahead to buffer */
    uint32_t rx_not_up;          /* frames ignored because there is no session */
    uint32_t rx_naks;
    uint32_t sessions;           /* session resets (either side) */
} link_stats_t;

typedef struct link_tx_slot {
    uint8_t payload[LINK_MAX_PAYLOAD];
    uint8_t len;
    uint8_t state;         /* 0 free, 1 queued (not sent yet), 2 sent */
    uint8_t retransmits;
    uint8_t fast_done;     /* fast-retransmitted once already */
    uint8_t resend;        /* fast retransmission requested by a NAK */
    uint32_t sent_ms;
    uint32_t first_sent_ms;
} link_tx_slot_t;

typedef struct link {
    link_params_t p;
    link_decoder_t dec;
    uint8_t state;
    uint32_t nonce;             /* current (or requested) session nonce, 0 = none */
    uint32_t rst_sent_ms;
    uint32_t rst_rto_ms;
    uint8_t rst_due;            /* send an RST at the next link_output() */
    uint8_t rst_ack_due;        /* answer an RST at the next link_output() */
    /* transmit side */
    uint8_t tx_next;            /* sequence number of the next new frame */
    uint8_t tx_una;             /* oldest unacknowledged sequence number */
    link_tx_slot_t tx[LINK_WINDOW];
    uint8_t timer_armed;
    uint32_t timer_start_ms;
    uint32_t rto_ms;
    uint32_t srtt_ms_x8;        /* smoothed round trip, ms * 8 */
    uint32_t rttvar_ms_x4;      /* its mean deviation, ms * 4 */
    uint8_t have_rtt;
    /* receive side */
    uint8_t rx_expected;        /* next in-order sequence number */
    uint8_t rx_have[LINK_WINDOW];
    uint8_t rx_seq[LINK_WINDOW];
    uint8_t rx_len[LINK_WINDOW];
    uint8_t rx_payload[LINK_WINDOW][LINK_MAX_PAYLOAD];
    uint8_t ack_due;
    uint8_t nak_due;
    /* datagrams waiting to go out */
    uint8_t dgram[LINK_DGRAM_QUEUE][LINK_MAX_PAYLOAD];
    uint8_t dgram_len[LINK_DGRAM_QUEUE];
    uint8_t dgram_head;
    uint8_t dgram_count;
    /* time keeping */
    uint32_t last_rx_ms;        /* last valid frame from the peer */
    uint32_t last_rx_byte_ms;   /* last byte of any kind */
    uint32_t idle_since_ms;     /* when the receiver found the line empty (link_note_idle) */
    uint8_t idle_noted;         /* ... since the last bytes it read */
    uint32_t last_tx_ms;
    link_stats_t stats;
} link_t;

/* Defaults of docs/protocol.md: rto 100 ms initial, 20..1000 ms, keepalive 100 ms,
 * inter-byte gap 50 ms, window 8. */
void link_params_default(link_params_t *p);

/* Initialise in state DOWN.  Parameters out of range are clamped (window to 1..LINK_WINDOW,
 * rto_min <= rto_initial <= rto_max). */
void link_init(link_t *l, const link_params_t *p, uint32_t now_ms);

/* Start a session as the initiator (the host does this; the daemon only answers).  nonce must be
 * non-zero and should differ from every earlier session's.  The RST is sent by link_output()
 * and repeated with a doubling timeout until the RST_ACK arrives. */
void link_connect(link_t *l, uint32_t nonce, uint32_t now_ms);

/* Queue one reliable message.  LINK_OK, LINK_ERR_FULL, LINK_ERR_SIZE or LINK_ERR_DOWN. */
int link_send(link_t *l, const uint8_t *msg, size_t n, uint32_t now_ms);

/* Queue one datagram (sent once, never acknowledged).  LINK_ERR_FULL drops it (counted). */
int link_send_dgram(link_t *l, const uint8_t *msg, size_t n);

/* Free places in the transmit window (0 while not UP). */
unsigned link_tx_space(const link_t *l);

/* Frames sent but not yet acknowledged, plus queued ones. */
unsigned link_tx_in_flight(const link_t *l);

/* Consume received bytes (see link_decoder_feed for the calling pattern).  Returns 1 with *ev
 * filled when there is something for the application, else 0 (then *consumed == n). */
int link_input(link_t *l, const uint8_t *data, size_t n, uint32_t now_ms, size_t *consumed,
               link_event_t *ev);

/* Write the frames due now (answers, retransmissions, new data, datagrams, ACK/NAK, keepalive)
 * into out[0..cap); whole frames only, so cap >= LINK_MAX_FRAME always makes progress.
 * Returns the number of bytes written.  Call it after link_input and at least every few ms. */
size_t link_output(link_t *l, uint8_t *out, size_t cap, uint32_t now_ms);

/* The receiver looked and found nothing to read (a poll that timed out).  The inter-byte gap
 * is counted from here, not from the last read: a receiver kept from running finds the bytes
 * waiting in its buffer, and that is no pause on the line (docs/protocol.md, section 1). */
void link_note_idle(link_t *l, uint32_t now_ms);

/* Milliseconds since the last valid frame from the peer (since link_init if none). */
uint32_t link_rx_silence_ms(const link_t *l, uint32_t now_ms);

/* Milliseconds since the oldest unacknowledged frame was first sent; 0 when none. */
uint32_t link_unacked_age_ms(const link_t *l, uint32_t now_ms);

/* The present retransmit timeout, ms. */
uint32_t link_rto_ms(const link_t *l);

/* ---- little-endian field access for message payloads ------------------------------------- */
void link_put_u16(uint8_t *p, uint16_t v);
void link_put_u32(uint8_t *p, uint32_t v);
void link_put_f32(uint8_t *p, float v);
void link_put_f64(uint8_t *p, double v);
uint16_t link_get_u16(const uint8_t *p);
uint32_t link_get_u32(const uint8_t *p);
float link_get_f32(const uint8_t *p);
double link_get_f64(const uint8_t *p);

#endif /* PIEZOTURN_LINK_H */
