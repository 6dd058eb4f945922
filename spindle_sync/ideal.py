"""What the program asks of the actuator at the real spindle angle: the measure of a run.

The ideal set-point is the C schedule player (:class:`actuator_rt.rt.SchedulePlayer`) on the
job's schedule, evaluated at the spindle's true phase.  The schedule *is* the program: every
profile at its own ``P`` and ``R`` (the loop's feedforward, not the schedule, makes up for the
loop's lag and gain: :mod:`actuator_rt.setup`).  The loop reaches what it is asked for with its
preview: it evaluates the schedule ``P`` ticks ahead (``P`` = the feedforward's preview) and so
sees a sync point ``P`` ticks after the CNC reached its block; an operation a sync point starts
therefore begins ``P`` ticks later for the loop, and the ideal counts from there too (a few
milliseconds: at 5 kHz and ``P = 6``, 1.2 ms).  The dry run and the live report both measure
against this one ideal.

Examples
--------
>>> import numpy as np
>>> from actuator_rt.schedule import Offset, PhaseSchedule
>>> sched = PhaseSchedule((Offset(target_um=-4.0, ramp_revs=1.0, sync_index=1),))
>>> ideal = IdealSetpoint(sched, preview_ticks=2)
>>> ph = np.arange(6) * 0.25
>>> ideal.run(ph, 1.0, ph, np.array([0, 1, 1, 1, 1, 1]), 1).setpoint_um.tolist()
[0.0, 0.0, 0.0, 0.0, -1.0, -2.0]
"""

from __future__ import annotations

import numpy as np

from actuator_rt.rt import PlayerTrace, SchedulePlayer
from actuator_rt.schedule import PhaseSchedule

__all__ = ["IdealSetpoint", "played_ahead"]


def played_ahead(values: np.ndarray, preview_ticks: int) -> np.ndarray:
    """Per tick, ``values`` ``preview_ticks`` later (the last held at the end): what the loop's
    player, ``P`` ticks ahead, sees at each tick (its op in force, its phase).

    Examples
    --------
    >>> played_ahead(np.array([0, 0, 1, 2]), 2).tolist()
    [1, 2, 2, 2]
    """
    n = values.size
    return values[np.minimum(np.arange(n) + int(preview_ticks), n - 1)] if n else values


class IdealSetpoint:
    """The ideal set-point, chunk by chunk (the sync points held back by the loop's preview).

    Parameters
    ----------
    schedule : PhaseSchedule
        The job's schedule.
    preview_ticks : int
        The loop set-up's preview ``P``, ticks.
    """

    def __init__(self, schedule: PhaseSchedule, preview_ticks: int):
        self._player = SchedulePlayer(schedule)
        self._pending = np.zeros(max(int(preview_ticks), 0), dtype=np.uint32)

    @classmethod
    def of(cls, prepared) -> "IdealSetpoint":
        """The ideal of a prepared program (its schedule, its loop's preview)."""
        return cls(prepared.schedule.schedule, prepared.setup.preview_ticks)

    def run(self, phase_rev, speed_rps, t_s, sync_index, phase_valid, z_mm=0.0) -> PlayerTrace:
        """Evaluate the next ticks (arguments as :meth:`actuator_rt.rt.SchedulePlayer.run`;
        ``z_mm`` the CNC's Z, mm, where a profile table (M156) varies along it)."""
        sync = np.broadcast_to(np.asarray(sync_index, dtype=np.int64), np.shape(phase_rev))
        return self._player.run(phase_rev, speed_rps, t_s, self._held_back(sync), phase_valid,
                                z_mm)

    def run_into(self, out: dict, phase_rev, speed_rps, t_s, sync_index, phase_valid,
                 z_mm) -> None:
        """:meth:`run` into the named outputs ``out`` (as
        :meth:`actuator_rt.rt.SchedulePlayer.run_named`: ``setpoint_um``, ``gain``, ...), the
        inputs typed as it takes them (``sync_index``, ``phase_valid`` uint32)."""
        self._player.run_named({"phase_rev": phase_rev, "speed_rps": speed_rps, "t_s": t_s,
                                "cnc_sync_index": self._held_back(sync_index),
                                "phase_valid": phase_valid, "z_mm": z_mm, **out})

    def _held_back(self, sync: np.ndarray) -> np.ndarray:
        """The sync indices ``P`` ticks later (the loop's preview), continuing across calls."""
        if not self._pending.size:
            return sync
        both = np.concatenate((self._pending, sync))
        self._pending = both[sync.size:]
        return both[:sync.size]
