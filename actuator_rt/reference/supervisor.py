"""Plain-Python reference of the supervisor (``csrc/supervisor.c``): named latched faults, safe state.

Same checks, same priority, same operation order as the C.  What trips each fault, the safe
state and how to clear it: ``docs/faults.md``.

Examples
--------
>>> cfg = SupervisorConfig(dt_s=0.0002, stroke_min_um=-16.9, stroke_max_um=16.9,
...                        slew_limit_um_per_s=40000.0, sensor_range_um=60.0, capacitance_nf=650.0,
...                        capacitance_rise_per_v=0.0003, bias_v=500.0, current_limit_a=0.15,
...                        hold_s=0.0004, retract_rate_um_per_s=5000.0, standoff_um=-15.0)
>>> sup = Supervisor(cfg, initial_um=2.0)
>>> ok = SupervisorIn(setpoint_um=2.0, sensor_um=2.0)
>>> sup.step(ok).state, sup.step(ok._replace(estop=True)).fault
(0, 1)
>>> [round(sup.step(ok).setpoint_um, 3) for _ in range(5)]   # hold 2 ticks, then 1 um per tick
[2.0, 2.0, 1.0, 0.0, -1.0]
>>> fault_name(sup.fault)
'estop'
"""

from __future__ import annotations

import math
from enum import IntEnum
from typing import NamedTuple

from actuator_rt.loop_config import SupervisorConfig

__all__ = ["Fault", "SafeState", "fault_name", "SupervisorConfig", "SupervisorIn", "SupervisorOut",
           "Supervisor"]

_SLEW_TOL = 1e-9


class Fault(IntEnum):
    """``pt_fault_code``, in priority order (the lowest true code is the one latched)."""
    NONE = 0
    ESTOP = 1
    DEADLINE_OVERRUN = 2
    LINK_SILENCE = 3
    SENSOR_RANGE = 4
    MISSING_INDEX = 5
    MISPLACED_INDEX = 6
    AMPLIFIER_CURRENT = 7
    STROKE_LIMIT = 8
    SLEW_LIMIT = 9
    CONFIG = 10


class SafeState(IntEnum):
    """``pt_safe_state``."""
    RUN = 0
    HOLD = 1
    RETRACT = 2
    SAFE = 3


def fault_name(code: int) -> str:
    """The name of a fault code, as ``pt_fault_name`` gives it.

    Parameters
    ----------
    code : int
        A fault code.

    Returns
    -------
    str
        ``"estop"``, ``"slew_limit"``, ...; ``"none"`` for 0 and ``"unknown"`` otherwise.

    Examples
    --------
    >>> fault_name(7), fault_name(0), fault_name(99)
    ('amplifier_current', 'none', 'unknown')
    """
    try:
        return Fault(code).name.lower()
    except ValueError:
        return "unknown"



class SupervisorIn(NamedTuple):
    """One tick's input (``pt_supervisor_in``)."""
    setpoint_um: float
    sensor_um: float
    sensor_in_range: bool = True
    amp_cmd_v: float = 0.0
    tracker_fault: int = 0
    deadline_overrun: bool = False
    ticks_since_host_msg: int = 0
    estop: bool = False


class SupervisorOut(NamedTuple):
    """One tick's output (``pt_supervisor_out``)."""
    setpoint_um: float
    current_a: float
    fault: int
    fault_mask: int
    state: int
    use_feedback: bool


def _bit(code: Fault) -> int:
    return 1 << int(code)


class Supervisor:
    """Latched named faults and the safe state machine (mirror of ``pt_supervisor``).

    Parameters
    ----------
    cfg : SupervisorConfig
        Settings; an unusable one latches ``config`` as the C does.
    initial_um : float
        Set-point at start, um.
    """

    def __init__(self, cfg: SupervisorConfig, initial_um: float = 0.0):
        self.cfg = cfg
        self.state = SafeState.RUN
        self.fault = Fault.NONE
        self.fault_mask = 0
        self.setpoint_um = float(initial_um) if math.isfinite(initial_um) else 0.0
        self.hold_um = self.setpoint_um
        self.hold_ticks = 0
        self.hold_elapsed = 0
        self.have_u = False
        self.u_prev_v = 0.0
        self.current_a = 0.0
        self.over_ticks = 0
        self.sensor_good = False
        self.sensor_last_um = 0.0
        if cfg.problems() or not math.isfinite(initial_um):
            self.fault = Fault.CONFIG
            self.fault_mask = _bit(Fault.CONFIG)
            self.state = SafeState.SAFE
            self.setpoint_um = self.setpoint_um if self.setpoint_um < 0.0 else 0.0
            self.hold_um = self.setpoint_um
            return
        self.hold_ticks = int(math.ceil(cfg.hold_s / cfg.dt_s - 1e-9))

    def _detect(self, inp: SupervisorIn) -> int:
        c = self.cfg
        mask = 0
        u = inp.amp_cmd_v
        if not math.isfinite(u):
            over = True
        elif not self.have_u:
            self.have_u = True
            self.u_prev_v = u
            self.current_a = 0.0
            over = False
        else:
            cap_f = c.capacitance_nf * 1e-9 * (1.0 + c.capacitance_rise_per_v * (c.bias_v + u))
            self.current_a = cap_f * (u - self.u_prev_v) / c.dt_s
            self.u_prev_v = u
            over = abs(self.current_a) > c.current_limit_a
        self.over_ticks = self.over_ticks + 1 if over else 0
        if inp.estop:
            mask |= _bit(Fault.ESTOP)
        if inp.deadline_overrun:
            mask |= _bit(Fault.DEADLINE_OVERRUN)
        if c.link_timeout_ticks > 0 and inp.ticks_since_host_msg > c.link_timeout_ticks:
            mask |= _bit(Fault.LINK_SILENCE)
        if not inp.sensor_in_range or not math.isfinite(inp.sensor_um) or abs(inp.sensor_um) > c.sensor_range_um:
            mask |= _bit(Fault.SENSOR_RANGE)
        if inp.tracker_fault == 1:
            mask |= _bit(Fault.MISSING_INDEX)
        elif inp.tracker_fault != 0:
            mask |= _bit(Fault.MISPLACED_INDEX)
        if self.over_ticks >= c.current_trip_ticks:
            mask |= _bit(Fault.AMPLIFIER_CURRENT)
        if self.state == SafeState.RUN:
            req = inp.setpoint_um
            if not math.isfinite(req) or req < c.stroke_min_um or req > c.stroke_max_um:
                mask |= _bit(Fault.STROKE_LIMIT)
            elif abs(req - self.setpoint_um) > c.slew_limit_um_per_s * c.dt_s * (1.0 + _SLEW_TOL):
                mask |= _bit(Fault.SLEW_LIMIT)
        return mask

    def _retract(self) -> None:
        c = self.cfg
        if self.setpoint_um <= c.standoff_um:
            self.state = SafeState.SAFE
            return
        nxt = self.setpoint_um - c.retract_rate_um_per_s * c.dt_s
        if nxt <= c.standoff_um:
            self.setpoint_um = c.standoff_um
            self.state = SafeState.SAFE
        else:
            self.setpoint_um = nxt

    def step(self, inp: SupervisorIn) -> SupervisorOut:
        """One tick (``pt_supervisor_step``)."""
        mask = self._detect(inp)
        sensor_bit = _bit(Fault.SENSOR_RANGE)
        self.fault_mask |= mask
        if self.state == SafeState.RUN:
            if mask == 0:
                self.setpoint_um = inp.setpoint_um
            else:
                self.fault = Fault(next(code for code in Fault if code and mask & _bit(code)))
                self.hold_um = self.setpoint_um
                # down to the reading, but never beyond the stroke's end (supervisor.c)
                if not mask & sensor_bit:
                    self.hold_um = min(self.hold_um, max(inp.sensor_um, self.cfg.stroke_min_um))
                elif self.sensor_good:
                    self.hold_um = min(self.hold_um,
                                       max(self.sensor_last_um, self.cfg.stroke_min_um))
                self.setpoint_um = self.hold_um
                self.hold_elapsed = 0
                self.state = SafeState.HOLD
        elif self.state == SafeState.HOLD:
            if self.hold_elapsed < self.hold_ticks:
                self.hold_elapsed += 1
            else:
                self.state = SafeState.RETRACT
                self._retract()
        elif self.state == SafeState.RETRACT:
            self._retract()
        if not mask & sensor_bit:
            self.sensor_good = True
            self.sensor_last_um = inp.sensor_um
        return SupervisorOut(self.setpoint_um, self.current_a, int(self.fault), self.fault_mask,
                             int(self.state), not self.fault_mask & sensor_bit)

    def clear(self) -> None:
        """Clears the latch (``pt_supervisor_clear``); ``config`` cannot be cleared."""
        if self.fault == Fault.CONFIG:
            return
        self.state = SafeState.RUN
        self.fault = Fault.NONE
        self.fault_mask = 0
        self.over_ticks = 0
        self.hold_elapsed = 0
