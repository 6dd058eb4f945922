/* The daemon's side of the host link (docs/protocol.md) and the session state machine. */
#define _POSIX_C_SOURCE 200809L

#include "rtd_session.h"

#include <math.h>
#include <stdio.h>
#include <string.h>
#include <time.h>

/* ---- CRC-32 (ISO-HDLC, as zlib) ---------------------------------------------------------- */
static uint32_t crc_table[256];
static int crc_ready;

uint32_t rtd_crc32(const uint8_t *data, size_t n)
{
    uint32_t c = 0xFFFFFFFFu;
    size_t i;
    if (!crc_ready) {
        uint32_t k, j;
        for (k = 0; k < 256u; k++) {
            uint32_t v = k;
            for (j = 0; j < 8u; j++) {
                v = (v & 1u) ? 0xEDB88320u ^ (v >> 1) : v >> 1;
            }
            crc_table[k] = v;
        }
        crc_ready = 1;
    }
    for (i = 0; i < n; i++) {
        c = crc_table[(c ^ data[i]) & 0xFFu] ^ (c >> 8);
    }
    return c ^ 0xFFFFFFFFu;
}

/* ---- configuration blob --------------------------------------------------------------- */
int rtd_cfg_decode(rtd_cfg_blob *c, const uint8_t *blob, size_t len, char *err, size_t cap)
{
    size_t off = RTD_CFG_HEADER_BYTES, i;
    unsigned nb, b;
    int have_loop = 0, have_fb = 0;
    memset(c, 0, sizeof(*c));
    if (len < RTD_CFG_HEADER_BYTES || memcmp(blob, RTD_CFG_MAGIC, 4) != 0) {
        snprintf(err, cap, "not a configuration blob (magic PTCF missing)");
        return -1;
    }
    if (link_get_u16(blob + 4) != RTD_CFG_VERSION) {
        snprintf(err, cap, "configuration blob version %u, this daemon reads %u",
                 (unsigned)link_get_u16(blob + 4), RTD_CFG_VERSION);
        return -1;
    }
    nb = link_get_u16(blob + 6);
    for (b = 0; b < nb; b++) {
        unsigned type, kind;
        uint32_t n;
        double *dst = NULL;
        size_t room = 0;
        if (len - off < RTD_CFG_BLOCK_HEADER_BYTES) {
            snprintf(err, cap, "block %u: truncated header", b);
            return -1;
        }
        type = link_get_u16(blob + off);
        kind = link_get_u16(blob + off + 2);
        n = link_get_u32(blob + off + 4);
        off += RTD_CFG_BLOCK_HEADER_BYTES;
        if (n > RTD_MAX_CFG_VALUES || (len - off) / 8u < n) {
            snprintf(err, cap, "block %u: %lu values do not fit the blob", b, (unsigned long)n);
            return -1;
        }
        switch (type) {
        case RTD_BLK_LOOP:
            dst = c->loop;
            room = PT_RT_CFG_BLOCK_LEN;
            if (n != PT_RT_CFG_BLOCK_LEN) {
                snprintf(err, cap, "loop block: %lu values, expected %u", (unsigned long)n,
                         (unsigned)PT_RT_CFG_BLOCK_LEN);
                return -1;
            }
            have_loop++;
            break;
        case RTD_BLK_FEEDBACK:
            dst = c->fb;
            room = sizeof(c->fb) / sizeof(c->fb[0]);
            c->fb_kind = (int)kind;
            c->fb_n = n;
            have_fb++;
            break;
        case RTD_BLK_ZPETC:
            dst = c->z;
            room = sizeof(c->z) / sizeof(c->z[0]);
            c->z_n = n;
            c->have_z++;
            break;
        case RTD_BLK_REPETITIVE:
            dst = c->rep;
            room = sizeof(c->rep) / sizeof(c->rep[0]);
            c->rep_n = n;
            c->have_rep++;
            break;
        case RTD_BLK_PLANT:
            if (n != RT_PLANT_BLOCK_LEN + 1u) {
                snprintf(err, cap, "plant block: %lu values, expected %u (35 + seed)",
                         (unsigned long)n, (unsigned)RT_PLANT_BLOCK_LEN + 1u);
                return -1;
            }
            for (i = 0; i < RT_PLANT_BLOCK_LEN; i++) {
                c->plant[i] = link_get_f64(blob + off + 8u * i);
            }
            {
                double seed = link_get_f64(blob + off + 8u * RT_PLANT_BLOCK_LEN);
                if (!(seed >= 0.0 && seed < 9007199254740992.0) || seed != floor(seed)) {
                    snprintf(err, cap, "plant block: the seed must be an integer 0..2^53");
                    return -1;
                }
                c->plant_seed = (uint64_t)seed;
            }
            c->have_plant++;
            off += 8u * n;
            continue;
        case RTD_BLK_CUT: {
            double r, e, ph;
            if (n != PT_CUT_CFG_BLOCK_LEN + RTD_CUT_BLANK_VALUES) {
                snprintf(err, cap, "cut block: %lu values, expected %u (csrc/cut.h) + blank "
                         "radius, eccentricity, phase", (unsigned long)n,
                         (unsigned)PT_CUT_CFG_BLOCK_LEN);
                return -1;
            }
            for (i = 0; i < PT_CUT_CFG_BLOCK_LEN; i++) {
                c->cut[i] = link_get_f64(blob + off + 8u * i);
            }
            r = link_get_f64(blob + off + 8u * PT_CUT_CFG_BLOCK_LEN);
            e = link_get_f64(blob + off + 8u * (PT_CUT_CFG_BLOCK_LEN + 1u));
            ph = link_get_f64(blob + off + 8u * (PT_CUT_CFG_BLOCK_LEN + 2u));
            if (!(r > 0.0 && r < 1.0e6) || !(e >= 0.0 && e < r) || !(ph >= -1.0e6 && ph <= 1.0e6)) {
                snprintf(err, cap, "cut block: the blank needs radius 0..1e6 mm, eccentricity "
                                   "0 <= e < radius, a finite phase");
                return -1;
            }
            c->cut_blank[0] = r;
            c->cut_blank[1] = e;
            c->cut_blank[2] = ph;
            c->have_cut++;
            off += 8u * n;
            continue;
        }
        case RTD_BLK_OPTIONS:
            if (n != 1u) {
                snprintf(err, cap, "options block: %lu values, expected 1 (repetitive mode)",
                         (unsigned long)n);
                return -1;
            }
            {
                double mode = link_get_f64(blob + off);
                if (mode != (double)PT_REP_LEARN_ALWAYS && mode != (double)PT_REP_LEARN_IN_PROFILE) {
                    snprintf(err, cap, "options block: repetitive mode must be 0 or 1");
                    return -1;
                }
                c->rep_mode = (int)mode;
            }
            c->have_options++;
            off += 8u * n;
            continue;
        default:
            snprintf(err, cap, "block %u: unknown type %u", b, type);
            return -1;
        }
        if (n > room) {
            snprintf(err, cap, "block %u (type %u): %lu values, at most %lu", b, type,
                     (unsigned long)n, (unsigned long)room);
            return -1;
        }
        for (i = 0; i < n; i++) {
            dst[i] = link_get_f64(blob + off + 8u * i);
        }
        off += 8u * n;
    }
    if (off != len) {
        snprintf(err, cap, "%lu bytes after the last block", (unsigned long)(len - off));
        return -1;
    }
    if (have_loop != 1 || have_fb != 1 || c->have_z > 1 || c->have_rep > 1 || c->have_plant > 1
        || c->have_options > 1 || c->have_cut > 1) {
        snprintf(err, cap, "need exactly one loop and one feedback block, at most one each of "
                           "zpetc, repetitive, plant, options and cut");
        return -1;
    }
    return 0;
}

/* ---- faults ------------------------------------------------------------------------------ */
enum {
    LF_NONE = 0, LF_LINK_LOSS = 1, LF_STROKE = 2, LF_SLEW = 3, LF_AMP = 4, LF_SENSOR = 5,
    LF_MISSING_INDEX = 6, LF_DEADLINE = 7, LF_ESTOP = 8, LF_HOST_ABORT = 9
};
enum { ST_IDLE = 0, ST_CONFIGURED = 1, ST_ARMED = 2, ST_RUNNING = 3, ST_DONE = 4, ST_SAFE = 5 };
enum {
    S_OK = 0, S_BAD_STATE = 1, S_UNKNOWN_UPLOAD = 2, S_CRC_MISMATCH = 3, S_INCOMPLETE = 4,
    S_TOO_LARGE = 5, S_BAD_LENGTH = 6, S_BAD_INDEX = 7, S_UNKNOWN_MESSAGE = 8,
    S_VERSION_MISMATCH = 9, S_BAD_VALUE = 10, S_ALREADY_COMMITTED = 11
};

uint8_t rtd_fault_to_link(int pt_fault, int abort_latched)
{
    /* The tick reports a host abort as its own fault; a real e-stop stays an e-stop. */
    (void)abort_latched;
    switch (pt_fault) {
    case PT_FAULT_NONE: return LF_NONE;
    case PT_FAULT_ESTOP: return LF_ESTOP;
    case PT_FAULT_DEADLINE_OVERRUN: return LF_DEADLINE;
    case PT_FAULT_LINK_SILENCE: return LF_LINK_LOSS;
    case PT_FAULT_SENSOR_RANGE: return LF_SENSOR;
    case PT_FAULT_MISSING_INDEX: return LF_MISSING_INDEX;
    case PT_FAULT_MISPLACED_INDEX: return LF_MISSING_INDEX;  /* no code of its own in v1 */
    case PT_FAULT_AMPLIFIER_CURRENT: return LF_AMP;
    case PT_FAULT_STROKE_LIMIT: return LF_STROKE;
    case PT_FAULT_SLEW_LIMIT: return LF_SLEW;
    case PT_RT_FAULT_HOST_ABORT: return LF_HOST_ABORT;
    default: return LF_ESTOP;  /* config: only an unconfigured loop has it */
    }
}

/* ---- the session ------------------------------------------------------------------------- */
#define RTD_RECONFIGURE_MAX_V 1.0  /* a new configuration only from a command this near 0 V */
static rtd_snapshot snapshot(rtd_session *s)
{
    rtd_snapshot sn;
    pthread_mutex_lock(&s->sh->lock);
    sn = s->sh->snap;
    pthread_mutex_unlock(&s->sh->lock);
    return sn;
}

static int state_of(const rtd_session *s, const rtd_snapshot *sn, int abort_latched)
{
    if (!sn->configured || s->active_cfg_id == 0u) {
        return ST_IDLE;
    }
    if (sn->fault != PT_FAULT_NONE || abort_latched) {
        return ST_SAFE;
    }
    if (s->state == ST_RUNNING && sn->n_ops > 0u && sn->op_index >= sn->n_ops && sn->done) {
        return ST_DONE;
    }
    return s->state;
}

int rtd_session_state(const rtd_session *s)
{
    rtd_snapshot sn;
    int ab;
    pthread_mutex_lock(&s->sh->lock);
    sn = s->sh->snap;
    ab = s->sh->abort_latched;
    pthread_mutex_unlock(&s->sh->lock);
    return state_of(s, &sn, ab);
}

static uint8_t link_fault_now(rtd_session *s, const rtd_snapshot *sn)
{
    int ab;
    pthread_mutex_lock(&s->sh->lock);
    ab = s->sh->abort_latched;
    pthread_mutex_unlock(&s->sh->lock);
    if (!sn->configured) {
        return ab ? LF_HOST_ABORT : LF_NONE;
    }
    if (ab && (sn->fault == PT_FAULT_NONE || sn->fault == PT_RT_FAULT_HOST_ABORT)) {
        return LF_HOST_ABORT;  /* posted; the loop latches it at its next tick */
    }
    return rtd_fault_to_link(sn->fault, ab);
}

/* Outgoing reliable messages wait here while the window is full. */
#define OUTQ 32u
static uint8_t outq[OUTQ][LINK_MAX_PAYLOAD];
static uint8_t outq_len[OUTQ];
static unsigned outq_head, outq_n;

int rtd_session_init(rtd_session *s, rtd_shared *sh, rtd_backend *b, int64_t period_ns,
                     uint32_t now_ms)
{
    link_params_t p;
    memset(s, 0, sizeof(*s));
    s->sh = sh;
    s->backend = b;
    s->period_ns = period_ns;
    s->timeout_ms = 500u;
    link_params_default(&p);
    link_init(&s->link, &p, now_ms);
    s->state = ST_IDLE;
    outq_head = outq_n = 0u;
    return 0;
}

static void flush_outq(rtd_session *s, uint32_t now_ms)
{
    while (outq_n > 0u) {
        int rc = link_send(&s->link, outq[outq_head], outq_len[outq_head], now_ms);
        if (rc == LINK_ERR_FULL) {
            return;
        }
        outq_head = (outq_head + 1u) % OUTQ;
        outq_n--;
    }
}

static void send_reliable(rtd_session *s, const uint8_t *msg, size_t n, uint32_t now_ms)
{
    if (s->link.state != LINK_UP) {
        return;
    }
    if (outq_n == OUTQ) {
        /* Drop the oldest: the host asks again (status) when a reply goes missing. */
        outq_head = (outq_head + 1u) % OUTQ;
        outq_n--;
    }
    memcpy(outq[(outq_head + outq_n) % OUTQ], msg, n);
    outq_len[(outq_head + outq_n) % OUTQ] = (uint8_t)n;
    outq_n++;
    flush_outq(s, now_ms);
}

static void send_error(rtd_session *s, uint8_t req, uint8_t status, uint32_t detail,
                       uint32_t now_ms)
{
    uint8_t m[7];
    m[0] = LINK_MSG_ERROR;
    m[1] = req;
    m[2] = status;
    link_put_u32(m + 3, detail);
    send_reliable(s, m, sizeof(m), now_ms);
}

static void send_command_reply(rtd_session *s, uint8_t cmd, uint8_t status, uint32_t now_ms)
{
    rtd_snapshot sn = snapshot(s);
    uint8_t m[5];
    m[0] = LINK_MSG_COMMAND_REPLY;
    m[1] = cmd;
    m[2] = status;
    m[3] = (uint8_t)rtd_session_state(s);
    m[4] = link_fault_now(s, &sn);
    send_reliable(s, m, sizeof(m), now_ms);
}

int rtd_session_request(rtd_session *s, int req, int timeout_ms)
{
    rtd_shared *sh = s->sh;
    struct timespec pause = {0, 200000L};
    int64_t deadline = rtd_now_ns() + (int64_t)timeout_ms * 1000000LL;
    uint32_t seq;
    pthread_mutex_lock(&sh->lock);
    sh->req = req;
    seq = ++sh->req_seq;
    pthread_mutex_unlock(&sh->lock);
    for (;;) {
        int done, status;
        if (s->loop_driver != NULL) {
            s->loop_driver(s->loop_driver_ctx);
        } else {
            nanosleep(&pause, NULL);
        }
        pthread_mutex_lock(&sh->lock);
        done = sh->ack_seq == seq;
        status = sh->req_status;
        if (!done && rtd_now_ns() > deadline) {
            sh->req = RTD_REQ_NONE;  /* withdrawn: the loop is not ticking */
            sh->ack_seq = seq;
            pthread_mutex_unlock(&sh->lock);
            return -2;
        }
        pthread_mutex_unlock(&sh->lock);
        if (done) {
            return status;
        }
    }
}

static uint32_t timeout_ticks(const rtd_session *s)
{
    double ticks = (double)s->timeout_ms * 1.0e6 / (double)s->period_ns;
    return (uint32_t)ceil(ticks - 1e-9);
}

static void set_link_rules(rtd_session *s)
{
    pthread_mutex_lock(&s->sh->lock);
    s->sh->link_timeout_ticks = timeout_ticks(s);
    s->sh->decimation = s->decimation;
    pthread_mutex_unlock(&s->sh->lock);
}

static pt_rt staged_rt;
static rtd_cfg_blob staged_cfg;

/* Prepares a loop from the latest committed configuration blob; S_OK or S_BAD_VALUE. */
static int stage_config(rtd_session *s)
{
    rtd_cfg_blob *c = &staged_cfg;
    double dt_s, rate_err;
    if (rtd_cfg_decode(c, s->cfg_blob, s->cfg_len, s->last_error, sizeof(s->last_error)) != 0) {
        return S_BAD_VALUE;
    }
    dt_s = c->loop[PT_RT_CFG_DT_S];
    rate_err = dt_s * 1.0e9 / (double)s->period_ns - 1.0;
    if (!(fabs(rate_err) < 1e-6)) {
        snprintf(s->last_error, sizeof(s->last_error),
                 "the configuration is for a %.6g Hz loop, this daemon ticks at %.6g Hz",
                 1.0 / dt_s, 1.0e9 / (double)s->period_ns);
        return S_BAD_VALUE;
    }
    c->loop[PT_RT_CFG_LINK_TIMEOUT_TICKS] = (double)timeout_ticks(s);
    if (pt_rt_configure(&staged_rt, c->loop, PT_RT_CFG_BLOCK_LEN) != RT_OK) {
        snprintf(s->last_error, sizeof(s->last_error), "the loop block was refused");
        return S_BAD_VALUE;
    }
    if (pt_rt_load_feedback(&staged_rt, c->fb_kind, c->fb, c->fb_n) != RT_OK) {
        snprintf(s->last_error, sizeof(s->last_error), "the feedback block (kind %d) was refused",
                 c->fb_kind);
        return S_BAD_VALUE;
    }
    if (c->have_z && pt_rt_load_zpetc(&staged_rt, c->z, c->z_n) != RT_OK) {
        snprintf(s->last_error, sizeof(s->last_error), "the ZPETC block was refused");
        return S_BAD_VALUE;
    }
    if (c->have_rep && pt_rt_load_repetitive(&staged_rt, c->rep, c->rep_n) != RT_OK) {
        snprintf(s->last_error, sizeof(s->last_error), "the repetitive block was refused");
        return S_BAD_VALUE;
    }
    if (s->backend->configure != NULL && c->have_plant == 0 && strcmp(s->backend->name, "sim") == 0) {
        snprintf(s->last_error, sizeof(s->last_error),
                 "the sim backend needs a plant block in the configuration");
        return S_BAD_VALUE;
    }
    if (c->have_cut && s->backend->prepare == NULL) {
        snprintf(s->last_error, sizeof(s->last_error),
                 "the %s backend cuts no workpiece: a configuration with a cut block is for "
                 "the sim backend", s->backend->name);
        return S_BAD_VALUE;
    }
    {
        /* the backend's slow part of the configuration, here in the I/O thread; the loop is
         * handed only what it copies in bounded time */
        rtd_backend_cfg bc;
        memset(&bc, 0, sizeof(bc));
        bc.dt_s = dt_s;
        bc.counts_per_rev = (uint32_t)c->loop[PT_RT_CFG_COUNTS_PER_REV];
        bc.plant_block = c->have_plant ? c->plant : NULL;
        bc.plant_seed = c->plant_seed;
        bc.cut_block = c->have_cut ? c->cut : NULL;
        bc.cut_blank = c->have_cut ? c->cut_blank : NULL;
        if (s->backend->prepare != NULL
            && s->backend->prepare(s->backend, &bc, s->last_error, sizeof(s->last_error)) != 0) {
            return S_BAD_VALUE;
        }
        pthread_mutex_lock(&s->sh->lock);
        s->sh->staged = &staged_cfg;
        s->sh->staged_bcfg = bc;
        pthread_mutex_unlock(&s->sh->lock);
    }
    return S_OK;
}

static void set_abort(rtd_session *s, int on)
{
    pthread_mutex_lock(&s->sh->lock);
    s->sh->abort_latched = on;
    pthread_mutex_unlock(&s->sh->lock);
}

static void handle_configure(rtd_session *s, const uint8_t *p, uint32_t now_ms)
{
    uint16_t timeout_ms = link_get_u16(p + 1);
    uint16_t dec = link_get_u16(p + 3);
    uint32_t id = link_get_u32(p + 5), crc = link_get_u32(p + 9);
    int st = rtd_session_state(s);
    uint8_t status = S_OK;
    uint8_t m[10];
    if (id != 0u && (st == ST_ARMED || st == ST_RUNNING)) {
        status = S_BAD_STATE;
    } else if (id != 0u && id != s->cfg_id) {
        status = S_UNKNOWN_UPLOAD;
    } else if (id != 0u && crc != s->cfg_crc) {
        status = S_CRC_MISMATCH;
    } else if (id != 0u && id != s->active_cfg_id && s->active_cfg_id != 0u
               && fabs(snapshot(s).amp_cmd_v) > RTD_RECONFIGURE_MAX_V) {
        /* A new loop starts its controller from rest (0 V): from a held command that would
         * be a step, possibly toward the work.  Bring the tool back to 0 first. */
        snprintf(s->last_error, sizeof(s->last_error),
                 "a new configuration starts the controller at 0 V; the command is %.1f V now",
                 snapshot(s).amp_cmd_v);
        status = S_BAD_STATE;
    } else {
        uint16_t old_timeout = s->timeout_ms;
        /* The configuration already active: nothing to install (a fresh loop would restart
         * its controller from 0 V, a command step at a held stand-off); in the safe state this
         * is a clear, like id 0. */
        const int same = id != 0u && id == s->active_cfg_id;
        s->timeout_ms = timeout_ms ? timeout_ms : 500u;
        s->decimation = dec;
        if (id != 0u && !same) {
            status = (uint8_t)stage_config(s);
            if (status == S_OK) {
                int r;
                set_link_rules(s);
                pthread_mutex_lock(&s->sh->lock);
                s->sh->abort_latched = 0;
                pthread_mutex_unlock(&s->sh->lock);
                r = rtd_session_request(s, RTD_REQ_CONFIGURE, 1000);
                if (r != 0) {
                    snprintf(s->last_error, sizeof(s->last_error), "%s",
                             r == -2 ? "the loop did not take the configuration in time"
                                     : "the backend refused the configuration");
                    status = S_BAD_VALUE;
                } else {
                    s->active_cfg_id = id;
                    s->active_cfg_crc = crc;
                    s->state = ST_CONFIGURED;
                    s->reported_fault = 0;
                    s->armed_id = 0u;
                }
            }
            if (status != S_OK) {
                s->timeout_ms = old_timeout;
            }
        } else if (st == ST_SAFE && s->active_cfg_id != 0u) {
            set_link_rules(s);
            set_abort(s, 0);
            if (rtd_session_request(s, RTD_REQ_CLEAR, 1000) == 0) {
                s->state = ST_CONFIGURED;
                s->reported_fault = 0;
                s->armed_id = 0u;
            } else {
                status = S_BAD_STATE;
            }
        }
        set_link_rules(s);
    }
    m[0] = LINK_MSG_CONFIGURE_REPLY;
    m[1] = status;
    link_put_u32(m + 2, s->active_cfg_crc);
    link_put_u16(m + 6, s->timeout_ms);
    link_put_u16(m + 8, s->decimation);
    send_reliable(s, m, sizeof(m), now_ms);
    if (status != S_OK && s->verbose) {
        fprintf(stderr, "piezoturn-rtd: configure refused (status %u): %s\n", status,
                s->last_error);
    }
}

static rtd_commit *find_commit(rtd_session *s, uint32_t id)
{
    unsigned i;
    for (i = 0; i < s->hist_n; i++) {
        if (id != 0u && s->hist[i].id == id) {
            return &s->hist[i];
        }
    }
    return NULL;
}

static rtd_upload *find_upload(rtd_session *s, uint32_t id)
{
    unsigned i;
    for (i = 0; i < RTD_UPLOAD_SLOTS; i++) {
        if (s->up[i].id == id) {
            return &s->up[i];
        }
    }
    return NULL;
}

static void handle_upload_begin(rtd_session *s, const uint8_t *p, uint32_t now_ms)
{
    uint32_t id = link_get_u32(p + 1), total = link_get_u32(p + 6), crc = link_get_u32(p + 11);
    uint8_t kind = p[5], chunk = p[10];
    uint8_t status = S_OK;
    uint8_t m[6];
    uint32_t limit = kind == 2u ? (uint32_t)RTD_SCHED_MAX_BYTES : RTD_MAX_BLOB_BYTES;
    rtd_upload *u;
    rtd_commit *done = find_commit(s, id);
    if (done != NULL && id != (done->kind == 1u ? s->cfg_id : s->sched_id)) {
        /* Committed once, but another blob of its kind has replaced it since (only the latest
         * one is kept): the host must send it again, so it is an upload like any new one. */
        done->id = 0u;
        done = NULL;
    }
    if (id == 0u || (kind != 1u && kind != 2u) || chunk == 0u || chunk > LINK_MAX_PAYLOAD - 7u
        || total == 0u) {
        status = S_BAD_VALUE;
    } else if (done != NULL) {
        status = S_ALREADY_COMMITTED;
    } else if (total > limit || (total + chunk - 1u) / chunk > 0xFFFFu) {
        status = S_TOO_LARGE;
    } else if ((u = find_upload(s, id)) != NULL) {
        if (u->kind != kind || u->total != total || u->chunk_bytes != chunk || u->crc != crc) {
            status = S_BAD_VALUE;  /* one id, one blob */
        }
    } else {
        unsigned i, pick = 0;
        for (i = 0; i < RTD_UPLOAD_SLOTS; i++) {
            if (s->up[i].id == 0u) {
                pick = i;
                break;
            }
            if (s->up[i].age < s->up[pick].age) {
                pick = i;
            }
        }
        u = &s->up[pick];
        u->id = id;
        u->kind = kind;
        u->total = total;
        u->crc = crc;
        u->chunk_bytes = chunk;
        u->chunk_count = (uint16_t)((total + chunk - 1u) / chunk);
        u->received = 0u;
        u->age = ++s->up_age;
        memset(u->have, 0, sizeof(u->have));
    }
    m[0] = LINK_MSG_UPLOAD_BEGIN_REPLY;
    link_put_u32(m + 1, id);
    m[5] = status;
    send_reliable(s, m, sizeof(m), now_ms);
}

static void handle_upload_chunk(rtd_session *s, const uint8_t *p, size_t n, uint32_t now_ms)
{
    uint32_t id = link_get_u32(p + 1);
    uint16_t idx = link_get_u16(p + 5);
    size_t len = n - 7u, start, want;
    rtd_upload *u = find_upload(s, id);
    if (u == NULL) {
        if (find_commit(s, id) == NULL) {
            send_error(s, LINK_MSG_UPLOAD_CHUNK, S_UNKNOWN_UPLOAD, id, now_ms);
        }
        return;
    }
    if (idx >= u->chunk_count) {
        send_error(s, LINK_MSG_UPLOAD_CHUNK, S_BAD_INDEX, idx, now_ms);
        return;
    }
    start = (size_t)idx * u->chunk_bytes;
    want = u->total - start < u->chunk_bytes ? u->total - start : u->chunk_bytes;
    if (len != want) {
        send_error(s, LINK_MSG_UPLOAD_CHUNK, S_BAD_LENGTH, idx, now_ms);
        return;
    }
    memcpy(u->data + start, p + 7, len);
    if (!(u->have[idx / 8u] & (1u << (idx % 8u)))) {
        u->have[idx / 8u] |= (uint8_t)(1u << (idx % 8u));
        u->received++;
    }
}

static pt_schedule check_sched;
/* The largest schedule the player takes (coefficient pool included) must fit one upload. */
typedef char rtd_schedule_fits_a_blob[RTD_MAX_BLOB_BYTES >= PT_SCHEDULE_MAX_PACKED_SIZE ? 1 : -1];

static void handle_upload_commit(rtd_session *s, const uint8_t *p, uint32_t now_ms)
{
    uint32_t id = link_get_u32(p + 1);
    rtd_commit *c = find_commit(s, id);
    rtd_commit r;
    rtd_upload *u;
    uint8_t m[15];
    memset(&r, 0, sizeof(r));
    r.id = id;
    if (c != NULL) {
        r = *c;  /* a repeated commit: the same answer, nothing applied again */
    } else if ((u = find_upload(s, id)) == NULL) {
        r.status = S_UNKNOWN_UPLOAD;
    } else {
        r.kind = u->kind;
        r.chunks_received = u->received;
        r.chunk_count = u->chunk_count;
        if (u->received < u->chunk_count) {
            r.status = S_INCOMPLETE;
        } else {
            r.crc = rtd_crc32(u->data, u->total);
            if (r.crc != u->crc) {
                r.status = S_CRC_MISMATCH;
                u->id = 0u;  /* start over */
            } else if (u->kind == 2u && pt_schedule_unpack(&check_sched, u->data, u->total)
                                            != PT_SCHED_OK) {
                snprintf(s->last_error, sizeof(s->last_error),
                         "the schedule was refused by the player (status %d)",
                         pt_schedule_unpack(&check_sched, u->data, u->total));
                r.status = S_BAD_VALUE;
                u->id = 0u;
            } else if (u->kind == 1u && rtd_cfg_decode(&staged_cfg, u->data, u->total,
                                                       s->last_error, sizeof(s->last_error))
                                            != 0) {
                r.status = S_BAD_VALUE;
                u->id = 0u;
            } else {
                /* Applied at once and whole: it replaces the previous blob of its kind. */
                if (u->kind == 1u) {
                    memcpy(s->cfg_blob, u->data, u->total);
                    s->cfg_len = u->total;
                    s->cfg_id = id;
                    s->cfg_crc = r.crc;
                } else {
                    memcpy(s->sched_blob, u->data, u->total);
                    s->sched_len = u->total;
                    s->sched_id = id;
                    s->sched_crc = r.crc;
                }
                r.status = S_OK;
                s->hist[s->hist_next] = r;
                s->hist_next = (s->hist_next + 1u) % RTD_COMMIT_HISTORY;
                if (s->hist_n < RTD_COMMIT_HISTORY) {
                    s->hist_n++;
                }
                u->id = 0u;
            }
        }
    }
    m[0] = LINK_MSG_UPLOAD_RESULT;
    link_put_u32(m + 1, id);
    m[5] = r.status;
    m[6] = r.kind;
    link_put_u16(m + 7, r.chunks_received);
    link_put_u16(m + 9, r.chunk_count);
    link_put_u32(m + 11, r.crc);
    send_reliable(s, m, sizeof(m), now_ms);
}

static void handle_arm(rtd_session *s, const uint8_t *p, uint32_t now_ms)
{
    uint32_t id = link_get_u32(p + 1), crc = link_get_u32(p + 5);
    int st = rtd_session_state(s);
    uint8_t status = S_OK;
    if (st != ST_CONFIGURED && st != ST_DONE && st != ST_ARMED) {
        status = S_BAD_STATE;
    } else if (id == 0u || id != s->sched_id) {
        status = S_UNKNOWN_UPLOAD;
    } else if (crc != s->sched_crc) {
        status = S_CRC_MISMATCH;
    } else {
        pthread_mutex_lock(&s->sh->lock);
        memcpy(s->sh->sched, s->sched_blob, s->sched_len);
        s->sh->sched_len = s->sched_len;
        pthread_mutex_unlock(&s->sh->lock);
        s->armed_id = id;
        s->armed_crc = crc;
        s->state = ST_ARMED;
    }
    send_command_reply(s, LINK_MSG_ARM, status, now_ms);
}

static void handle_start(rtd_session *s, const uint8_t *p, uint32_t now_ms)
{
    uint32_t crc = link_get_u32(p + 1);
    int st = rtd_session_state(s);
    uint8_t status = S_OK;
    if (st != ST_ARMED) {
        status = S_BAD_STATE;
    } else if (crc != s->armed_crc) {
        status = S_CRC_MISMATCH;
    } else {
        int r = rtd_session_request(s, RTD_REQ_START, 1000);
        if (r != 0) {
            snprintf(s->last_error, sizeof(s->last_error), "the loop refused the schedule (%d)", r);
            status = S_BAD_VALUE;
        } else {
            s->state = ST_RUNNING;
            s->running_crc = crc;
            s->start_ns = rtd_now_ns();
        }
    }
    send_command_reply(s, LINK_MSG_START, status, now_ms);
}

static void handle_abort(rtd_session *s, uint32_t now_ms)
{
    set_abort(s, 1);
    send_command_reply(s, LINK_MSG_ABORT, S_OK, now_ms);
}

static void handle_status(rtd_session *s, uint32_t now_ms)
{
    rtd_snapshot sn = snapshot(s);
    uint8_t m[31];
    m[0] = LINK_MSG_STATUS;
    m[1] = (uint8_t)rtd_session_state(s);
    m[2] = link_fault_now(s, &sn);
    link_put_u32(m + 3, s->active_cfg_crc);
    link_put_u32(m + 7, s->state == ST_RUNNING ? s->running_crc : s->armed_crc);
    link_put_u32(m + 11, s->state == ST_RUNNING ? sn.op_index : 0u);
    link_put_u32(m + 15, (uint32_t)s->tele_next);
    link_put_u32(m + 19, s->overflow);
    link_put_u32(m + 23, s->link.dec.stats.crc_errors);
    link_put_u32(m + 27, (uint32_t)(sn.tick * (uint64_t)s->period_ns / 1000000u));
    send_reliable(s, m, sizeof(m), now_ms);
}

static void handle_hello(rtd_session *s, const uint8_t *p, uint32_t now_ms)
{
    rtd_snapshot sn = snapshot(s);
    uint8_t m[23];
    s->hello_ok = (link_get_u16(p + 1) == LINK_DICT_VERSION && link_get_u32(p + 3) == LINK_DICT_CRC32)
                      ? 1 : -1;
    m[0] = LINK_MSG_HELLO_REPLY;
    link_put_u16(m + 1, LINK_DICT_VERSION);
    link_put_u32(m + 3, LINK_DICT_CRC32);
    m[7] = LINK_WINDOW;
    m[8] = LINK_MAX_PAYLOAD;
    link_put_u32(m + 9, RTD_MAX_BLOB_BYTES);
    m[13] = (uint8_t)rtd_session_state(s);
    m[14] = link_fault_now(s, &sn);
    link_put_u32(m + 15, s->active_cfg_crc);
    link_put_u32(m + 19, s->state == ST_RUNNING ? s->running_crc : s->armed_crc);
    send_reliable(s, m, sizeof(m), now_ms);
}

/* A control-channel command over the link; the answer carries the loop's tick when it was
 * given (every tick from tick + 2 on has seen it), as on the daemon's own control channel. */
static void handle_control(rtd_session *s, const uint8_t *p, size_t n, uint32_t now_ms)
{
    char line[LINK_MAX_PAYLOAD];
    char reply[LINK_MAX_PAYLOAD];
    uint8_t m[LINK_MAX_PAYLOAD];
    size_t len = n - 3u, i, rlen;
    uint8_t status = S_OK;
    uint64_t tick = snapshot(s).tick;
    for (i = 0; i < len; i++) {
        line[i] = (char)p[3 + i];
        if (p[3 + i] < 0x20u || p[3 + i] > 0x7Eu) {
            status = S_BAD_VALUE;
        }
    }
    line[len] = '\0';
    if (status != S_OK) {
        snprintf(reply, sizeof(reply), "{\"event\": \"error\", \"error\": \"not a line of "
                                       "printable ASCII\"}");
    } else if (s->control == NULL) {
        status = S_UNKNOWN_MESSAGE;
        snprintf(reply, sizeof(reply), "{\"event\": \"error\", \"error\": \"no control "
                                       "channel\"}");
    } else if (s->control(s->control_ctx, line, reply, sizeof(reply)) != 0) {
        status = S_BAD_VALUE;
    }
    rlen = strlen(reply);
    if (rlen > LINK_MAX_PAYLOAD - 8u) {
        rlen = LINK_MAX_PAYLOAD - 8u;   /* cut: the host sees a JSON object that does not parse */
    }
    m[0] = LINK_MSG_CONTROL_REPLY;
    m[1] = p[1];
    m[2] = p[2];
    m[3] = status;
    link_put_u32(m + 4, (uint32_t)tick);
    memcpy(m + 8, reply, rlen);
    send_reliable(s, m, 8u + rlen, now_ms);
}

static void handle_heartbeat(rtd_session *s, const uint8_t *p, uint32_t now_ms)
{
    rtd_snapshot sn = snapshot(s);
    uint8_t m[11];
    (void)now_ms;
    m[0] = LINK_MSG_HEARTBEAT_ECHO;
    memcpy(m + 1, p + 1, 8);
    m[9] = (uint8_t)rtd_session_state(s);
    m[10] = link_fault_now(s, &sn);
    (void)link_send_dgram(&s->link, m, sizeof(m));
}

/* Fixed message lengths of the host's messages (docs/protocol.md, section 5); 0 = unknown. */
static size_t host_msg_len(uint8_t id, int *tail)
{
    *tail = 0;
    switch (id) {
    case LINK_MSG_HELLO: return 7u;
    case LINK_MSG_CONFIGURE: return 13u;
    case LINK_MSG_UPLOAD_BEGIN: return 15u;
    case LINK_MSG_UPLOAD_CHUNK: *tail = 1; return 8u;
    case LINK_MSG_UPLOAD_COMMIT: return 5u;
    case LINK_MSG_ARM: return 9u;
    case LINK_MSG_START: return 5u;
    case LINK_MSG_ABORT: return 2u;
    case LINK_MSG_STATUS_REQUEST: return 1u;
    case LINK_MSG_CONTROL: *tail = 1; return 4u;   /* ref u16 and at least one character */
    case LINK_MSG_HEARTBEAT: return 9u;
    default: return 0u;
    }
}

static void handle_message(rtd_session *s, const uint8_t *p, size_t n, uint32_t now_ms)
{
    int tail;
    size_t want;
    if (n == 0u) {
        return;
    }
    want = host_msg_len(p[0], &tail);
    if (want == 0u) {
        send_error(s, p[0], S_UNKNOWN_MESSAGE, 0u, now_ms);
        return;
    }
    if (n < want || (!tail && n != want)) {
        send_error(s, p[0], S_BAD_LENGTH, (uint32_t)n, now_ms);
        return;
    }
    if (p[0] == LINK_MSG_HELLO) {
        handle_hello(s, p, now_ms);
        return;
    }
    if (p[0] == LINK_MSG_HEARTBEAT) {
        handle_heartbeat(s, p, now_ms);
        return;
    }
    if (p[0] == LINK_MSG_ABORT) {
        handle_abort(s, now_ms);  /* an abort is honoured whatever else is wrong */
        return;
    }
    if (s->hello_ok != 1) {
        send_error(s, p[0], s->hello_ok < 0 ? S_VERSION_MISMATCH : S_BAD_STATE, 0u, now_ms);
        return;
    }
    switch (p[0]) {
    case LINK_MSG_CONFIGURE: handle_configure(s, p, now_ms); break;
    case LINK_MSG_UPLOAD_BEGIN: handle_upload_begin(s, p, now_ms); break;
    case LINK_MSG_UPLOAD_CHUNK: handle_upload_chunk(s, p, n, now_ms); break;
    case LINK_MSG_UPLOAD_COMMIT: handle_upload_commit(s, p, now_ms); break;
    case LINK_MSG_ARM: handle_arm(s, p, now_ms); break;
    case LINK_MSG_START: handle_start(s, p, now_ms); break;
    case LINK_MSG_STATUS_REQUEST: handle_status(s, now_ms); break;
    case LINK_MSG_CONTROL: handle_control(s, p, n, now_ms); break;
    default: break;
    }
}

void rtd_session_input(rtd_session *s, const uint8_t *data, size_t n, uint32_t now_ms)
{
    size_t off = 0;
    for (;;) {
        link_event_t ev;
        size_t used = 0;
        int got = link_input(&s->link, data + off, n - off, now_ms, &used, &ev);
        off += used;
        if (!got) {
            break;
        }
        if (ev.type == LINK_EV_RESET) {
            /* The host (re)connected: a new session, telemetry from now on. */
            s->hello_ok = 0;
            s->overflow = 0u;
            s->tele_next = __atomic_load_n(&s->sh->ring_head, __ATOMIC_ACQUIRE);
            outq_n = 0u;
            if (s->verbose) {
                fprintf(stderr, "piezoturn-rtd: host connected (session %08lx)\n",
                        (unsigned long)ev.nonce);
            }
        } else if (ev.type == LINK_EV_DATA || ev.type == LINK_EV_DGRAM) {
            uint8_t msg[LINK_MAX_PAYLOAD];
            size_t len = ev.len;
            memcpy(msg, ev.payload, len);  /* the payload is only valid until the next input */
            handle_message(s, msg, len, now_ms);
        }
    }
}

static void stream_telemetry(rtd_session *s)
{
    uint64_t head = __atomic_load_n(&s->sh->ring_head, __ATOMIC_ACQUIRE);
    uint64_t oldest = head > RTD_TELEMETRY_RING / 2u ? head - RTD_TELEMETRY_RING / 2u : 0u;
    if (s->decimation == 0u || s->link.state != LINK_UP) {
        s->tele_next = head;
        return;
    }
    while (s->tele_next < head && s->link.dgram_count < LINK_DGRAM_QUEUE) {
        uint8_t m[LINK_MAX_PAYLOAD];
        unsigned k = 0, count;
        uint64_t first, head2;
        if (s->tele_next < oldest) {
            /* The ring lapped the sender: the oldest unsent records are gone. */
            s->overflow += (uint32_t)(oldest - s->tele_next);
            s->tele_next = oldest;
        }
        first = s->tele_next;
        count = head - first > LINK_TELEMETRY_MAX_RECORDS ? LINK_TELEMETRY_MAX_RECORDS
                                                          : (unsigned)(head - first);
        for (k = 0; k < count; k++) {
            const rtd_record *r = &s->sh->ring[(first + k) & (RTD_TELEMETRY_RING - 1u)];
            uint8_t *q = m + LINK_TELEMETRY_HEADER_BYTES + k * LINK_TELEMETRY_RECORD_BYTES;
            link_put_u32(q, r->tick);
            link_put_f32(q + 4, r->phase_rev);
            link_put_f32(q + 8, r->setpoint_um);
            link_put_f32(q + 12, r->position_um);
            link_put_f32(q + 16, r->command_v);
            q[20] = r->fault;
            q[21] = r->flags;
            link_put_u16(q + 22, r->op_index);
        }
        head2 = __atomic_load_n(&s->sh->ring_head, __ATOMIC_ACQUIRE);
        if (head2 > first + RTD_TELEMETRY_RING / 2u) {
            continue;  /* overwritten while copying: counted as lost on the next pass */
        }
        m[0] = LINK_MSG_TELEMETRY;
        link_put_u32(m + 1, (uint32_t)first);
        link_put_u32(m + 5, s->overflow);
        link_put_u16(m + 9, s->decimation);
        m[11] = (uint8_t)count;
        if (link_send_dgram(&s->link, m, LINK_TELEMETRY_HEADER_BYTES
                                             + count * LINK_TELEMETRY_RECORD_BYTES) != LINK_OK) {
            return;
        }
        s->tele_next = first + count;
    }
}

void rtd_session_poll(rtd_session *s, uint32_t now_ms)
{
    int64_t now_ns = rtd_now_ns();
    uint32_t silent_ms = link_rx_silence_ms(&s->link, now_ms);
    rtd_snapshot sn;
    /* The loop measures host silence from this time stamp. */
    if (s->link.state == LINK_UP) {
        __atomic_store_n(&s->sh->last_rx_ns, now_ns - (int64_t)silent_ms * 1000000LL,
                         __ATOMIC_RELAXED);
    }
    flush_outq(s, now_ms);
    sn = snapshot(s);
    if (sn.configured && s->active_cfg_id != 0u && sn.fault != PT_FAULT_NONE
        && s->reported_fault == PT_FAULT_NONE) {
        uint8_t m[11];
        int32_t detail = sn.fault;
        s->reported_fault = sn.fault;
        if (sn.fault == PT_FAULT_LINK_SILENCE) {
            detail = (int32_t)((uint64_t)sn.silence_ticks_at_fault * (uint64_t)s->period_ns
                               / 1000000u);
        }
        m[0] = LINK_MSG_FAULT;
        m[1] = link_fault_now(s, &sn);
        m[2] = ST_SAFE;
        link_put_u32(m + 3, (uint32_t)sn.fault_tick);
        link_put_u32(m + 7, (uint32_t)detail);
        send_reliable(s, m, sizeof(m), now_ms);
        fprintf(stderr, "piezoturn-rtd: fault %s latched at tick %lu (detail %ld): safe state\n",
                pt_rt_fault_name(sn.fault), (unsigned long)sn.fault_tick, (long)detail);
    }
    stream_telemetry(s);
}

size_t rtd_session_output(rtd_session *s, uint8_t *out, size_t cap, uint32_t now_ms)
{
    size_t n = link_output(&s->link, out, cap, now_ms);
    flush_outq(s, now_ms);
    stream_telemetry(s);
    return n;
}
