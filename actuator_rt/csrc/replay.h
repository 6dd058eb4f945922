/* The replay files of the daemon's sim backend (piezoturn-rtd --replay, docs/daemon.md,
 * "Replaying a dry run").
 *
 * Input: per tick, the world of a dry run as its tick and its plant met it -- the encoder count,
 * the index latch and serial, the CNC's sync index and Z, and the force of the chip on the tool
 * -- so that the daemon runs its tick and its plant on exactly that world instead of its own
 * spindle and CNC.  Output: what the daemon's tick made of each record (the amplifier command
 * at full precision, done, the fault).  These two lists are the one description of both files:
 * the daemon reads and writes them field by field in this order, and the extension exports
 * them as LAYOUT["replay_in"] / LAYOUT["replay_out"] (names) with their types
 * (LAYOUT["replay_in_types"], ...), from which the host builds its records
 * (actuator_rt.replay).
 *
 * A file: a header of PT_REPLAY_HEADER_BYTES -- magic (4 bytes), version u16, bytes per record
 * u16, records u32, reserved u32 (0) -- then the records, every field little-endian.
 */
#ifndef PT_REPLAY_H
#define PT_REPLAY_H

#include <stdint.h>

#define PT_REPLAY_IN_MAGIC "PTRI"
#define PT_REPLAY_OUT_MAGIC "PTRO"
#define PT_REPLAY_VERSION 1u
#define PT_REPLAY_HEADER_BYTES 16u
#define PT_REPLAY_MAX_RECORDS 16777216u  /* 2^24 ticks: 56 min at 5 kHz */

/* X(name, type), type u32 or f64 */
#define PT_REPLAY_IN_FIELDS(X) \
    X(encoder_count, u32) \
    X(index_latch, u32) \
    X(index_serial, u32) \
    X(cnc_sync_index, u32) \
    X(z_mm, f64) \
    X(force_n, f64)

#define PT_REPLAY_OUT_FIELDS(X) \
    X(u_v, f64) \
    X(done, u32) \
    X(fault, u32)

typedef uint32_t pt_replay_u32;
typedef double pt_replay_f64;
enum { PT_REPLAY_SIZE_u32 = 4, PT_REPLAY_SIZE_f64 = 8 };

#define PT_REPLAY_MEMBER(name, type) pt_replay_##type name;
typedef struct { PT_REPLAY_IN_FIELDS(PT_REPLAY_MEMBER) } pt_replay_in;
typedef struct { PT_REPLAY_OUT_FIELDS(PT_REPLAY_MEMBER) } pt_replay_out;
#undef PT_REPLAY_MEMBER

#define PT_REPLAY_FIELD_BYTES(name, type) + PT_REPLAY_SIZE_##type
#define PT_REPLAY_IN_BYTES (0 PT_REPLAY_IN_FIELDS(PT_REPLAY_FIELD_BYTES))
#define PT_REPLAY_OUT_BYTES (0 PT_REPLAY_OUT_FIELDS(PT_REPLAY_FIELD_BYTES))

#endif
