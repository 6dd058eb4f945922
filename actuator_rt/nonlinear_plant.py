"""The non-linear actuator simulator, stepped one 5 kHz tick at a time.

This is the Python reference of the plant simulator that the C real-time core mirrors line by
line (``docs/plant-model.md`` gives the equations in the order a C implementation must evaluate
them).  One tick, in order:

1. **Amplifier**: the command is clamped to ``[voltage_min_v, voltage_max_v]`` (relative to
   ``bias_v``); the capacitive load's current ``i = C(U) dU/dt`` with ``C(U) = C0 (1 + k U_abs)``
   (Eq 3.24, ``U_abs = bias_v + U``) limits the change per tick to ``I_max dt / C(U)``, ``U``
   being the output of the previous tick.
2. **Hysteresis**: Bouc-Wen (Eq 3.23) in normalised voltage ``x = U / scale_v``; the voltage
   reaching the mechanics is ``U_eff = U - weight * scale_v * z``; ``z`` is advanced by the
   exact solution over the tick's increment (n = 1) or by 8 fixed RK4 sub-steps (n != 1).
3. **Linear dynamics**: ``z^-d (b1 z + b0) / (z^2 + a1 z + a0)`` driven by ``U_eff``, as the
   difference equation ``y(k+1) = -a1 y(k) - a0 y(k-1) + b1 v(k-d) + b0 v(k-1-d)``.
4. **Force path**: ``F`` (N, positive pushes the tool out of the work) moves the tool through
   ``Gf = -compliance * ZOH{wn^2 / (s^2 + 2 zeta wn s + wn^2)}`` (:meth:`DiscretePlant.force_path`):
   unit DC gain times the compliance, the plant's own poles, no delay.
5. **Extra structural mode** (``[mode]``, off when ``gain`` is 0): the position ``p`` becomes
   ``(1 - gain) p + gain m`` where ``m`` is ``p`` filtered by the unit-DC-gain ZOH second order
   of ``freq_hz``, ``zeta``.
6. **Sensor**: adds white Gaussian noise (``noise_rms_um``, from :class:`~actuator_rt.prng.SplitMix64`),
   quantizes to ``resolution_um`` (``floor(x / q + 1/2) q``) and saturates at ``+-range_um``,
   dropping the in-range flag.

Timing convention: :meth:`NonlinearPlant.step` applies the command of tick ``k`` and returns the
plant at tick ``k + 1`` (what the sensor reads when the next tick starts); :meth:`reset` produces
the reading of tick 0.  So ``y(k)`` depends on commands up to ``k - 1 - d``, exactly the ARX
structure of :mod:`actuator_rt.identify`.

Examples
--------
>>> from spindle_sync.config import load_config
>>> from actuator_rt.actuator_config import ActuatorConfig
>>> cfg = load_config("actuators", "lathe", ActuatorConfig)
>>> plant = NonlinearPlant(cfg, hysteresis=False, noise=False, quantization=False)
>>> outs = [plant.step(10.0) for _ in range(2000)]      # a 10 V step, held 0.4 s
>>> round(outs[-1].position_um, 4)                         # DC gain 0.03387 um/V
0.3387
>>> [round(o.position_um, 4) for o in outs[:6]]           # tick 1+d = 5 moves by b1 * 10 V
[0.0, 0.0, 0.0, 0.0, 0.0288, 0.1418]
>>> [round(plant.step(110.0).amp_voltage_v, 2) for _ in range(3)]   # 100 V more: current-limited
[50.03, 89.65, 110.0]
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from actuator_rt.actuator_config import ActuatorConfig, HysteresisConfig
from actuator_rt.plant import DiscretePlant
from actuator_rt.prng import SplitMix64

__all__ = ["NonlinearPlant", "PlantOutput", "PlantState", "RunResult", "bouc_wen_step",
           "hysteresis_voltage", "loop_width_fraction", "BOUC_WEN_RK4_SUBSTEPS"]

BOUC_WEN_RK4_SUBSTEPS = 8
"""Fixed RK4 sub-steps per tick of the Bouc-Wen update when ``n != 1`` (no closed form)."""


# --------------------------------------------------------------------------------------------
# Stage 2: Bouc-Wen hysteresis
# --------------------------------------------------------------------------------------------
def _bw_advance(z: float, travel: float, s: float, rho: float, alpha: float) -> float:
    """Solve ``dz/dxi = s alpha - rho z`` exactly over ``travel`` (``xi`` = |x| travelled)."""
    e = math.exp(-rho * travel)
    phi = travel if rho == 0.0 else -math.expm1(-rho * travel) / rho
    return z * e + s * alpha * phi


def _bw_slope(z: float, s: float, alpha: float, beta: float, gamma: float, n: float) -> float:
    """``dz/dxi`` of Eq 3.23 for motion of sign ``s`` (any exponent ``n``)."""
    az = abs(z)
    return s * alpha - beta * az ** (n - 1.0) * z - s * gamma * az ** n


def bouc_wen_step(z: float, dx: float, alpha: float, beta: float, gamma: float,
                  n: float = 1.0) -> float:
    """Advance the Bouc-Wen state over one tick's input increment ``dx``.

    Eq 3.23, ``dz/dt = alpha dx/dt - beta |dx/dt| |z|^(n-1) z - gamma dx/dt |z|^n``, is
    rate-independent: over a monotone increment it only depends on the travel ``xi = |dx|`` and
    the direction ``s = sign(dx)``: ``dz/dxi = s alpha - beta |z|^(n-1) z - s gamma |z|^n``.

    For ``n = 1`` this is linear in ``z`` on each side of ``z = 0``,
    ``dz/dxi = s alpha - rho z`` with ``rho = beta + gamma s sign(z)``, and is solved exactly;
    a crossing of ``z = 0`` inside the tick is located exactly (``xi0 = log1p(rho |z| / alpha) / rho``)
    and the rest of the travel continues on the other side.  For other ``n``,
    :data:`BOUC_WEN_RK4_SUBSTEPS` classical RK4 steps of equal travel are taken.

    Parameters
    ----------
    z : float
        State before the tick (dimensionless, normalised units).
    dx : float
        Increment of the normalised input over the tick.
    alpha, beta, gamma : float
        Bouc-Wen parameters (``alpha > 0``).
    n : float, optional
        Exponent (>= 1).

    Returns
    -------
    float
        State after the tick.

    Examples
    --------
    >>> z = 0.0
    >>> for _ in range(200):              # a long ascent saturates at alpha / (beta + gamma)
    ...     z = bouc_wen_step(z, 0.05, 0.9, 0.5, 0.51)
    >>> round(z, 4), round(0.9 / 1.01, 4)
    (0.8911, 0.8911)
    >>> bouc_wen_step(0.3, 0.0, 0.9, 0.5, 0.51)
    0.3
    """
    if dx == 0.0:
        return z
    s = 1.0 if dx > 0.0 else -1.0
    travel = abs(dx)
    if n != 1.0:
        h = travel / BOUC_WEN_RK4_SUBSTEPS
        for _ in range(BOUC_WEN_RK4_SUBSTEPS):
            k1 = _bw_slope(z, s, alpha, beta, gamma, n)
            k2 = _bw_slope(z + 0.5 * h * k1, s, alpha, beta, gamma, n)
            k3 = _bw_slope(z + 0.5 * h * k2, s, alpha, beta, gamma, n)
            k4 = _bw_slope(z + h * k3, s, alpha, beta, gamma, n)
            z = z + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        return z
    if z * s < 0.0:
        # moving towards z = 0 (rho = beta - gamma): find where it gets there
        rho = beta - gamma
        az = abs(z)
        if rho == 0.0:
            travel0 = az / alpha
        else:
            q = rho * az / alpha
            travel0 = math.log1p(q) / rho if q > -1.0 else math.inf
        if travel <= travel0:
            return _bw_advance(z, travel, s, rho, alpha)
        z = 0.0
        travel = travel - travel0
    # moving away from z = 0 (or starting at it): rho = beta + gamma
    return _bw_advance(z, travel, s, beta + gamma, alpha)


def hysteresis_voltage(u_v, hysteresis: HysteresisConfig, z0: float = 0.0) -> np.ndarray:
    """The hysteresis stage alone: ``U_eff`` for a voltage sequence (no amplifier, no dynamics).

    Parameters
    ----------
    u_v : array_like
        Plant input voltages relative to the bias, one per tick, V.
    hysteresis : HysteresisConfig
        Parameters (``enabled`` is ignored: the stage is always applied).
    z0 : float, optional
        Initial Bouc-Wen state; the previous input is taken to be ``u_v[0]``.

    Returns
    -------
    numpy.ndarray
        ``U - weight * scale_v * z`` per tick, V.

    Examples
    --------
    >>> h = HysteresisConfig(True, 0.9, 0.5, 0.51, 1.0, 250.0, 0.36)
    >>> hysteresis_voltage([0.0, 100.0], h).round(2).tolist()
    [0.0, 73.35]
    """
    u = np.asarray(u_v, dtype=float)
    out = np.empty_like(u)
    z = float(z0)
    prev = float(u[0]) if len(u) else 0.0
    hw = hysteresis.weight * hysteresis.scale_v
    for i, ui in enumerate(u.tolist()):
        z = bouc_wen_step(z, (ui - prev) / hysteresis.scale_v, hysteresis.alpha, hysteresis.beta,
                          hysteresis.gamma, hysteresis.n)
        prev = ui
        out[i] = ui - hw * z
    return out


def loop_width_fraction(u, y, samples: int = 401) -> float:
    """Width of a hysteresis loop as a fraction of its output stroke.

    The largest vertical distance between the descending and the ascending branch at equal
    input, divided by the peak-to-peak output.  ``u`` must be exactly one period of a periodic
    input that rises from its minimum to its maximum and falls back (a sine or a triangle).

    Parameters
    ----------
    u : array_like
        Input over one period.
    y : array_like
        Output over the same period.
    samples : int, optional
        Input levels compared.

    Returns
    -------
    float
        Dimensionless (0.12 = 12 % of stroke).

    Examples
    --------
    >>> t = np.linspace(0.0, 1.0, 2000, endpoint=False)
    >>> u = np.sin(2 * np.pi * t)
    >>> round(loop_width_fraction(u, np.sin(2 * np.pi * t - 0.1)), 3)    # a phase lag of 0.1 rad
    0.1
    """
    u = np.asarray(u, dtype=float)
    y = np.asarray(y, dtype=float)
    i_min, i_max = int(np.argmin(u)), int(np.argmax(u))
    n = len(u)
    up = np.arange(i_min, i_min + ((i_max - i_min) % n) + 1) % n
    down = np.arange(i_max, i_max + ((i_min - i_max) % n) + 1) % n
    lo, hi = u[i_min], u[i_max]
    grid = np.linspace(lo, hi, samples)[1:-1]
    y_up = np.interp(grid, u[up], y[up])
    y_down = np.interp(grid, u[down][::-1], y[down][::-1])
    return float(np.max(np.abs(y_down - y_up)) / (y.max() - y.min()))


# --------------------------------------------------------------------------------------------
# The plant
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class PlantOutput:
    """What one tick produced.

    ``position_um``, ``sensor_um`` and ``in_range`` belong to the *next* tick (the reading the
    controller gets when it starts); the amplifier figures belong to the tick just simulated.

    Attributes
    ----------
    position_um : float
        True tool position, um, positive into the work.
    sensor_um : float
        Sensor reading: noisy, quantized, saturated at the range, um.
    in_range : bool
        False when the noisy position lies beyond ``+-range_um`` (the reading then saturates).
    amp_voltage_v : float
        Amplifier output relative to the bias, V.
    effective_voltage_v : float
        Voltage after the hysteresis stage, V.
    current_a : float
        Amplifier current during the tick, ``C(U) dU / dt``, A.
    voltage_saturated : bool
        The command lay outside the voltage range or on its rail (where the controllers clamp
        a command that asks for more).
    current_saturated : bool
        The current limit cut the voltage change.
    """
    position_um: float
    sensor_um: float
    in_range: bool
    amp_voltage_v: float
    effective_voltage_v: float
    current_a: float
    voltage_saturated: bool
    current_saturated: bool


@dataclass(frozen=True)
class RunResult:
    """Per-tick records of :meth:`NonlinearPlant.run`; row ``k`` is tick ``k``.

    ``sensor_um[k]``, ``position_um[k]``, ``in_range[k]`` were read at the start of tick ``k``
    (before ``u[k]`` acted); the amplifier arrays are what tick ``k`` did with ``u[k]``.
    """
    position_um: np.ndarray
    sensor_um: np.ndarray
    in_range: np.ndarray
    amp_voltage_v: np.ndarray
    effective_voltage_v: np.ndarray
    current_a: np.ndarray
    voltage_saturated: np.ndarray
    current_saturated: np.ndarray


@dataclass
class PlantState:
    """The whole mutable state, C-struct-like: floats, two flags, one fixed-length array.

    Attributes
    ----------
    u_amp_v : float
        Amplifier output of the last tick, V (relative to the bias).
    z_hys : float
        Bouc-Wen state (dimensionless).
    v_line : list of float
        Hysteresis-affected voltages, newest first: ``v_line[j] = v(k - j)``, length ``d + 2``.
    y0_um, y1_um : float
        Voltage-path output at ticks ``k`` and ``k - 1``.
    f_prev_n : float
        Force of the previous tick, N.
    xf0_um, xf1_um : float
        Force-path output at ticks ``k`` and ``k - 1``.
    p0_um, p1_um : float
        Mechanical position before the extra mode at ``k`` and ``k - 1``.
    m0_um, m1_um : float
        Extra-mode output at ``k`` and ``k - 1``.
    rng_state : int
        splitmix64 state (uint64).
    rng_has_spare : bool
        A Box-Muller spare is held.
    rng_spare : float
        The spare.
    """
    u_amp_v: float = 0.0
    z_hys: float = 0.0
    v_line: list = field(default_factory=list)
    y0_um: float = 0.0
    y1_um: float = 0.0
    f_prev_n: float = 0.0
    xf0_um: float = 0.0
    xf1_um: float = 0.0
    p0_um: float = 0.0
    p1_um: float = 0.0
    m0_um: float = 0.0
    m1_um: float = 0.0
    rng_state: int = 0
    rng_has_spare: bool = False
    rng_spare: float = 0.0


class NonlinearPlant:
    """The actuator as the controller sees it: amplifier, hysteresis, dynamics, force, sensor.

    Parameters
    ----------
    config : ActuatorConfig
        The actuator (``[plant]``, ``[amplifier]``, ``[piezo]``, ``[hysteresis]``, ``[mount]``,
        ``[mode]``, ``[sensor]``).
    plant : DiscretePlant, optional
        Linear model to use instead of ``config.plant`` (e.g. an identified one).
    amplifier : bool, optional
        Voltage clamp and current limit (default on).  Off: the command reaches the stack as is.
    hysteresis : bool, optional
        Bouc-Wen stage; default ``config.hysteresis.enabled``.
    force : bool, optional
        Force path (default on).
    mode : bool, optional
        Extra structural mode; default on when ``config.mode.gain > 0``.
    noise : bool, optional
        Sensor noise (default on).
    quantization : bool, optional
        Sensor quantization (default on).
    sensor_range : bool, optional
        Sensor saturation at ``+-range_um`` (default on; off: the flag is always true).
    seed : int, optional
        Seed of the sensor noise generator.

    Examples
    --------
    >>> from spindle_sync.config import load_config
    >>> cfg = load_config("actuators", "lathe", ActuatorConfig)
    >>> p = NonlinearPlant(cfg, seed=3)
    >>> r = p.run(np.full(10, 500.0))            # a full step: the current limit binds
    >>> bool(r.current_saturated[0]), round(float(r.current_a[0]), 3)
    (True, 0.15)
    """

    def __init__(self, config: ActuatorConfig, *, plant: DiscretePlant | None = None,
                 amplifier: bool = True, hysteresis: bool | None = None, force: bool = True,
                 mode: bool | None = None, noise: bool = True, quantization: bool = True,
                 sensor_range: bool = True, seed: int = 1):
        self.config = config
        self.linear = plant if plant is not None else DiscretePlant.from_config(config.plant)
        lin = self.linear
        self.dt_s = lin.dt_s
        self.delay_steps = lin.delay_steps
        self.b1, self.b0 = lin.num
        self.a1, self.a0 = lin.den[1], lin.den[2]

        amp, piezo = config.amplifier, config.piezo
        self.amplifier_on = bool(amplifier)
        self.voltage_min_v = amp.voltage_min_v
        self.voltage_max_v = amp.voltage_max_v
        self.bias_v = amp.bias_v
        self.current_limit_a = amp.current_limit_a
        self.c0_f = piezo.capacitance_nf * 1e-9
        self.c_rise_per_v = piezo.capacitance_rise_per_v

        hys = config.hysteresis
        self.hysteresis_on = hys.enabled if hysteresis is None else bool(hysteresis)
        self.bw_alpha, self.bw_beta, self.bw_gamma, self.bw_n = hys.alpha, hys.beta, hys.gamma, hys.n
        self.hys_scale_v = hys.scale_v
        self.hys_weight_v = hys.weight * hys.scale_v
        if self.hysteresis_on and not self.bw_alpha > 0.0:
            raise ValueError(f"hysteresis alpha must be positive, got {self.bw_alpha}")

        self.force_on = bool(force)
        gf = lin.force_path(config.mount.compliance_um_per_n)
        self.g1, self.g0 = gf.num

        md = config.mode
        self.mode_on = (md.gain > 0.0) if mode is None else bool(mode)
        self.mode_gain = md.gain
        wm = 2.0 * math.pi * md.freq_hz
        mode_tf = DiscretePlant.from_continuous([wm * wm], [1.0, 2.0 * md.zeta * wm, wm * wm],
                                                self.dt_s, 0)
        self.e1, self.e0 = mode_tf.num
        self.c1, self.c0 = mode_tf.den[1], mode_tf.den[2]

        sen = config.sensor
        self.noise_on = bool(noise)
        self.quantization_on = bool(quantization)
        self.range_on = bool(sensor_range)
        self.noise_rms_um = sen.noise_rms_um
        self.resolution_um = sen.resolution_um
        self.range_um = sen.range_um

        self.seed = int(seed)
        self.state = PlantState()
        self._rng = SplitMix64(self.seed)
        self.output: PlantOutput
        self.reset()

    # -- state ---------------------------------------------------------------------------------
    def reset(self, seed: int | None = None) -> PlantOutput:
        """Zero every state, restart the noise generator and read the sensor of tick 0.

        Parameters
        ----------
        seed : int, optional
            New noise seed; default the one given at construction.

        Returns
        -------
        PlantOutput
            The reading of tick 0 (amplifier figures zero).
        """
        if seed is not None:
            self.seed = int(seed)
        self.state = PlantState(v_line=[0.0] * (self.delay_steps + 2))
        self._rng = SplitMix64(self.seed)
        self._sync_rng_to_state()
        sensor_um, in_range = self._sense(0.0)
        self.output = PlantOutput(0.0, sensor_um, in_range, 0.0, 0.0, 0.0, False, False)
        return self.output

    def _sync_rng_to_state(self):
        st = self.state
        st.rng_state, st.rng_has_spare, st.rng_spare = (self._rng.state, self._rng.has_spare,
                                                        self._rng.spare)

    # -- stages --------------------------------------------------------------------------------
    def _sense(self, position_um: float) -> tuple[float, bool]:
        """Stage 6: noise, quantization, range.  Draws exactly one normal deviate if noise is on."""
        x = position_um
        if self.noise_on:
            x = x + self.noise_rms_um * self._rng.gauss()
            self._sync_rng_to_state()
        if self.quantization_on and self.resolution_um > 0.0:
            x = math.floor(x / self.resolution_um + 0.5) * self.resolution_um
        in_range = True
        if self.range_on:
            if x > self.range_um:
                x, in_range = self.range_um, False
            elif x < -self.range_um:
                x, in_range = -self.range_um, False
        return x, in_range

    def step(self, u_cmd_v: float, force_n: float = 0.0) -> PlantOutput:
        """Apply one tick's command and force; return the plant at the next tick.

        Parameters
        ----------
        u_cmd_v : float
            Amplifier command: requested plant input relative to the bias, V.
        force_n : float, optional
            Force at the tool during this tick, N (positive pushes the tool out of the work).

        Returns
        -------
        PlantOutput
        """
        st = self.state
        dt = self.dt_s
        u_prev = st.u_amp_v

        # 1. amplifier
        u = float(u_cmd_v)
        v_sat = False
        i_sat = False
        c_f = self.c0_f * (1.0 + self.c_rise_per_v * (self.bias_v + u_prev))
        if self.amplifier_on:
            if u >= self.voltage_max_v:          # at the rail: a clamped command (the C plant)
                u, v_sat = self.voltage_max_v, True
            elif u <= self.voltage_min_v:
                u, v_sat = self.voltage_min_v, True
            du_max = self.current_limit_a * dt / c_f
            du = u - u_prev
            if du > du_max:
                du, i_sat = du_max, True
            elif du < -du_max:
                du, i_sat = -du_max, True
            u = u_prev + du
        du = u - u_prev
        current_a = c_f * du / dt
        st.u_amp_v = u

        # 2. hysteresis
        if self.hysteresis_on:
            st.z_hys = bouc_wen_step(st.z_hys, du / self.hys_scale_v, self.bw_alpha, self.bw_beta,
                                     self.bw_gamma, self.bw_n)
            v = u - self.hys_weight_v * st.z_hys
        else:
            v = u

        # 3. linear dynamics: v_line[j] = v(k - j) after the shift
        line = st.v_line
        d = self.delay_steps
        for j in range(d + 1, 0, -1):
            line[j] = line[j - 1]
        line[0] = v
        y_next = -self.a1 * st.y0_um - self.a0 * st.y1_um + self.b1 * line[d] + self.b0 * line[d + 1]
        st.y1_um, st.y0_um = st.y0_um, y_next

        # 4. force path
        f = float(force_n) if self.force_on else 0.0
        xf_next = -self.a1 * st.xf0_um - self.a0 * st.xf1_um + self.g1 * f + self.g0 * st.f_prev_n
        st.f_prev_n = f
        st.xf1_um, st.xf0_um = st.xf0_um, xf_next

        # 5. extra mode (input: the mechanical position p, unit DC gain)
        p_next = y_next + xf_next
        if self.mode_on:
            m_next = -self.c1 * st.m0_um - self.c0 * st.m1_um + self.e1 * st.p0_um + self.e0 * st.p1_um
            st.m1_um, st.m0_um = st.m0_um, m_next
            position = (1.0 - self.mode_gain) * p_next + self.mode_gain * m_next
        else:
            position = p_next
        st.p1_um, st.p0_um = st.p0_um, p_next

        # 6. sensor
        sensor_um, in_range = self._sense(position)
        self.output = PlantOutput(position, sensor_um, in_range, u, v, current_a, v_sat, i_sat)
        return self.output

    def run(self, u_v, force_n=None) -> RunResult:
        """Step through a whole command sequence from the present state.

        Parameters
        ----------
        u_v : array_like
            Commands, one per tick, V.
        force_n : array_like, optional
            Forces, one per tick, N (default zero).

        Returns
        -------
        RunResult
            Row ``k``: reading at the start of tick ``k`` and what the amplifier did in it.
        """
        u = np.asarray(u_v, dtype=float).ravel()
        f = np.zeros_like(u) if force_n is None else np.asarray(force_n, dtype=float).ravel()
        if f.shape != u.shape:
            raise ValueError(f"force_n has {f.size} samples, u_v has {u.size}")
        n = u.size
        cols = {name: np.empty(n) for name in ("position_um", "sensor_um", "amp_voltage_v",
                                               "effective_voltage_v", "current_a")}
        flags = {name: np.empty(n, dtype=bool) for name in ("in_range", "voltage_saturated",
                                                           "current_saturated")}
        for k, (uk, fk) in enumerate(zip(u.tolist(), f.tolist())):
            before = self.output
            cols["position_um"][k] = before.position_um
            cols["sensor_um"][k] = before.sensor_um
            flags["in_range"][k] = before.in_range
            out = self.step(uk, fk)
            cols["amp_voltage_v"][k] = out.amp_voltage_v
            cols["effective_voltage_v"][k] = out.effective_voltage_v
            cols["current_a"][k] = out.current_a
            flags["voltage_saturated"][k] = out.voltage_saturated
            flags["current_saturated"][k] = out.current_saturated
        return RunResult(**cols, **flags)
