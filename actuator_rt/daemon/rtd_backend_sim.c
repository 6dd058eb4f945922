/* The sim backend: the actuator plant simulator (csrc/plant.c) and a quadrature encoder with
 * index pulse, in process.  The spindle turns at the speed the CNC side sets over the control
 * channel ("speed_rpm 1280"); the same channel sets the CNC's sync index, e-stop, a sensor
 * failure, the cutting force and dropped index pulses (fault injection).
 *
 * Encoder: count n = floor(angle_rev * counts_per_rev) modulo 2^32, the latch is the count of
 * the cell whose lower edge is the index mark, the serial counts index pulses (the contract of
 * csrc/tracker.h, as actuator_rt/encoder_sim.py).
 */
#define _POSIX_C_SOURCE 200809L

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "plant.h"
#include "rtd_backend.h"

typedef struct {
    /* real-time thread only */
    rt_plant plant;
    int have_plant;
    double plant_block[RT_PLANT_BLOCK_LEN];
    uint64_t plant_seed;
    double dt_s;
    uint32_t cpr;
    double angle_rev;
    double speed_rpm_now;
    int64_t cell;
    int have_cell;
    uint32_t latch, serial;
    double position_at_read_um;  /* true tool position at the start of the tick */
    /* set by the control channel (I/O thread), read by the real-time thread: atomics */
    double speed_rpm;        /* target spindle speed, rpm (+ = the encoder counts up) */
    double accel_rpm_per_s;  /* 0: speed changes at once */
    double force_n;          /* force at the tool, N */
    uint32_t sync_index;     /* highest sync point the CNC has reached */
    int estop;
    int sensor_fault;        /* 1: the sensor reports out of range */
    int drop_index;          /* 1: index pulses are not delivered */
} sim_ctx;

static sim_ctx sim;

static double load_d(double *p)
{
    double v;
    __atomic_load(p, &v, __ATOMIC_RELAXED);
    return v;
}

static void store_d(double *p, double v)
{
    __atomic_store(p, &v, __ATOMIC_RELAXED);
}

static int sim_configure(rtd_backend *b, const rtd_backend_cfg *cfg)
{
    sim_ctx *s = (sim_ctx *)b->ctx;
    if (cfg->plant_block == NULL || !(cfg->dt_s > 0.0) || cfg->counts_per_rev < 4u) {
        return -1;
    }
    /* The same plant keeps its state across a reconfiguration (the tool does not jump). */
    if (!s->have_plant || s->plant_seed != cfg->plant_seed
        || memcmp(s->plant_block, cfg->plant_block, sizeof(s->plant_block)) != 0) {
        if (rt_plant_load(&s->plant, cfg->plant_block, RT_PLANT_BLOCK_LEN, cfg->plant_seed)
            != RT_OK) {
            return -1;
        }
        memcpy(s->plant_block, cfg->plant_block, sizeof(s->plant_block));
        s->plant_seed = cfg->plant_seed;
        s->have_plant = 1;
    }
    if (s->cpr != cfg->counts_per_rev) {
        s->cpr = cfg->counts_per_rev;
        s->have_cell = 0;
    }
    s->dt_s = cfg->dt_s;
    return 0;
}

static int64_t floordiv(int64_t a, int64_t b)
{
    int64_t q = a / b;
    return (a % b != 0 && a < 0) ? q - 1 : q;
}

static void sim_encoder(sim_ctx *s)
{
    const int64_t cpr = (int64_t)s->cpr;
    int64_t cell = (int64_t)floor(s->angle_rev * (double)cpr);
    if (s->have_cell && cell != s->cell && !__atomic_load_n(&s->drop_index, __ATOMIC_RELAXED)) {
        int64_t lo = cell < s->cell ? cell : s->cell;
        int64_t hi = cell < s->cell ? s->cell : cell;
        /* index k is passed when the boundary at cell k * cpr is crossed: lo < k cpr <= hi */
        int64_t k_first = floordiv(lo, cpr) + 1;
        int64_t k_last = floordiv(hi, cpr);
        if (k_first <= k_last) {
            int64_t k = cell > s->cell ? k_last : k_first;  /* the last one crossed */
            s->latch = (uint32_t)(uint64_t)(k * cpr);
            s->serial += (uint32_t)(k_last - k_first + 1);
        }
    }
    s->cell = cell;
    s->have_cell = 1;
}

static void sim_read_inputs(rtd_backend *b, pt_tick_in *in)
{
    sim_ctx *s = (sim_ctx *)b->ctx;
    if (s->cpr >= 4u) {
        sim_encoder(s);
    }
    in->encoder_count = (uint32_t)(uint64_t)s->cell;
    in->index_latch = s->latch;
    in->index_serial = s->serial;
    if (s->have_plant) {
        in->sensor_um = s->plant.out.sensor_um;
        in->sensor_in_range = s->plant.out.in_range;
        s->position_at_read_um = s->plant.out.position_um;
    } else {
        in->sensor_um = 0.0;
        in->sensor_in_range = 1;
        s->position_at_read_um = 0.0;
    }
    if (__atomic_load_n(&s->sensor_fault, __ATOMIC_RELAXED)) {
        in->sensor_in_range = 0;
    }
    in->cnc_sync_index = __atomic_load_n(&s->sync_index, __ATOMIC_RELAXED);
    in->estop = __atomic_load_n(&s->estop, __ATOMIC_RELAXED);
}

static void sim_write_outputs(rtd_backend *b, const pt_tick_out *out)
{
    sim_ctx *s = (sim_ctx *)b->ctx;
    double target = load_d(&s->speed_rpm), accel = load_d(&s->accel_rpm_per_s);
    if (s->have_plant) {
        rt_plant_step(&s->plant, out->amp_cmd_v, load_d(&s->force_n));
    }
    if (s->dt_s > 0.0) {
        if (accel > 0.0) {
            double step = accel * s->dt_s;
            double d = target - s->speed_rpm_now;
            s->speed_rpm_now += d > step ? step : (d < -step ? -step : d);
        } else {
            s->speed_rpm_now = target;
        }
        s->angle_rev += s->speed_rpm_now / 60.0 * s->dt_s;
    }
}

static int parse_flag(const char *v, int *out)
{
    char *end;
    long x = strtol(v, &end, 10);
    if (end == v || (x != 0 && x != 1)) {
        return -1;
    }
    *out = (int)x;
    return 0;
}

static int sim_control(rtd_backend *b, const char *line, char *reply, size_t cap)
{
    sim_ctx *s = (sim_ctx *)b->ctx;
    char key[32];
    char val[64];
    char *end;
    int n = sscanf(line, "%31s %63s", key, val);
    if (n == 1 && strcmp(key, "sim_state") == 0) {
        snprintf(reply, cap,
                 "{\"event\": \"sim_state\", \"speed_rpm\": %.6g, \"sync_index\": %u, "
                 "\"estop\": %d, \"sensor_fault\": %d, \"force_n\": %.6g, \"drop_index\": %d}",
                 load_d(&s->speed_rpm), __atomic_load_n(&s->sync_index, __ATOMIC_RELAXED),
                 __atomic_load_n(&s->estop, __ATOMIC_RELAXED),
                 __atomic_load_n(&s->sensor_fault, __ATOMIC_RELAXED), load_d(&s->force_n),
                 __atomic_load_n(&s->drop_index, __ATOMIC_RELAXED));
        return 0;
    }
    if (n != 2) {
        snprintf(reply, cap, "{\"event\": \"error\", \"error\": \"expected: NAME VALUE\"}");
        return -1;
    }
    if (strcmp(key, "speed_rpm") == 0 || strcmp(key, "accel_rpm_per_s") == 0
        || strcmp(key, "force_n") == 0) {
        double x = strtod(val, &end);
        if (end == val || !(x == x) || x - x != 0.0
            || (strcmp(key, "accel_rpm_per_s") == 0 && x < 0.0)) {
            snprintf(reply, cap, "{\"event\": \"error\", \"error\": \"%s: bad number\"}", key);
            return -1;
        }
        store_d(key[0] == 's' ? &s->speed_rpm : key[0] == 'a' ? &s->accel_rpm_per_s : &s->force_n,
                x);
    } else if (strcmp(key, "sync") == 0) {
        unsigned long x = strtoul(val, &end, 10);
        if (end == val || x > 0xFFFFFFFFul) {
            snprintf(reply, cap, "{\"event\": \"error\", \"error\": \"sync: bad index\"}");
            return -1;
        }
        __atomic_store_n(&s->sync_index, (uint32_t)x, __ATOMIC_RELAXED);
    } else if (strcmp(key, "estop") == 0 || strcmp(key, "sensor_fault") == 0
               || strcmp(key, "drop_index") == 0) {
        int f;
        if (parse_flag(val, &f) != 0) {
            snprintf(reply, cap, "{\"event\": \"error\", \"error\": \"%s: expected 0 or 1\"}", key);
            return -1;
        }
        __atomic_store_n(key[0] == 'e' ? &s->estop : key[0] == 's' ? &s->sensor_fault
                                                                    : &s->drop_index,
                         f, __ATOMIC_RELAXED);
    } else {
        snprintf(reply, cap, "{\"event\": \"error\", \"error\": \"unknown sim input %s\"}", key);
        return -1;
    }
    snprintf(reply, cap, "{\"event\": \"ok\", \"set\": \"%s\", \"value\": \"%s\"}", key, val);
    return 0;
}

static void sim_close(rtd_backend *b)
{
    (void)b;
}

static double sim_tool_position_um(rtd_backend *b)
{
    return ((sim_ctx *)b->ctx)->position_at_read_um;
}

int rtd_backend_sim_open(rtd_backend *b)
{
    memset(&sim, 0, sizeof(sim));
    b->name = "sim";
    b->ctx = &sim;
    b->simulated_clock = 1;   /* the plant and the spindle only move when the loop ticks */
    b->configure = sim_configure;
    b->read_inputs = sim_read_inputs;
    b->write_outputs = sim_write_outputs;
    b->control = sim_control;
    b->close = sim_close;
    b->tool_position_um = sim_tool_position_um;
    return 0;
}
