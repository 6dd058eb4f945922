"""Schemas of the actuator and controller configuration files.

The files live in ``configs/actuators/`` and ``configs/controllers/`` and are read by
``spindle_sync.config.load_config``.  Every number carries its unit in its key name and a
physical range (``min``/``max`` inclusive, ``above``/``below`` exclusive) in its metadata; every
number must be finite.  What one key cannot say -- a stable plant, an ordered voltage range, a
stroke the amplifier and the sensor can cover -- is in each schema's ``config_problems()``, which
the loader calls; constructing the dataclasses directly does not validate.

Examples
--------
>>> from dataclasses import replace
>>> p = PlantConfig(dt_s=2e-4, delay_steps=4, num=(0.00288, 0.006975), den=(1.0, -1.502, 0.793))
>>> list(p.config_problems())
[]
>>> [k for k, _ in replace(p, den=(1.0, -2.0, 1.1)).config_problems()]
['den']
"""

from __future__ import annotations

import cmath
from collections.abc import Iterator
from dataclasses import dataclass, field

__all__ = ["PlantConfig", "AmplifierConfig", "PiezoConfig", "StrokeConfig", "SensorConfig",
           "HysteresisConfig", "MountConfig", "ModeConfig", "ActuatorConfig",
           "ControllerConfig", "ReferenceModelTargets", "RstTargets", "StateFeedbackTargets",
           "PidTargets", "ZpetcTargets", "RepetitiveTargets", "LoopTargets", "plant_poles"]

Problems = Iterator[tuple[str, str]]


def plant_poles(den: tuple[float, ...]) -> tuple[complex, complex]:
    """Roots of ``z^2 + a1 z + a0`` (``den = (1, a1, a0)``), the plant's discrete poles.

    Closed form rather than ``numpy.roots``: ``piezoturn check`` loads the actuator config and
    must not import numpy (tests/spindle_sync/test_config.py compares both).

    Parameters
    ----------
    den : tuple of float
        ``(1, a1, a0)``.

    Returns
    -------
    tuple of complex

    Examples
    --------
    >>> [round(abs(p), 4) for p in plant_poles((1.0, -1.502, 0.793))]
    [0.8905, 0.8905]
    """
    _, a1, a0 = den
    root = cmath.sqrt(a1 * a1 - 4.0 * a0)
    return ((-a1 + root) / 2.0, (-a1 - root) / 2.0)


def _f(unit: str | None = None, doc: str = "", **extra):
    meta = {"doc": doc, **extra}
    if unit:
        meta["unit"] = unit
    return field(metadata=meta)


def _d(default, unit: str | None = None, doc: str = "", **extra):
    meta = {"doc": doc, **extra}
    if unit:
        meta["unit"] = unit
    return field(default=default, metadata=meta)


@dataclass(frozen=True)
class PlantConfig:
    """Discrete plant ``z^-d (b1 z + b0) / (z^2 + a1 z + a0)``, input piezo volts, output um."""
    dt_s: float = _f("s", "sampling period h (a 100 Hz .. 100 kHz loop)", min=1e-5, max=1e-2)
    delay_steps: int = _f("ticks", "pure delay d", min=0, max=50)
    num: tuple[float, ...] = _f("um/V", "[b1, b0]: numerator in descending powers of z",
                                length=2, min=-1e3, max=1e3)
    den: tuple[float, ...] = _f(None, "[1, a1, a0]: denominator in descending powers of z",
                                length=3, min=-10.0, max=10.0)

    def config_problems(self) -> Problems:
        """A monic, stable denominator and a positive DC gain (see the module docstring)."""
        if self.den[0] != 1.0:
            yield "den", f"expected [1, a1, a0] (monic: the first item 1), got first item {self.den[0]:g}"
            return
        poles = plant_poles(self.den)
        worst = max(abs(p) for p in poles)
        if not worst < 1.0:
            text = ", ".join(f"{p.real:.4g}{p.imag:+.4g}j" if p.imag else f"{p.real:.4g}"
                             for p in poles)
            yield "den", (f"expected a stable plant (poles inside the unit circle), got poles "
                          f"{text} with |z| = {worst:.4g}")
            return
        gain = sum(self.num) / sum(self.den)
        if not gain > 0.0:
            yield "num", (f"expected a positive DC gain (b1 + b0)/(1 + a1 + a0) in um/V: a "
                          f"positive voltage moves the tool into the work; got {gain:.4g} um/V")


@dataclass(frozen=True)
class AmplifierConfig:
    """Voltage amplifier driving the stack (PI P-270 class)."""
    voltage_min_v: float = _f("V", "lowest plant input, relative to the bias voltage",
                              min=-1e4, max=1e4)
    voltage_max_v: float = _f("V", "highest plant input, relative to the bias voltage",
                              min=-1e4, max=1e4)
    bias_v: float = _f("V", "absolute stack voltage at which the actuator offset is 0",
                       min=0.0, max=1e4)
    current_limit_a: float = _f("A", "largest output current", above=0.0, max=100.0)

    def config_problems(self) -> Problems:
        """An ordered voltage range with the rest position (0 V relative) inside it."""
        if not self.voltage_min_v < self.voltage_max_v:
            yield "voltage_min_v", (f"expected below voltage_max_v ({self.voltage_max_v:g} V): "
                                    f"the range is inverted or empty, got {self.voltage_min_v:g} V")
        elif not self.voltage_min_v < 0.0 < self.voltage_max_v:
            key = "voltage_min_v" if self.voltage_min_v >= 0.0 else "voltage_max_v"
            yield key, (f"expected the range {self.voltage_min_v:g} .. {self.voltage_max_v:g} V "
                        "to contain 0 V (the bias, where the actuator rests) with room on both sides")


@dataclass(frozen=True)
class PiezoConfig:
    """Electrical side of the stack: capacitance rising with voltage (Eq 3.24)."""
    capacitance_nf: float = _f("nF", "small-signal capacitance C0 at 0 V", above=0.0, max=1e6)
    capacitance_rise_per_v: float = _f("1/V", "k of Cd = C0 (1 + k U), U absolute stack volts",
                                       min=0.0, max=0.01)


@dataclass(frozen=True)
class StrokeConfig:
    """Usable travel of the tool, relative to the CNC-commanded position (+ = into the work)."""
    min_um: float = _f("um", "most retracted position (behind the CNC's tool position: < 0)",
                       min=-1e4, below=0.0)
    max_um: float = _f("um", "deepest position into the work (> 0)", above=0.0, max=1e4)
    slew_limit_um_per_s: float = _f("um/s", "largest commanded rate", above=0.0, max=1e8)


@dataclass(frozen=True)
class SensorConfig:
    """Capacitive/optical position sensor at the tool (LNS 18/60 class)."""
    range_um: float = _f("um", "half range: readings beyond +-range are out of range",
                         above=0.0, max=1e4)
    resolution_um: float = _f("um", "quantization step (0: none)", min=0.0, max=100.0)
    noise_rms_um: float = _f("um", "white noise, RMS", min=0.0, max=100.0)

    def config_problems(self) -> Problems:
        """A quantization step finer than the range."""
        if not self.resolution_um < self.range_um:
            yield "resolution_um", (f"expected a step below range_um ({self.range_um:g} um), "
                                    f"got {self.resolution_um:g} um")


@dataclass(frozen=True)
class HysteresisConfig:
    """Bouc-Wen hysteresis of the stack (Eq 3.23), in normalised voltage (docs/plant-model.md).

    ``x = U / scale_v``; ``dz/dt = alpha dx/dt - beta |dx/dt| |z|^(n-1) z - gamma dx/dt |z|^n``;
    the voltage reaching the mechanics is ``U_eff = U - weight * scale_v * z``.
    """
    enabled: bool = _f(None, "switch the hysteresis on in the non-linear plant")
    alpha: float = _f(None, "Bouc-Wen alpha (dimensionless)", min=1e-9, max=100.0)
    beta: float = _f(None, "Bouc-Wen beta (dimensionless: x is normalised by scale_v)",
                     min=-100.0, max=100.0)
    gamma: float = _f(None, "Bouc-Wen gamma (dimensionless: x is normalised by scale_v)",
                      min=-100.0, max=100.0)
    n: float = _f(None, "Bouc-Wen exponent", min=1.0, max=10.0)
    scale_v: float = _f("V", "voltage normalising the Bouc-Wen input: x = U / scale_v",
                        min=1e-3, max=1e4)
    weight: float = _f(None, "share of the hysteretic state in the voltage: U_eff = U - weight scale_v z",
                       min=0.0, max=1.0)


@dataclass(frozen=True)
class MountConfig:
    """Compliance of the actuator as mounted: a cutting force moves the tool through it."""
    compliance_um_per_n: float = _f("um/N", "static compliance at the tool (Table 3.4)",
                                    min=0.0, max=100.0)


@dataclass(frozen=True)
class ModeConfig:
    """A further structural mode beyond the plant model (the ~1.1 kHz mode seen on the lathe)."""
    freq_hz: float = _f("Hz", "natural frequency", min=1.0, max=1e6)
    zeta: float = _f(None, "damping ratio", min=0.0, max=10.0)
    gain: float = _f(None, "share of the plant output passing through the mode (0 = off)",
                     min=0.0, max=10.0)


@dataclass(frozen=True)
class ActuatorConfig:
    """One actuator as installed: plant, drive, sensor and mechanics."""
    description: str = _f(None, "one line about this actuator")
    plant: PlantConfig = _f()
    amplifier: AmplifierConfig = _f()
    piezo: PiezoConfig = _f()
    stroke: StrokeConfig = _f()
    sensor: SensorConfig = _f()
    hysteresis: HysteresisConfig = _f()
    mount: MountConfig = _f()
    mode: ModeConfig = _f()

    def config_problems(self) -> Problems:
        """Across tables: a stroke the amplifier reaches through the plant and the sensor sees,
        and a mode the loop's sampling can represent."""
        gain = sum(self.plant.num) / sum(self.plant.den)
        amp, stroke = self.amplifier, self.stroke
        # the bundled files round the stroke inward; 2 % leaves room for a rounding outward
        for key, um, volts in (("stroke.max_um", stroke.max_um, amp.voltage_max_v),
                               ("stroke.min_um", stroke.min_um, amp.voltage_min_v)):
            reach = gain * volts
            if abs(um) > 1.02 * abs(reach):
                yield key, (f"expected at most {abs(reach):.4g} um from 0: the plant's DC gain "
                            f"{gain:.4g} um/V x {volts:g} V reaches no further; got {um:g} um")
        for key, um in (("stroke.max_um", stroke.max_um), ("stroke.min_um", stroke.min_um)):
            if abs(um) > self.sensor.range_um:
                yield key, (f"expected within the sensor's range +-{self.sensor.range_um:g} um "
                            f"(sensor.range_um), got {um:g} um")
        nyquist_hz = 0.5 / self.plant.dt_s
        if not self.mode.freq_hz < nyquist_hz:
            yield "mode.freq_hz", (f"expected below the loop's Nyquist frequency {nyquist_hz:g} Hz "
                                   f"(plant.dt_s {self.plant.dt_s:g} s), got {self.mode.freq_hz:g} Hz")


@dataclass(frozen=True)
class ReferenceModelTargets:
    """Desired closed loop: a second-order model sampled with ZOH."""
    freq_hz: float = _f("Hz", "natural frequency wm", min=1.0, max=1e5)
    zeta: float = _f(None, "damping ratio", above=0.0, max=10.0)


@dataclass(frozen=True)
class RstTargets:
    """Polynomial pole placement (Sec 4.2.4, 4.5.1)."""
    integrator: bool = _f(None, "R = (1 - q^-1) Rp: zero steady-state error under constant force")
    observer: str = _f(None, "observer polynomial A0: 'model' (A0 = Am) or 'deadbeat' (A0 = 1)",
                       choices=("model", "deadbeat"))


@dataclass(frozen=True)
class StateFeedbackTargets:
    """State feedback servo with full-state and disturbance observers (Sec 4.3, 4.5.1.3)."""
    feedback_freq_hz: float = _f("Hz", "state feedback pole pair natural frequency (rest at 0)",
                                 above=0.0, max=1e5)
    feedback_zeta: float = _f(None, "state feedback pole pair damping", above=0.0, max=10.0)
    observer_freq_hz: float = _f("Hz", "observer pole pair natural frequency (rest at 0)",
                                 above=0.0, max=1e5)
    observer_zeta: float = _f(None, "observer pole pair damping", above=0.0, max=10.0)
    disturbance_freq_hz: float = _f("Hz", "disturbance observer natural frequency",
                                    above=0.0, max=1e5)
    disturbance_zeta: float = _f(None, "disturbance observer damping", above=0.0, max=10.0)


@dataclass(frozen=True)
class PidTargets:
    """PID designed by us, and the thesis' gains kept as a reference point."""
    bandwidth_hz: float = _f("Hz", "target closed-loop -3 dB bandwidth", min=1.0, max=1e5)
    phase_margin_deg: float = _f("deg", "minimum phase margin", min=0.0, max=90.0)
    thesis_k: float = _f(None, "thesis Eq 4.71 K (units unclear; reference only)",
                         min=-1e6, max=1e6)
    thesis_ti_s: float = _f("s", "thesis Eq 4.71 Ti", above=0.0, max=100.0)
    thesis_td_s: float = _f("s", "thesis Eq 4.71 Td", min=0.0, max=100.0)


@dataclass(frozen=True)
class ZpetcTargets:
    """Zero phase error tracking feedforward (Tomizuka, Sec 4.2.5)."""
    enabled: bool = _f(None, "use ZPETC in front of the RST loop")


@dataclass(frozen=True)
class RepetitiveTargets:
    """Phase-indexed repetitive feedforward beside the feedback law, while a profile plays."""
    enabled: bool = _f(None, "learn what the feedback leaves of a profile (hysteresis, force ripple)")
    n_bins: int = _f(None, "table bins per spindle revolution", min=2, max=1024)
    gain: float = _f(None, "learning gain per tick, um of table per um of error", min=0.0, max=2.0)
    smooth: float = _f(None, "spatial low-pass of the learnt table (Q filter), 0..1", min=0.0, max=1.0)
    leak: float = _f(None, "forgetting per update, 0 <= leak < 1", min=0.0, max=0.999)
    limit_um: float = _f("um", "largest correction the table may hold", above=0.0, max=1000.0)
    max_lead_ticks: float = _f("ticks", "upper bound of the read lead (the loop's lag at the "
                               "profile frequency)", min=0.0, max=1000.0)


@dataclass(frozen=True)
class LoopTargets:
    """How the full tick evaluates the schedule."""
    latency_lead_s: float = _f("s", "lead of the tick's predicted phase over the encoder (its "
                               "own latency); the law's feedforward makes up the loop's lag",
                               min=-0.01, max=0.01)


@dataclass(frozen=True)
class ControllerConfig:
    """Design targets for every controller of one actuator."""
    description: str = _f(None, "one line about these targets")
    reference_model: ReferenceModelTargets = _f()
    rst: RstTargets = _f()
    zpetc: ZpetcTargets = _f()
    state_feedback: StateFeedbackTargets = _f()
    pid: PidTargets = _f()
    repetitive: RepetitiveTargets = _f()
    loop: LoopTargets = _f()
