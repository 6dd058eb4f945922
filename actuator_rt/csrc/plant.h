/* Non-linear plant simulator for software-in-the-loop runs: the line-by-line mirror of
 * actuator_rt/nonlinear_plant.py (NonlinearPlant.step; equations in docs/plant-model.md).
 *
 * One tick: amplifier (voltage clamp, current limit i = C(U) dU/dt), Bouc-Wen hysteresis,
 * z^-d (b1 z + b0)/(z^2 + a1 z + a0), force path, extra structural mode, sensor (noise from the
 * splitmix64/Box-Muller generator, quantization, range).  rt_plant_step applies the command of
 * tick k and leaves in ->out the plant at tick k + 1; rt_plant_reset leaves the reading of tick 0.
 *
 * Download block: RT_PLANT_BLOCK_LEN doubles in the order of RT_PLANT_FIELDS (flags are 0/1),
 * the derived numbers exactly as NonlinearPlant holds them: its attributes of the same names
 * (actuator_rt/rt.py packs the block by these names, which the extension exports).
 */
#ifndef RT_PLANT_H
#define RT_PLANT_H

#include "prng.h"
#include "rt_types.h"

#define RT_PLANT_FIELDS(X) \
    X(DT_S, dt_s) \
    X(DELAY_STEPS, delay_steps) \
    X(B1, b1) \
    X(B0, b0) \
    X(A1, a1) \
    X(A0, a0) \
    X(AMPLIFIER_ON, amplifier_on) \
    X(VOLTAGE_MIN_V, voltage_min_v) \
    X(VOLTAGE_MAX_V, voltage_max_v) \
    X(BIAS_V, bias_v) \
    X(CURRENT_LIMIT_A, current_limit_a) \
    X(C0_F, c0_f) \
    X(C_RISE_PER_V, c_rise_per_v) \
    X(HYSTERESIS_ON, hysteresis_on) \
    X(BW_ALPHA, bw_alpha) \
    X(BW_BETA, bw_beta) \
    X(BW_GAMMA, bw_gamma) \
    X(BW_N, bw_n) \
    X(HYS_SCALE_V, hys_scale_v) \
    X(HYS_WEIGHT_V, hys_weight_v) \
    X(FORCE_ON, force_on) \
    X(G1, g1) \
    X(G0, g0) \
    X(MODE_ON, mode_on) \
    X(MODE_GAIN, mode_gain) \
    X(E1, e1) \
    X(E0, e0) \
    X(C1, c1) \
    X(C0, c0) \
    X(NOISE_ON, noise_on) \
    X(QUANTIZATION_ON, quantization_on) \
    X(RANGE_ON, range_on) \
    X(NOISE_RMS_UM, noise_rms_um) \
    X(RESOLUTION_UM, resolution_um) \
    X(RANGE_UM, range_um)

enum {
#define RT_PLANT_ENUM(id, name) RT_PLANT_##id,
    RT_PLANT_FIELDS(RT_PLANT_ENUM)
#undef RT_PLANT_ENUM
    RT_PLANT_BLOCK_LEN
};
#define RT_PLANT_MAX_DELAY 50
#define RT_BOUC_WEN_RK4_SUBSTEPS 8

typedef struct {
    double position_um, sensor_um;
    int in_range;
    double amp_voltage_v, effective_voltage_v, current_a;
    int voltage_saturated, current_saturated;
} rt_plant_out;

typedef struct {
    /* parameters */
    double dt_s;
    int delay_steps;
    double b1, b0, a1, a0;
    int amplifier_on;
    double voltage_min_v, voltage_max_v, bias_v, current_limit_a, c0_f, c_rise_per_v;
    int hysteresis_on;
    double bw_alpha, bw_beta, bw_gamma, bw_n, hys_scale_v, hys_weight_v;
    int force_on;
    double g1, g0;
    int mode_on;
    double mode_gain, e1, e0, c1, c0;
    int noise_on, quantization_on, range_on;
    double noise_rms_um, resolution_um, range_um;
    uint64_t seed;
    /* state */
    double u_amp_v, z_hys;
    /* the last d + 2 hysteresis-affected voltages as a ring: v(k - j) = v_line[(v_head - j) mod
     * (d + 2)], so a tick writes one slot instead of shifting d + 2 */
    double v_line[RT_PLANT_MAX_DELAY + 2];
    int v_head;
    double y0_um, y1_um, f_prev_n, xf0_um, xf1_um, p0_um, p1_um, m0_um, m1_um;
    rt_prng rng;
    rt_plant_out out;
} rt_plant;

rt_status rt_plant_load(rt_plant *p, const double *w, size_t n, uint64_t seed);
void rt_plant_reset(rt_plant *p);
void rt_plant_step(rt_plant *p, double u_cmd_v, double force_n);
double rt_bouc_wen_step(double z, double dx, double alpha, double beta, double gamma, double n);

#endif
