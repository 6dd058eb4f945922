"""Spindle speed: the rpm a program puts in force, and a spindle drive stepped in virtual time.

Two jobs, both without any machine-specific knowledge (a machine config feeds
:class:`SpindleSettings`):

1. **The commanded speed** (:class:`SpeedCommand`): G97 ``S`` rpm, or G96 ``S`` surface speed
   turned into rpm at the present diameter, ``N = V / (pi D)`` (thesis Table 5.1), limited by the
   G96 clamp (LinuxCNC ``G96 D``, Fanuc ``G50 S``) and by the machine's own maximum; M152
   reduces the speed to P % of the present rpm and switches to G97 at that rpm, M153 restores
   the mode and speed M152 replaced (DESIGN.md, the M150-M159 contract).
2. **The actual speed and angle** (:class:`SpindleModel`): the drive follows the command within
   its acceleration limit; the speed then carries a constant error (the actual speed is not
   the commanded one: the thesis' synchronisation problem, Sec 5.2), an optional ripple and a
   sag proportional to the cutting torque.  The model yields the spindle angle in revolutions,
   continuous (not wrapped), at every loop tick; phase 0 is the encoder index.

Speeds are signed rpm: positive is M3 (the direction every phase in piezoturn is measured in),
negative M4.

Examples
--------
>>> cmd = SpeedCommand().g96(360.0)           # 360 m/min constant surface speed
>>> round(cmd.rpm(25.4))                      # thesis Table 5.1
4511
>>> round(cmd.with_clamp(3000.0).rpm(25.4))   # G96 D3000 / G50 S3000
3000
>>> slow = cmd.m152(50.0, diameter_mm=114.3)  # M152 P50: half the present rpm, as G97
>>> slow.mode, round(slow.rpm(10.0), 1)
('G97', 501.3)
>>> slow.m153().mode
'G96'
>>> model = SpindleModel(SpindleSettings(accel_rpm_per_s=1000.0), dt_s=0.0002)
>>> run = model.advance(600.0, 5000)          # 1 s: 0.6 s ramp (3 revs), 0.4 s at 10 rev/s
>>> round(float(run.rpm[-1]), 1), round(float(run.angle_rev[-1]), 2)
(600.0, 7.0)
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from actuator_rt import _rtcore

__all__ = ["SpindleSettings", "SpeedCommand", "SpindleModel", "SpindleRun",
           "surface_speed_rpm", "rate_limit"]


def _meta(unit: str | None, doc: str, **extra) -> dict:
    meta = {"doc": doc, **extra}
    if unit:
        meta["unit"] = unit
    return meta


@dataclass(frozen=True)
class SpindleSettings:
    """How a spindle drive departs from its command; machine-independent (a machine config feeds it).

    The field names and metadata follow the configuration schemas, so a machine schema can
    embed this dataclass as a ``[spindle]`` table read by ``spindle_sync.config.load_config``.

    Parameters
    ----------
    accel_rpm_per_s : float
        Largest rate of change of the drive speed, rpm/s (both directions).
    max_rpm : float
        Highest speed the drive runs, rpm; every command is limited to it.
    speed_error_pct : float
        Constant error of the actual speed, % of the commanded (``+1`` = 1 % fast).
    ripple_pct : float
        Amplitude of a sinusoidal speed ripple, % of the present speed.
    ripple_freq_hz : float
        Frequency of the ripple, Hz.
    sag_rpm_per_n_m : float
        Speed drop per N m of cutting torque at the spindle, rpm/(N m) (load sag of the drive's
        speed loop).
    """
    accel_rpm_per_s: float = field(default=2000.0, metadata=_meta(
        "rpm/s", "largest rate of change of the drive speed", min=1e-9))
    max_rpm: float = field(default=6000.0, metadata=_meta(
        "rpm", "highest speed the drive runs; every command is limited to it", min=0.0))
    speed_error_pct: float = field(default=0.0, metadata=_meta(
        "%", "constant error of the actual speed relative to the commanded", min=-50.0, max=50.0))
    ripple_pct: float = field(default=0.0, metadata=_meta(
        "%", "amplitude of a sinusoidal speed ripple, share of the present speed", min=0.0, max=50.0))
    ripple_freq_hz: float = field(default=0.0, metadata=_meta(
        "Hz", "frequency of the speed ripple", min=0.0))
    sag_rpm_per_n_m: float = field(default=0.0, metadata=_meta(
        "rpm/(N m)", "speed drop per N m of cutting torque (load sag)", min=0.0))

    def __post_init__(self):
        if self.accel_rpm_per_s <= 0.0:
            raise ValueError(f"accel_rpm_per_s must be > 0, got {self.accel_rpm_per_s}")
        if self.max_rpm < 0.0:
            raise ValueError(f"max_rpm must be >= 0, got {self.max_rpm}")


def surface_speed_rpm(surface_m_per_min, diameter_mm):
    """Spindle speed for a surface speed at a diameter, ``N = V / (pi D)`` (thesis Table 5.1).

    Parameters
    ----------
    surface_m_per_min : float or array_like
        Cutting (surface) speed V, m/min.
    diameter_mm : float or array_like
        Diameter D at the tool, mm; 0 gives ``inf`` (a clamp must then apply).

    Returns
    -------
    float or numpy.ndarray
        Speed in rpm.

    Examples
    --------
    >>> round(surface_speed_rpm(360.0, 114.3), 1)
    1002.6
    """
    d = np.asarray(diameter_mm, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        n = np.asarray(surface_m_per_min, dtype=float) * 1000.0 / (math.pi * d)
    return float(n) if n.ndim == 0 else n


@dataclass(frozen=True)
class SpeedCommand:
    """The modal spindle-speed state of a program: G96/G97, S, the G96 clamp, M152/M153.

    Immutable: every modal change returns a new command, so an interpreter can keep one per
    block.  ``value`` is rpm in G97 and m/min in G96.

    Parameters
    ----------
    mode : {'G97', 'G96'}
        Constant rpm or constant surface speed.
    value : float
        S word: rpm (G97) or surface speed m/min (G96), signed by the direction (M4 negative).
    clamp_rpm : float or None
        The G96 speed clamp (LinuxCNC ``G96 D``, Fanuc ``G50 S``), rpm; ``None`` = no clamp.
        Applies in G96 only, as on both controls.
    max_rpm : float
        The machine's limit, rpm; applies in every mode.
    saved : SpeedCommand or None
        The command an M152 replaced, restored by M153.
    reduction_pct : float or None
        The M152 P word in force, %.

    Examples
    --------
    >>> SpeedCommand().g97(1280.0).rpm(50.0)
    1280.0
    >>> round(SpeedCommand(max_rpm=5000.0).g96(360.0).rpm(6.35))   # machine limit binds
    5000
    """
    mode: str = "G97"
    value: float = 0.0
    clamp_rpm: float | None = None
    max_rpm: float = math.inf
    saved: "SpeedCommand | None" = None
    reduction_pct: float | None = None

    def __post_init__(self):
        if self.mode not in ("G96", "G97"):
            raise ValueError(f"mode must be 'G96' or 'G97', got {self.mode!r}")
        if self.clamp_rpm is not None and self.clamp_rpm < 0.0:
            raise ValueError(f"clamp_rpm must be >= 0, got {self.clamp_rpm}")
        if self.max_rpm < 0.0:
            raise ValueError(f"max_rpm must be >= 0, got {self.max_rpm}")

    def g97(self, rpm: float) -> "SpeedCommand":
        """G97 S rpm: constant spindle speed.

        Parameters
        ----------
        rpm : float
            Spindle speed, rpm (negative for M4).

        Returns
        -------
        SpeedCommand
        """
        return replace(self, mode="G97", value=float(rpm))

    def g96(self, surface_m_per_min: float, clamp_rpm: float | None = None) -> "SpeedCommand":
        """G96 S m/min (optionally ``D`` clamp): constant surface speed.

        Parameters
        ----------
        surface_m_per_min : float
            Surface speed, m/min (negative for M4).
        clamp_rpm : float, optional
            A clamp given on the same block (LinuxCNC ``G96 D``); ``None`` keeps the one in force.

        Returns
        -------
        SpeedCommand
        """
        clamp = self.clamp_rpm if clamp_rpm is None else float(clamp_rpm)
        return replace(self, mode="G96", value=float(surface_m_per_min), clamp_rpm=clamp)

    def with_clamp(self, clamp_rpm: float | None) -> "SpeedCommand":
        """Set the G96 clamp (Fanuc ``G50 S``), rpm; ``None`` removes it.

        Parameters
        ----------
        clamp_rpm : float or None

        Returns
        -------
        SpeedCommand
        """
        return replace(self, clamp_rpm=None if clamp_rpm is None else float(clamp_rpm))

    def rpm(self, diameter_mm):
        """The speed in force at a diameter, rpm (vectorised over diameters).

        Parameters
        ----------
        diameter_mm : float or array_like
            Diameter at the tool, mm (used in G96 only).

        Returns
        -------
        float or numpy.ndarray
            Signed rpm after the G96 clamp and the machine limit.
        """
        if self.mode == "G97":
            n = np.broadcast_to(np.asarray(self.value, dtype=float), np.shape(diameter_mm))
        else:
            n = np.asarray(surface_speed_rpm(self.value, diameter_mm), dtype=float)
        n = np.where(np.isnan(n), 0.0, n)    # 0 m/min at 0 mm
        n = np.clip(n, -self.limit_rpm, self.limit_rpm)
        return float(n) if n.ndim == 0 else n

    @property
    def limit_rpm(self) -> float:
        """The most the command may be, rpm: the machine's limit, and in G96 the clamp."""
        if self.mode == "G97" or self.clamp_rpm is None:
            return self.max_rpm
        return min(self.clamp_rpm, self.max_rpm)

    def c_terms(self) -> tuple[int, float, float]:
        """``(css, value, limit_rpm)``: this command as the C motion takes it
        (``csrc/cnc_motion.h``'s ``pt_move_rate``, the same formula as :meth:`rpm`)."""
        return (int(self.mode == "G96"), float(self.value), float(self.limit_rpm))

    def m152(self, percent: float, diameter_mm: float) -> "SpeedCommand":
        """M152 P%: run at ``percent`` % of the present speed, as G97 at that rpm.

        A second M152 reduces the present (already reduced) speed again; M153 then restores
        the command in force before the first one.

        Parameters
        ----------
        percent : float
            P word, 1-100 %.
        diameter_mm : float
            Present diameter at the tool, mm (fixes the rpm in G96).

        Returns
        -------
        SpeedCommand
        """
        if not 1.0 <= percent <= 100.0:
            raise ValueError(f"M152 P must be 1-100 %, got {percent}")
        present = float(self.rpm(diameter_mm))
        base = self.saved if self.saved is not None else self
        return replace(self, mode="G97", value=present * percent / 100.0, saved=base,
                       reduction_pct=float(percent))

    def m153(self) -> "SpeedCommand":
        """M153: restore the mode and speed that M152 replaced (no change if none is in force).

        Returns
        -------
        SpeedCommand
        """
        if self.saved is None:
            return self
        return replace(self.saved, clamp_rpm=self.clamp_rpm, max_rpm=self.max_rpm)


def rate_limit(target, start: float, max_step: float) -> np.ndarray:
    """Follow ``target`` tick by tick, changing by at most ``max_step`` per tick.

    Equivalent to ``y[k] = clip(target[k], y[k-1] - max_step, y[k-1] + max_step)`` with
    ``y[-1] = start``; a ramp is counted from where it began (``y = y0 +- k max_step``), the
    rounding of :class:`SpindleModel` (``csrc/spindle_drive.h``, in C).

    Parameters
    ----------
    target : array_like
        Target value per tick.
    start : float
        Output before the first tick.
    max_step : float
        Largest change per tick (> 0).

    Returns
    -------
    numpy.ndarray
        The rate-limited output, same length as ``target``.

    Examples
    --------
    >>> rate_limit([10.0, 10.0, 10.0, 0.5, 0.5], start=0.0, max_step=4.0).tolist()
    [4.0, 8.0, 10.0, 6.0, 2.0]
    """
    u = np.ascontiguousarray(target, dtype=np.float64).reshape(-1)
    if max_step <= 0.0:
        raise ValueError(f"max_step must be > 0, got {max_step}")
    y = np.empty(u.size)
    _rtcore.rate_limit(u, float(start), float(max_step), y)
    return y


@dataclass(frozen=True)
class SpindleRun:
    """One chunk of the spindle trajectory, one sample per loop tick.

    Attributes
    ----------
    time_s : numpy.ndarray
        Virtual time at each tick, s (the end of the tick's interval).
    rpm : numpy.ndarray
        Actual speed over each tick, rpm.
    angle_rev : numpy.ndarray
        Spindle angle at each tick, revolutions, continuous; phase = ``angle_rev % 1``.
    drive_rpm : numpy.ndarray
        Speed of the drive before speed error, ripple and sag (the acceleration-limited command).
    """
    time_s: np.ndarray
    rpm: np.ndarray
    angle_rev: np.ndarray
    drive_rpm: np.ndarray


class SpindleModel:
    """The spindle drive, stepped in virtual time in chunks of loop ticks.

    Per tick ``k`` (period ``dt_s``)::

        drive[k]  = rate_limit(command, accel_rpm_per_s * dt_s per tick)
        actual[k] = drive[k] (1 + speed_error_pct/100) (1 + ripple_pct/100 sin(2 pi f t_k))
                    - sign(drive[k]) sag_rpm_per_n_m |torque[k]|     (never through zero)
        angle[k]  = angle[k-1] + actual[k] / 60 * dt_s

    Parameters
    ----------
    settings : SpindleSettings
        Acceleration limit, speed error, ripple, sag, maximum speed.
    dt_s : float
        Loop period, s.
    rpm0 : float, optional
        Drive speed at time 0, rpm.
    angle0_rev : float, optional
        Spindle angle at time 0, revolutions.

    Examples
    --------
    >>> m = SpindleModel(SpindleSettings(speed_error_pct=1.0), dt_s=0.0002, rpm0=1280.0)
    >>> run = m.advance(1280.0, 5000)         # 1 s at a commanded 1280 rpm, 1 % fast
    >>> round(float(run.angle_rev[-1]), 3)    # 1280/60 revs * 1.01
    21.547
    """

    def __init__(self, settings: SpindleSettings, dt_s: float, rpm0: float = 0.0,
                 angle0_rev: float = 0.0):
        if dt_s <= 0.0:
            raise ValueError(f"dt_s must be > 0, got {dt_s}")
        self.settings = settings
        self.dt_s = float(dt_s)
        self._drive_rpm = float(rpm0)
        self._angle_rev = float(angle0_rev)
        self._ticks = 0

    @property
    def time_s(self) -> float:
        """Virtual time of the last tick stepped, s."""
        return self._ticks * self.dt_s

    @property
    def angle_rev(self) -> float:
        """Spindle angle at the last tick stepped, revolutions (continuous)."""
        return self._angle_rev

    @property
    def drive_rpm(self) -> float:
        """Drive speed at the last tick stepped, rpm."""
        return self._drive_rpm

    def advance(self, command_rpm, n_ticks: int, torque_n_m=0.0) -> SpindleRun:
        """Step the spindle ``n_ticks`` loop ticks.

        Parameters
        ----------
        command_rpm : float or array_like
            Commanded speed (scalar, or one per tick), rpm, e.g. ``SpeedCommand.rpm`` of the
            diameter at each tick.  Limited to ``settings.max_rpm``.
        n_ticks : int
            Number of ticks.
        torque_n_m : float or array_like, optional
            Cutting torque at the spindle per tick, N m (``Ft * radius``).  The cutting model
            needs the angle first, so a dry run passes the torque of the previous chunk; the
            sag is a slow effect of the drive's speed loop, so a lag of one short chunk is
            harmless.

        Returns
        -------
        SpindleRun
        """
        s = self.settings
        n = int(n_ticks)
        if n < 0:
            raise ValueError(f"n_ticks must be >= 0, got {n_ticks}")
        cmd = _one_or_n(command_rpm, n, "command_rpm")
        torque = _one_or_n(torque_n_m, n, "torque_n_m")
        t, actual, angle, drive = (np.empty(n) for _ in range(4))
        if n:
            self.take_state(_rtcore.spindle_run(self.c_config, self.c_state, cmd, torque,
                                                t, actual, angle, drive))
        return SpindleRun(time_s=t, rpm=actual, angle_rev=angle, drive_rpm=drive)

    @property
    def c_config(self) -> tuple:
        """The drive's settings as the C drive takes them (``csrc/spindle_drive.h``'s
        ``pt_spindle_cfg``)."""
        s = self.settings
        ripple = s.ripple_pct / 100.0 if s.ripple_pct and s.ripple_freq_hz else 0.0
        return (float(s.max_rpm), s.accel_rpm_per_s * self.dt_s, 1.0 + s.speed_error_pct / 100.0,
                ripple, 2.0 * math.pi * s.ripple_freq_hz, float(s.sag_rpm_per_n_m), self.dt_s)

    @property
    def c_state(self) -> tuple[float, float, int]:
        """``(drive_rpm, angle_rev, ticks)``: the drive's state as the C drive takes it."""
        return (self._drive_rpm, self._angle_rev, self._ticks)

    def take_state(self, state: tuple[float, float, int]) -> None:
        """Continue from a state the C drive returned (see :attr:`c_state`)."""
        self._drive_rpm, self._angle_rev, self._ticks = state


def _one_or_n(values, n: int, name: str) -> np.ndarray:
    """``values`` as contiguous float64: one value (held) or ``n``."""
    a = np.ascontiguousarray(values, dtype=np.float64).reshape(-1)
    if a.size == n or a.size == 1:
        return a
    raise ValueError(f"{name} must be one value or {n} values, got {a.size}")
