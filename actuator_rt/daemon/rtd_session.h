/* rtd_session - the daemon's side of the host link, and its mailbox to the real-time loop.
 *
 * The session runs in the I/O thread: it feeds received bytes to the link state machine
 * (csrc/link.c), answers the messages of docs/protocol.md (hello and the dictionary check,
 * chunked idempotent uploads, configure with the CRC echo, arm/start/abort, status,
 * heartbeat echo), reports latched faults and streams telemetry.
 *
 * The real-time thread runs the tick (csrc/rt_tick.c) on the live pt_rt.  The two meet in
 * rtd_shared: requests from the session are posted under a mutex, which the real-time thread
 * only ever try-locks once per tick (rtd_loop_tick), so it never waits for the I/O thread;
 * when the lock is busy the exchange happens a tick later.  Telemetry records go through a
 * single-producer ring with atomic indices; the newest records overwrite the oldest unsent
 * ones, which the reader counts as overflow.
 */
#ifndef RTD_SESSION_H
#define RTD_SESSION_H

#include <pthread.h>
#include <stddef.h>
#include <stdint.h>

#include "cut.h"
#include "link.h"
#include "plant.h"
#include "rt_tick.h"
#include "rtd_backend.h"
#include "rtd_clock.h"

/* ---- the configuration blob (blob_kind config), layout defined here, docs/daemon.md ------ */
#define RTD_CFG_MAGIC "PTCF"
#define RTD_CFG_VERSION 1u
#define RTD_CFG_HEADER_BYTES 12u
#define RTD_CFG_BLOCK_HEADER_BYTES 8u
enum {
    RTD_BLK_LOOP = 1,       /* PT_RT_CFG_BLOCK_LEN values (pt_rt_configure) */
    RTD_BLK_FEEDBACK = 2,   /* kind = rt_ctrl_kind (1 PID, 2 RST, 3 state feedback) */
    RTD_BLK_ZPETC = 3,
    RTD_BLK_REPETITIVE = 4,
    RTD_BLK_PLANT = 5,      /* sim backend: RT_PLANT_BLOCK_LEN values + the noise seed */
    RTD_BLK_OPTIONS = 6,    /* [repetitive mode] (PT_REP_LEARN_*); optional */
    RTD_BLK_CUT = 7         /* sim backend, optional: the workpiece -- PT_CUT_CFG_BLOCK_LEN
                             * values (csrc/cut.h) then the blank's radius, eccentricity (mm)
                             * and eccentricity phase (deg): pt_cut_blank_ring */
};
#define RTD_MAX_CFG_VALUES 2048u
#define RTD_CUT_BLANK_VALUES 3u

typedef struct {
    double loop[PT_RT_CFG_BLOCK_LEN];
    int fb_kind;
    size_t fb_n, z_n, rep_n;
    double fb[512], z[128], rep[16];
    int have_z, have_rep, have_plant, have_options, have_cut;
    int rep_mode;
    double plant[RT_PLANT_BLOCK_LEN];
    uint64_t plant_seed;
    double cut[PT_CUT_CFG_BLOCK_LEN];
    double cut_blank[RTD_CUT_BLANK_VALUES];   /* radius mm, eccentricity mm, its phase deg */
} rtd_cfg_blob;

/* Decodes a configuration blob; 0 or -1 with a reason in err. */
int rtd_cfg_decode(rtd_cfg_blob *c, const uint8_t *blob, size_t len, char *err, size_t cap);

/* ---- the loop's side of the mailbox --------------------------------------------------- */
#define RTD_TELEMETRY_RING 8192u  /* records; a power of two */
#define RTD_MAX_BLOB_BYTES 32768u
#define RTD_SCHED_MAX_BYTES (PT_SCHEDULE_HEADER_SIZE + PT_SCHEDULE_MAX_OPS * PT_OP_PACKED_SIZE)

enum { RTD_REQ_NONE = 0, RTD_REQ_CONFIGURE, RTD_REQ_CLEAR, RTD_REQ_START, RTD_REQ_STOP };

typedef struct {
    uint32_t tick;
    float phase_rev, setpoint_um, position_um, command_v;
    uint8_t fault, flags;
    uint16_t op_index;     /* the player's current op (saturated at 65535) */
} rtd_record;

/* What the loop publishes after every exchange. */
typedef struct {
    uint64_t tick;
    int configured;
    int fault;            /* pt_fault_code latched */
    uint32_t fault_mask;
    int safe_state;       /* pt_safe_state */
    int done;
    uint32_t op_index, n_ops;
    int homed;
    double setpoint_um, sensor_um, amp_cmd_v, speed_rps;
    uint32_t silence_ticks_at_fault;  /* host silence when link_silence latched, ticks */
    uint64_t fault_tick;
    uint64_t overruns, missed_ticks;
    uint64_t stalls, caught_up_ticks;
    int64_t max_latency_ns;
} rtd_snapshot;

typedef struct {
    pthread_mutex_t lock;
    /* request from the session (I/O thread) */
    int req;
    uint32_t req_seq, ack_seq;
    int req_status;
    const rtd_cfg_blob *staged;    /* RTD_REQ_CONFIGURE: a checked configuration */
    rtd_backend_cfg staged_bcfg;
    uint8_t sched[RTD_SCHED_MAX_BYTES];
    size_t sched_len;              /* RTD_REQ_START */
    int abort_latched;             /* host abort / shutdown: host_abort into the tick */
    uint32_t link_timeout_ticks;   /* 0 = off */
    uint32_t decimation;           /* telemetry every N-th tick, 0 = off */
    int hist_request;              /* ask for a copy of the histogram */
    uint32_t hist_seq;
    rtd_hist hist_copy;
    /* published by the loop */
    rtd_snapshot snap;
    /* host silence: the I/O thread stores the time of the last valid frame */
    int64_t last_rx_ns;
    /* telemetry ring: written by the loop only */
    rtd_record ring[RTD_TELEMETRY_RING];
    uint64_t ring_head;            /* records written so far (atomic) */
    int quit;                      /* the loop thread stops (atomic) */
} rtd_shared;

void rtd_shared_init(rtd_shared *sh);

/* State the real-time thread keeps. */
typedef struct {
    pt_rt rt;
    rtd_backend *backend;
    rtd_shared *sh;
    rtd_hist hist;
    int64_t period_ns;
    int64_t stall_fault_ns;       /* a tick later than this latches deadline_overrun (0 = never) */
    uint32_t link_timeout_ticks;
    uint32_t decimation;
    int abort_latched;
    int configured;
    uint64_t seq;                 /* telemetry records written */
    int last_fault;
    uint32_t silence_at_fault;
    uint64_t fault_tick;
    uint32_t n_ops;
    /* a request applied, its answer published at the end of the tick */
    int pending;
    uint32_t pending_seq;
    int pending_status;
} rtd_loop;

void rtd_loop_init(rtd_loop *l, rtd_shared *sh, rtd_backend *b, int64_t period_ns,
                   int64_t stall_fault_ns);
/* One tick: the mailbox exchange (when the lock is free), backend inputs, pt_rt_tick, backend
 * outputs, telemetry.  `late_ns` is how late this tick started (wake-up latency, or the time
 * lost to skipped deadlines). */
void rtd_loop_tick(rtd_loop *l, int64_t now_ns, int64_t late_ns);

/* ---- the session (I/O thread) ---------------------------------------------------------- */
#define RTD_UPLOAD_SLOTS 2u
#define RTD_COMMIT_HISTORY 16u

typedef struct {
    uint32_t id;            /* 0 = free */
    uint8_t kind;
    uint32_t total, crc;
    uint8_t chunk_bytes;
    uint16_t chunk_count, received;
    uint8_t have[(RTD_MAX_BLOB_BYTES + 7u) / 8u];
    uint8_t data[RTD_MAX_BLOB_BYTES];
    uint32_t age;
} rtd_upload;

typedef struct {
    uint32_t id;
    uint8_t kind, status;
    uint16_t chunks_received, chunk_count;
    uint32_t crc;
} rtd_commit;

/* A command of the control channel given over the link (message `control`): writes a one-line
 * JSON answer into reply; returns 0 when the command was understood and applied. */
typedef int (*rtd_control_fn)(void *ctx, const char *line, char *reply, size_t cap);

/* Waits in rtd_session_request are spent here when set (single-threaded use: a fuzz target or
 * a test runs the loop's tick itself); NULL: sleep, the real-time thread applies the request. */
typedef void (*rtd_loop_driver_fn)(void *ctx);

typedef struct {
    link_t link;
    rtd_shared *sh;
    rtd_backend *backend;
    int64_t period_ns;
    int verbose;
    /* session */
    int hello_ok;
    int state;                   /* protocol `states` as set by the session (idle..running) */
    uint16_t timeout_ms;
    uint16_t decimation;
    uint32_t overflow;           /* telemetry records lost this session */
    uint64_t tele_next;          /* next record sequence number to send */
    int reported_fault;          /* pt fault code already reported */
    /* uploads */
    rtd_upload up[RTD_UPLOAD_SLOTS];
    uint32_t up_age;
    rtd_commit hist[RTD_COMMIT_HISTORY];
    unsigned hist_n, hist_next;
    /* the latest committed blob of each kind */
    uint8_t cfg_blob[RTD_MAX_BLOB_BYTES];
    uint32_t cfg_len, cfg_id, cfg_crc;
    uint8_t sched_blob[RTD_SCHED_MAX_BYTES];
    uint32_t sched_len, sched_id, sched_crc;
    /* what is active / armed */
    uint32_t active_cfg_id, active_cfg_crc;
    uint32_t armed_id, armed_crc, running_crc;
    uint32_t sched_ops;
    int64_t start_ns;
    char last_error[160];
    rtd_control_fn control;      /* NULL: `control` messages are refused */
    void *control_ctx;
    rtd_loop_driver_fn loop_driver;
    void *loop_driver_ctx;
} rtd_session;

int rtd_session_init(rtd_session *s, rtd_shared *sh, rtd_backend *b, int64_t period_ns,
                     uint32_t now_ms);
/* Feed bytes from the port and handle what they deliver. */
void rtd_session_input(rtd_session *s, const uint8_t *data, size_t n, uint32_t now_ms);
/* Housekeeping after input: faults to report, telemetry, host-silence time stamp. */
void rtd_session_poll(rtd_session *s, uint32_t now_ms);
/* Bytes due on the port (whole frames), at most cap. */
size_t rtd_session_output(rtd_session *s, uint8_t *out, size_t cap, uint32_t now_ms);
/* The protocol state (`states`) the daemon is in now. */
int rtd_session_state(const rtd_session *s);
/* Posts a request to the loop and waits for it to be applied (at most timeout_ms). */
int rtd_session_request(rtd_session *s, int req, int timeout_ms);
/* Protocol fault code (`faults`) of a pt_fault_code. */
uint8_t rtd_fault_to_link(int pt_fault, int abort_latched);
uint32_t rtd_crc32(const uint8_t *data, size_t n);

#endif
