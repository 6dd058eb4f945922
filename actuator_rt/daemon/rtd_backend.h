/* rtd_backend - the I/O backend interface of piezoturn-rtd.
 *
 * A backend is the daemon's connection to the machine: once per tick the loop asks it for the
 * inputs of the tick (encoder count, index latch and serial, sensor reading and in-range flag,
 * the CNC's sync index, e-stop) and afterwards hands it the tick's outputs (the amplifier
 * command).  The loop itself fills in what only it knows (host silence, deadline overrun, the
 * host abort).
 *
 * Backends in this build: "sim" (rtd_backend_sim.c: plant simulator, encoder and workpiece in
 * process; spindle speed, sync index, the CNC's tool position, e-stop and sensor faults set over
 * its control channel by the CNC side; or, with --replay, the recorded world of a dry run).  A DAQ or FPGA backend implements the same five
 * functions (docs/daemon.md):
 *
 *   prepare       optional (NULL): from the I/O thread, when the host configures, before the
 *                 configuration is handed to the loop: the slow work of a configuration
 *                 (the sim backend allocates and fills the workpiece grid here).  Returns 0,
 *                 or -1 with a reason in err.  It never touches what the real-time thread
 *                 uses: the loop takes the prepared state in `configure`.
 *
 *   configure     at a tick boundary, in the real-time thread, after the host activated a
 *                 configuration: bounded work only (copy numbers, reset counters).
 *   read_inputs   at the start of every tick, real-time thread: read the latched encoder
 *                 registers and the ADC, fill the pt_tick_in fields listed above.  No blocking,
 *                 no allocation; a memory-mapped read or a short ioctl at most.
 *   write_outputs at the end of every tick, real-time thread: send out->amp_cmd_v to the
 *                 amplifier (V relative to the bias).  The hardware must hold the last value
 *                 written: that is how the safe (retracted) command stays in place after the
 *                 daemon has stopped.
 *   control       from the I/O thread, not real-time: one text command of the backend's
 *                 control channel ("speed_rpm 1280"); writes a one-line answer.  Returns 0 when
 *                 understood.  Hardware backends may accept none.
 *   close         at exit, after the last tick.
 *   tool_position_um  optional (NULL for hardware): the true tool position at the start of the
 *                 tick, um, which a simulator knows; telemetry then carries it instead of the
 *                 sensor reading (real-time thread, after read_inputs).
 *
 * `simulated_clock` says whose time the ticks are.  0 (hardware): the machine moves on whether
 * or not the daemon ticks, so a late tick is a wrong set-point on the part: deadlines missed are
 * skipped and a tick starting more than --stall-fault-us late (default 2 ms) latches
 * deadline_overrun.  1 (a simulator): the backend's world (plant, encoder, spindle) advances
 * only with the ticks, so a stall of the host hurts nothing: the loop runs the ticks it missed
 * back to back (simulated time keeps pace with the wall clock, which the host and the CNC
 * follow), counts the stall and never faults on it unless --stall-fault-us is given.
 *
 * Between the I/O thread (control) and the real-time thread (the others) a backend shares
 * state only through atomic loads and stores.
 */
#ifndef RTD_BACKEND_H
#define RTD_BACKEND_H

#include <stddef.h>
#include <stdint.h>

#include "rt_tick.h"

/* What a backend learns from the active configuration. */
typedef struct {
    double dt_s;                   /* tick period, s */
    uint32_t counts_per_rev;       /* spindle encoder counts per revolution (4 x lines) */
    const double *plant_block;     /* sim: RT_PLANT_BLOCK_LEN values (csrc/plant.h), or NULL */
    uint64_t plant_seed;           /* sim: noise seed of the plant */
    const double *cut_block;       /* sim: PT_CUT_CFG_BLOCK_LEN values (csrc/cut.h), or NULL:
                                    * no workpiece, no cutting force */
    const double *cut_blank;       /* sim: the blank's radius, eccentricity (mm) and its phase
                                    * (deg): csrc/cut.h pt_cut_blank_ring */
} rtd_backend_cfg;

typedef struct rtd_backend rtd_backend;
struct rtd_backend {
    const char *name;
    void *ctx;
    int simulated_clock;           /* 1: ticks are simulated time (see above); 0: hardware */
    int (*prepare)(rtd_backend *b, const rtd_backend_cfg *cfg, char *err, size_t cap);
    int (*configure)(rtd_backend *b, const rtd_backend_cfg *cfg);
    void (*read_inputs)(rtd_backend *b, pt_tick_in *in);
    void (*write_outputs)(rtd_backend *b, const pt_tick_out *out);
    int (*control)(rtd_backend *b, const char *line, char *reply, size_t cap);
    void (*close)(rtd_backend *b);
    double (*tool_position_um)(rtd_backend *b);
};

/* Opens the sim backend into *b; returns 0. */
int rtd_backend_sim_open(rtd_backend *b);

/* The sim backend replays a recorded world (csrc/replay.h) instead of its spindle and CNC:
 * reads the whole file at start-up (before the real-time thread starts); 0, or -1 with the
 * reason in err.  Every configuration restarts the record at its first tick. */
int rtd_backend_sim_replay(rtd_backend *b, const char *path, char *err, size_t cap);

/* Writes what the tick made of the records played since the last configuration (csrc/
 * replay.h, output file), after the real-time thread has stopped; 0 or -1 with a reason. */
int rtd_backend_sim_replay_save(rtd_backend *b, const char *path, char *err, size_t cap);

#endif
