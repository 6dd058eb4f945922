"""The spindle as the loop sees it in a dry run: the tick's encoder inputs, and the true phase.

``sync='phase'`` (ours): the loop reads the spindle encoder, which the mock CNC's trace carries
(count, index latch, index serial).  ``sync='time'`` (the thesis' scheme, Sec 5.2): the actuator's
clock runs from the *commanded* spindle speed, restarted in phase with the spindle each time the
CNC has brought it to speed (the best such a scheme can do); here that clock drives an encoder
of the same resolution, so the tick -- the same C tick -- tracks the commanded angle instead of
the real one, and a speed error drifts the profile round the part.

:class:`TruePhase` is the real spindle's phase on the loop's zero (the first index), what the
metrics and the ideal set-point are measured against.

Examples
--------
>>> tp = TruePhase(counts_per_rev=4)              # phase 0 at the first index crossed (1 rev)
>>> ph, homed = tp.phase(np.array([0.9, 1.1, 1.6]))
>>> ph.tolist(), homed.tolist()
([-0.125, 0.125, 0.625], [False, True, True])
"""

from __future__ import annotations

import copy

import numpy as np  # noqa: F401  (also the doctest's)

from actuator_rt import _rtcore
from actuator_rt.encoder_sim import EncoderSim, EncoderSpec
from spindle_sync.cnc_trace import MOTION_CODES

__all__ = ["LoopEncoder", "TruePhase"]

_SPINDLE_WAIT = MOTION_CODES["spindle_wait"]


class LoopEncoder:
    """The encoder inputs of the tick, chunk by chunk, and their continuation for a probe.

    Parameters
    ----------
    mode : str
        ``'phase'`` (the spindle's encoder) or ``'time'`` (an encoder on the commanded angle).
    spec : EncoderSpec
        The machine's encoder (resolution, offset and injected faults).
    dt_s : float
        Tick period, s.
    """

    def __init__(self, mode: str, spec: EncoderSpec, dt_s: float):
        if mode not in ("phase", "time"):
            raise ValueError(f"sync must be 'phase' or 'time', got {mode!r}")
        self.mode = mode
        self.dt_s = float(dt_s)
        self._spec = spec
        self._sim = EncoderSim(spec)       # time mode: the encoder on the commanded angle
        self._believed = 0.0               # time mode: the integrated commanded angle, rev
        self._was_waiting = False
        self._angle = 0.0                  # the angle the encoder last saw, rev
        self._rev_per_tick = 0.0

    def chunk(self, tr) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(count, index_latch, index_serial)`` of the ticks of a CNC trace chunk (uint32).

        Parameters
        ----------
        tr : spindle_sync.cnc_trace.CncTrace

        Returns
        -------
        tuple of numpy.ndarray
        """
        n = len(tr)
        if n == 0:
            z = np.zeros(0, dtype=np.uint32)
            return z, z, z
        if self.mode == "phase":
            angle = tr.angle_rev
            out = (tr.encoder_count, tr.index_latch, tr.index_serial)
            self._last = (int(tr.index_latch[-1]), int(tr.index_serial[-1]))
            self._rev_per_tick = float(tr.rpm[-1]) / 60.0 * self.dt_s
        else:
            cmd = tr.command_rpm / 60.0 * self.dt_s
            angle = self._believed + np.cumsum(cmd)
            # re-start the clock in phase whenever the CNC has brought the spindle to speed
            waiting = tr.state == _SPINDLE_WAIT
            prev = np.concatenate(([self._was_waiting], waiting[:-1]))
            ends = np.flatnonzero(prev & ~waiting)
            if ends.size:
                e = int(ends[-1])
                angle[e:] = tr.angle_rev[e] + np.cumsum(cmd[e:]) - cmd[e]
            self._believed = float(angle[-1])
            self._was_waiting = bool(waiting[-1])
            out = self._sim.run(angle)
            self._rev_per_tick = float(cmd[-1])
        self._angle = float(angle[-1])
        return out

    def ahead(self, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The encoder inputs of the next ``n`` ticks if the spindle keeps its present speed,
        without changing this encoder's state (the loop's done probe)."""
        k = np.arange(1, int(n) + 1, dtype=np.float64)
        if self.mode == "phase":
            # the CNC's encoder where the chunk left it
            sim = EncoderSim(self._spec)
            sim.resume(self._angle, *self._last)
        else:
            sim = copy.copy(self._sim)
        return sim.run(self._angle + k * self._rev_per_tick)


class TruePhase:
    """The real spindle phase on the loop's zero: the encoder cell centre, 0 at the first index.

    Parameters
    ----------
    counts_per_rev : int
        Encoder counts per revolution (the phase is quantised like the loop's).
    """

    def __init__(self, counts_per_rev: int):
        self.cpr = int(counts_per_rev)
        # (rev0 known, rev0, origin known, origin rev, homed): csrc/dry_run.h
        self._state = (False, 0, False, 0.0, False)

    @property
    def origin(self) -> float | None:
        """The revolution of the first index crossed (None before it)."""
        return self._state[3] if self._state[2] else None

    def phase(self, angle_rev: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(phase rev, valid) of a chunk of true spindle angles.

        Parameters
        ----------
        angle_rev : numpy.ndarray
            The spindle's angle per tick, rev.

        Returns
        -------
        tuple of numpy.ndarray
            Phase (rev, 0 at the first index; before it relative to revolution 0) and whether
            the first index has been seen.
        """
        n = np.size(angle_rev)
        phase, speed, valid = np.empty(n), np.empty(n), np.empty(n, dtype=np.uint32)
        self.run_into(angle_rev, 1.0, phase, speed, valid)
        return phase, valid.astype(bool)

    def run_into(self, angle_rev, dt_s: float, phase_rev, speed_rps, valid) -> None:
        """The phase (rev), its speed (rev/s: central differences over ``dt_s``, one-sided at
        the chunk's ends) and whether homed (uint32 0/1) of a chunk, into the given arrays (in
        C, ``csrc/dry_run.h``)."""
        self._state = _rtcore.true_phase(self.cpr, self._state,
                                         np.ascontiguousarray(angle_rev, dtype=np.float64),
                                         float(dt_s), phase_rev, speed_rps, valid)
