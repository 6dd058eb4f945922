"""Plain-Python reference of the schedule player (``csrc/player.c``).

Same state, same equations, same operation order as the C, so the two agree to rounding; the op
semantics are in ``csrc/player.h`` and ``docs/schedule.md``.

Examples
--------
>>> from actuator_rt.schedule import Offset, PhaseSchedule, ProfileOn
>>> sched = PhaseSchedule((Offset(target_um=-10.0, ramp_revs=2.0, sync_index=1),
...                        ProfileOn(amplitude_pp_um=4.0, lobes=2, ramp_revs=1.0, sync_index=1)))
>>> p = Player(sched)
>>> [round(p.eval(PlayerIn(phase_rev=ph, speed_rps=20.0, t_s=ph / 20.0, cnc_sync_index=1)).setpoint_um, 6)
...  for ph in (0.25, 1.25, 2.25, 3.5, 4.0)]
[0.0, -5.0, -10.0, -9.0, -8.0]
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from actuator_rt.profile_series import series_from_block
from actuator_rt.reference.profile import eval_series
from actuator_rt.schedule import OpKind, PhaseSchedule

__all__ = ["PENDING", "ARMED", "RUNNING", "PlayerIn", "PlayerOut", "Player", "PREVIEW_MAX"]

PENDING, ARMED, RUNNING = 0, 1, 2
PREVIEW_MAX = 32            # PT_PLAYER_PREVIEW_MAX
_TWO_PI = 6.28318530717958647692


@dataclass(frozen=True)
class PlayerIn:
    """One tick's input (``pt_player_in``).

    Parameters
    ----------
    phase_rev : float
        Unwrapped phase at which to evaluate (normally the predicted one), rev.
    speed_rps : float
        Spindle speed, rev/s; its sign is the direction of rotation.
    t_s : float
        Time, s (monotonic; only retracts use it).
    cnc_sync_index : int
        Highest sync point the CNC has reached.
    phase_valid : bool
        False until the tracker is homed: nothing starts and the set-point holds.
    z_mm : float
        The CNC's Z, mm (where a profile series varies along Z).
    """
    phase_rev: float
    speed_rps: float
    t_s: float
    cnc_sync_index: int
    phase_valid: bool = True
    z_mm: float = 0.0


@dataclass(frozen=True)
class PlayerOut:
    """One tick's output (``pt_player_out``); all positions um."""
    setpoint_um: float
    base_um: float
    profile_um: float
    op_index: int
    op_state: int
    done: bool
    error: int


class Player:
    """Plays a :class:`PhaseSchedule` (mirror of ``pt_player``).

    Parameters
    ----------
    schedule : PhaseSchedule
        Already validated by construction.
    initial_um : float
        Base offset at the start, um.
    """

    def __init__(self, schedule: PhaseSchedule, initial_um: float = 0.0):
        if not math.isfinite(initial_um):
            raise ValueError(f"initial_um must be finite, got {initial_um!r}")
        self.records, pool = schedule.records_and_pool()
        self.series = {rec[3]: series_from_block(pool, rec[3]) for rec in self.records
                       if rec[0] == OpKind.TABLE_ON}
        self.table = None
        self.op = 0
        self.state = PENDING
        self.dir = 1
        self.start_phase = 0.0
        self.start_t = 0.0
        self.start_base_um = 0.0
        self.start_gain = 0.0
        self.start_total_um = 0.0
        self.retract_target_um = 0.0
        self.free_valid = False
        self.free_phase = 0.0
        self.free_t = 0.0
        self.base_um = float(initial_um)
        self.gain = 0.0
        self.profile_on = False
        self.lobes = 0
        self.amplitude_pp_um = 0.0
        self.phase_deg = 0.0
        self.last_setpoint_um = float(initial_um)

    def copy(self) -> "Player":
        """An independent copy of the state (the schedule records are shared, read-only)."""
        other = object.__new__(Player)
        other.__dict__.update(self.__dict__)
        return other

    def _profile(self, phase_rev: float, z_mm: float) -> float:
        if not self.profile_on:
            return 0.0
        if self.table is not None:
            return self.gain * float(eval_series(self.table, phase_rev - self.phase_deg / 360.0, z_mm))
        lobe = float(self.lobes) * (phase_rev - self.phase_deg / 360.0)
        lobe = lobe - math.floor(lobe)          # within one lobe: a small argument for cos
        return self.gain * (0.5 * self.amplitude_pp_um) * math.cos(_TWO_PI * lobe)

    def _begin(self, rec, inp: PlayerIn) -> None:
        kind = rec[0]
        self.start_base_um = self.base_um
        self.start_gain = self.gain
        if kind == OpKind.TABLE_ON:
            self.profile_on = True
            self.table = self.series[rec[3]]
            self.phase_deg = rec[7]
            self.gain = 0.0
            self.start_gain = 0.0
        elif kind == OpKind.PROFILE_ON:
            self.profile_on = True
            self.table = None
            self.lobes = rec[3]
            self.amplitude_pp_um = rec[6]
            self.phase_deg = rec[7]
            self.gain = 0.0
            self.start_gain = 0.0
        elif kind == OpKind.RETRACT:
            self.start_total_um = self.base_um + self._profile(inp.phase_rev, inp.z_mm)
            self.retract_target_um = -rec[4] if -rec[4] < self.start_total_um else self.start_total_um
            self.profile_on = False
            self.gain = 0.0
            self.base_um = self.start_total_um

    def _progress(self, rec, phase_rev: float) -> float:
        u = float(self.dir) * (phase_rev - self.start_phase) / rec[5]
        if u < 0.0:
            return 0.0
        if u > 1.0:
            return 1.0
        return u

    def _run(self, rec, inp: PlayerIn) -> bool:
        kind = rec[0]
        if kind == OpKind.OFFSET:
            u = self._progress(rec, inp.phase_rev)
            if u < 1.0:
                self.base_um = self.start_base_um + (rec[4] - self.start_base_um) * u
                return False
            self.base_um = rec[4]
        elif kind in (OpKind.PROFILE_ON, OpKind.TABLE_ON):
            u = self._progress(rec, inp.phase_rev)
            if u < 1.0:
                self.gain = u
                return False
            self.gain = 1.0
        elif kind == OpKind.PROFILE_OFF:
            u = self._progress(rec, inp.phase_rev)
            if u < 1.0:
                self.gain = self.start_gain * (1.0 - u)
                return False
            self.gain = 0.0
            self.profile_on = False
        elif kind == OpKind.RETRACT:
            elapsed_s = inp.t_s - self.start_t
            if elapsed_s < 0.0:
                elapsed_s = 0.0
            base = self.start_total_um - rec[8] * elapsed_s
            if base > self.retract_target_um:
                self.base_um = base
                return False
            self.base_um = self.retract_target_um
            self.free_valid = True
            self.free_phase = inp.phase_rev
            self.free_t = self.start_t + (self.start_total_um - self.retract_target_um) / rec[8]
            return True
        else:
            if inp.cnc_sync_index > rec[1]:
                self.free_valid = True
                self.free_phase = inp.phase_rev
                self.free_t = inp.t_s
                return True
            return False
        self.free_valid = True
        self.free_phase = self.start_phase + float(self.dir) * rec[5]
        self.free_t = inp.t_s
        return True

    def _out(self, profile_um: float) -> PlayerOut:
        n = len(self.records)
        done = self.op >= n or (self.records[self.op][0] == OpKind.WAIT and self.state == RUNNING)
        return PlayerOut(self.last_setpoint_um, self.base_um, profile_um, self.op, self.state,
                         bool(done), 0)

    def eval(self, inp: PlayerIn) -> PlayerOut:
        """One tick: advances the ops and evaluates the set-point (``pt_player_eval``)."""
        dir_now = -1 if inp.speed_rps < 0.0 else 1
        self.free_valid = False
        if not inp.phase_valid or not (math.isfinite(inp.phase_rev) and math.isfinite(inp.t_s)
                                       and math.isfinite(inp.speed_rps)):
            return self._out(self.last_setpoint_um - self.base_um)
        n = len(self.records)
        guard = 0
        while guard <= n and self.op < n:
            rec = self.records[self.op]
            if self.state == PENDING:
                ref_phase = self.free_phase if self.free_valid else inp.phase_rev
                ref_t = self.free_t if self.free_valid else inp.t_s
                if inp.cnc_sync_index < rec[1]:
                    break
                self.dir = dir_now
                self.start_t = ref_t
                if rec[2]:
                    self.start_phase = float(math.ceil(ref_phase)) if self.dir > 0 else float(math.floor(ref_phase))
                    self.state = ARMED
                else:
                    self.start_phase = ref_phase
                    self._begin(rec, inp)
                    self.state = RUNNING
            if self.state == ARMED:
                if float(self.dir) * (inp.phase_rev - self.start_phase) < 0.0:
                    break
                self.start_t = inp.t_s
                self._begin(rec, inp)
                self.state = RUNNING
            self.free_valid = False
            if not self._run(rec, inp):
                break
            self.op += 1
            self.state = PENDING
            guard += 1
        profile_um = self._profile(inp.phase_rev, inp.z_mm)
        self.last_setpoint_um = self.base_um + profile_um
        return self._out(profile_um)

    def preview(self, inp: PlayerIn, dt_s: float, n: int) -> list[float]:
        """Set-points at k = 1..n ticks ahead at constant speed, without changing the state.

        Parameters
        ----------
        inp : PlayerIn
            This tick's input (the one just given to :meth:`eval`).
        dt_s : float
            Tick period, s.
        n : int
            Number of ticks; cut to PREVIEW_MAX.

        Returns
        -------
        list of float
            Set-points, um.
        """
        ahead = self.copy()
        out = []
        for k in range(1, min(n, PREVIEW_MAX) + 1):
            ink = PlayerIn(inp.phase_rev + float(k) * inp.speed_rps * dt_s, inp.speed_rps,
                           inp.t_s + float(k) * dt_s, inp.cnc_sync_index, inp.phase_valid, inp.z_mm)
            out.append(ahead.eval(ink).setpoint_um)
        return out

