#include <math.h>

#include "plant.h"

static int flag(double v)
{
    return v != 0.0;
}

rt_status rt_plant_load(rt_plant *p, const double *w, size_t n, uint64_t seed)
{
    if (n != RT_PLANT_BLOCK_LEN) {
        return RT_ERR_SIZE;
    }
    if (!rt_all_finite(w, n)) {
        return RT_ERR_VALUE;
    }
    if (!(w[RT_PLANT_DT_S] > 0.0) || w[RT_PLANT_DELAY_STEPS] < 0.0
        || w[RT_PLANT_DELAY_STEPS] > (double)RT_PLANT_MAX_DELAY
        || w[RT_PLANT_DELAY_STEPS] != (double)(int)w[RT_PLANT_DELAY_STEPS]
        || !(w[RT_PLANT_CURRENT_LIMIT_A] > 0.0) || !(w[RT_PLANT_C0_F] > 0.0)
        || (flag(w[RT_PLANT_HYSTERESIS_ON])
            && (!(w[RT_PLANT_BW_ALPHA] > 0.0) || !(w[RT_PLANT_HYS_SCALE_V] > 0.0)))
        || w[RT_PLANT_BW_N] < 1.0) {
        return RT_ERR_VALUE;
    }
    p->dt_s = w[RT_PLANT_DT_S];
    p->delay_steps = (int)w[RT_PLANT_DELAY_STEPS];
    p->b1 = w[RT_PLANT_B1];
    p->b0 = w[RT_PLANT_B0];
    p->a1 = w[RT_PLANT_A1];
    p->a0 = w[RT_PLANT_A0];
    p->amplifier_on = flag(w[RT_PLANT_AMPLIFIER_ON]);
    p->voltage_min_v = w[RT_PLANT_VOLTAGE_MIN_V];
    p->voltage_max_v = w[RT_PLANT_VOLTAGE_MAX_V];
    p->bias_v = w[RT_PLANT_BIAS_V];
    p->current_limit_a = w[RT_PLANT_CURRENT_LIMIT_A];
    p->c0_f = w[RT_PLANT_C0_F];
    p->c_rise_per_v = w[RT_PLANT_C_RISE_PER_V];
    p->hysteresis_on = flag(w[RT_PLANT_HYSTERESIS_ON]);
    p->bw_alpha = w[RT_PLANT_BW_ALPHA];
    p->bw_beta = w[RT_PLANT_BW_BETA];
    p->bw_gamma = w[RT_PLANT_BW_GAMMA];
    p->bw_n = w[RT_PLANT_BW_N];
    p->hys_scale_v = w[RT_PLANT_HYS_SCALE_V];
    p->hys_weight_v = w[RT_PLANT_HYS_WEIGHT_V];
    p->force_on = flag(w[RT_PLANT_FORCE_ON]);
    p->g1 = w[RT_PLANT_G1];
    p->g0 = w[RT_PLANT_G0];
    p->mode_on = flag(w[RT_PLANT_MODE_ON]);
    p->mode_gain = w[RT_PLANT_MODE_GAIN];
    p->e1 = w[RT_PLANT_E1];
    p->e0 = w[RT_PLANT_E0];
    p->c1 = w[RT_PLANT_C1];
    p->c0 = w[RT_PLANT_C0];
    p->noise_on = flag(w[RT_PLANT_NOISE_ON]);
    p->quantization_on = flag(w[RT_PLANT_QUANTIZATION_ON]);
    p->range_on = flag(w[RT_PLANT_RANGE_ON]);
    p->noise_rms_um = w[RT_PLANT_NOISE_RMS_UM];
    p->resolution_um = w[RT_PLANT_RESOLUTION_UM];
    p->range_um = w[RT_PLANT_RANGE_UM];
    p->seed = seed;
    rt_plant_reset(p);
    return RT_OK;
}

/* Stage 6: noise, quantization, range.  Draws exactly one normal deviate if noise is on. */
static double sense(rt_plant *p, double position_um, int *in_range)
{
    double x = position_um;
    if (p->noise_on) {
        x = x + p->noise_rms_um * rt_prng_gauss(&p->rng);
    }
    if (p->quantization_on && p->resolution_um > 0.0) {
        x = floor(x / p->resolution_um + 0.5) * p->resolution_um;
    }
    *in_range = 1;
    if (p->range_on) {
        if (x > p->range_um) {
            x = p->range_um;
            *in_range = 0;
        } else if (x < -p->range_um) {
            x = -p->range_um;
            *in_range = 0;
        }
    }
    return x;
}

void rt_plant_reset(rt_plant *p)
{
    int j;
    p->u_amp_v = 0.0;
    p->z_hys = 0.0;
    for (j = 0; j < RT_PLANT_MAX_DELAY + 2; ++j) {
        p->v_line[j] = 0.0;
    }
    p->v_head = 0;
    p->y0_um = p->y1_um = p->f_prev_n = p->xf0_um = p->xf1_um = 0.0;
    p->p0_um = p->p1_um = p->m0_um = p->m1_um = 0.0;
    rt_prng_seed(&p->rng, p->seed);
    p->out.position_um = 0.0;
    p->out.sensor_um = sense(p, 0.0, &p->out.in_range);
    p->out.amp_voltage_v = 0.0;
    p->out.effective_voltage_v = 0.0;
    p->out.current_a = 0.0;
    p->out.voltage_saturated = 0;
    p->out.current_saturated = 0;
}

/* Solve dz/dxi = s alpha - rho z exactly over travel. */
static double bw_advance(double z, double travel, double s, double rho, double alpha)
{
    double e = exp(-rho * travel);
    double phi = rho == 0.0 ? travel : -expm1(-rho * travel) / rho;
    return z * e + s * alpha * phi;
}

static double bw_slope(double z, double s, double alpha, double beta, double gamma, double n)
{
    double az = fabs(z);
    return s * alpha - beta * pow(az, n - 1.0) * z - s * gamma * pow(az, n);
}

double rt_bouc_wen_step(double z, double dx, double alpha, double beta, double gamma, double n)
{
    double s, travel;
    int i;
    if (dx == 0.0) {
        return z;
    }
    s = dx > 0.0 ? 1.0 : -1.0;
    travel = fabs(dx);
    if (n != 1.0) {
        double h = travel / RT_BOUC_WEN_RK4_SUBSTEPS;
        for (i = 0; i < RT_BOUC_WEN_RK4_SUBSTEPS; ++i) {
            double k1 = bw_slope(z, s, alpha, beta, gamma, n);
            double k2 = bw_slope(z + 0.5 * h * k1, s, alpha, beta, gamma, n);
            double k3 = bw_slope(z + 0.5 * h * k2, s, alpha, beta, gamma, n);
            double k4 = bw_slope(z + h * k3, s, alpha, beta, gamma, n);
            z = z + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4);
        }
        return z;
    }
    if (z * s < 0.0) {
        /* moving towards z = 0 (rho = beta - gamma): find where it gets there */
        double rho = beta - gamma;
        double az = fabs(z);
        double travel0;
        if (rho == 0.0) {
            travel0 = az / alpha;
        } else {
            double q = rho * az / alpha;
            travel0 = q > -1.0 ? log1p(q) / rho : HUGE_VAL;
        }
        if (travel <= travel0) {
            return bw_advance(z, travel, s, rho, alpha);
        }
        z = 0.0;
        travel = travel - travel0;
    }
    return bw_advance(z, travel, s, beta + gamma, alpha);
}

void rt_plant_step(rt_plant *p, double u_cmd_v, double force_n)
{
    const double dt = p->dt_s;
    const double u_prev = p->u_amp_v;
    const int len = p->delay_steps + 2;   /* slots of the voltage ring */
    double u = u_cmd_v;
    double du, current_a, v, y_next, f, xf_next, p_next, position;
    int v_sat = 0, i_sat = 0, at_d, at_d1;
    double c_f = p->c0_f * (1.0 + p->c_rise_per_v * (p->bias_v + u_prev));

    /* 1. amplifier */
    if (p->amplifier_on) {
        double du_max;
        /* at the rail counts: the controllers clamp their command to this range, so a loop
         * asking for more than the amplifier gives sends the rail itself */
        if (u >= p->voltage_max_v) {
            u = p->voltage_max_v;
            v_sat = 1;
        } else if (u <= p->voltage_min_v) {
            u = p->voltage_min_v;
            v_sat = 1;
        }
        du_max = p->current_limit_a * dt / c_f;
        du = u - u_prev;
        if (du > du_max) {
            du = du_max;
            i_sat = 1;
        } else if (du < -du_max) {
            du = -du_max;
            i_sat = 1;
        }
        u = u_prev + du;
    }
    du = u - u_prev;
    current_a = c_f * du / dt;
    p->u_amp_v = u;

    /* 2. hysteresis */
    if (p->hysteresis_on) {
        p->z_hys = rt_bouc_wen_step(p->z_hys, du / p->hys_scale_v, p->bw_alpha, p->bw_beta,
                                    p->bw_gamma, p->bw_n);
        v = u - p->hys_weight_v * p->z_hys;
    } else {
        v = u;
    }

    /* 3. linear dynamics on v(k - d) and v(k - d - 1): with d + 2 slots those are the two after
     * the newest (the next ones the ring overwrites) */
    p->v_head = p->v_head + 1 == len ? 0 : p->v_head + 1;
    p->v_line[p->v_head] = v;
    at_d1 = p->v_head + 1 == len ? 0 : p->v_head + 1;   /* v(k - d - 1) */
    at_d = at_d1 + 1 == len ? 0 : at_d1 + 1;           /* v(k - d) */
    y_next = -p->a1 * p->y0_um - p->a0 * p->y1_um + p->b1 * p->v_line[at_d]
             + p->b0 * p->v_line[at_d1];
    p->y1_um = p->y0_um;
    p->y0_um = y_next;

    /* 4. force path */
    f = p->force_on ? force_n : 0.0;
    xf_next = -p->a1 * p->xf0_um - p->a0 * p->xf1_um + p->g1 * f + p->g0 * p->f_prev_n;
    p->f_prev_n = f;
    p->xf1_um = p->xf0_um;
    p->xf0_um = xf_next;

    /* 5. extra mode (input: the mechanical position, unit DC gain) */
    p_next = y_next + xf_next;
    if (p->mode_on) {
        double m_next = -p->c1 * p->m0_um - p->c0 * p->m1_um + p->e1 * p->p0_um + p->e0 * p->p1_um;
        p->m1_um = p->m0_um;
        p->m0_um = m_next;
        position = (1.0 - p->mode_gain) * p_next + p->mode_gain * m_next;
    } else {
        position = p_next;
    }
    p->p1_um = p->p0_um;
    p->p0_um = p_next;

    /* 6. sensor, last: its noise calls libm (log, sincos), and the ABI saves no floating-point
     * register across a call, so whatever is still held then is spilled and reloaded */
    p->out.position_um = position;
    p->out.amp_voltage_v = u;
    p->out.effective_voltage_v = v;
    p->out.current_a = current_a;
    p->out.voltage_saturated = v_sat;
    p->out.current_saturated = i_sat;
    p->out.sensor_um = sense(p, position, &p->out.in_range);
}
