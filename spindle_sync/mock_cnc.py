"""The built-in mock CNC: runs an expanded CNC program in virtual time, tick by tick.

:class:`MockCnc` reads the CNC program that :func:`gcode_ext.expand.expand_program` wrote (LinuxCNC
or Fanuc dialect, handshakes included) through the same front end and interpreter as ``piezoturn
check`` (:func:`gcode_ext.executor.execute`, :class:`gcode_ext.interpreter.Interpreter`), block by
block, and executes each block's canonical moves in virtual time at the loop period ``dt_s``:

* rapids at the machine's rapid rate, feeds per minute, per revolution (from the **actual**
  spindle speed, so acceleration, speed error, ripple and sag show in the feed) and inverse time,
  never faster than the rapid rate; arcs along their circle (or spiral); threads as feeds per
  revolution; dwells; canned cycles held at their start for the interpreter's time estimate;
* the spindle through :class:`spindle_sync.spindle.SpindleModel` (acceleration limit, speed
  error, ripple, load sag), commanded by a :class:`spindle_sync.spindle.SpeedCommand` built from
  the block's modal state: G97 rpm, or G96 from the present diameter ``2 |X|`` with the clamp,
  recomputed every tick while the tool moves; after M3/M4 the CNC waits until the drive is at
  speed (:attr:`CncSettings.wait_at_speed`);
* the spindle encoder (count, index latch, index serial) through
  :class:`actuator_rt.encoder_sim.EncoderSim`;
* the handshakes with the actuator side: LinuxCNC ``M68 E<n> Q<k>`` publishes sync index ``k``
  on the machine's sync output, ``M66 P<n> L3 Q<t>`` stops the motion (the spindle keeps turning)
  until the done input is high or ``t`` s have passed, and then sets ``#5399`` (the input's
  value, or -1 on a timeout) for the program's ``(ABORT, ...)`` test; Fanuc's sync PLC M-code
  publishes ``#<sync_index_var>``, and its polling loop reads ``#<done_index_var>`` (the index of
  the last operation done) and the millisecond timer ``#3001`` kept in virtual time.

An ``(ABORT, ...)``, a Fanuc ``#3000`` alarm, a soft-limit violation or a program error stops the
motion and the spindle and sets :attr:`MockCnc.alarm` (a :class:`CncAlarm` naming the CNC
program's line and, when the message names it, the line of the extended source).

Lockstep with the actuator
--------------------------
The CNC runs in chunks: :meth:`MockCnc.advance` steps ``n_ticks`` ticks and returns a
:class:`~spindle_sync.cnc_trace.CncTrace` of them.  At the start of every chunk, and only then,
it asks the actuator side (any object with the :class:`ActuatorSide` method ``done_index``) which
operations are complete, so a dry run alternates ``cnc.advance(n)`` with ``n`` ticks of the C
loop fed from the trace (encoder count, index, sync index) and reports the loop's done flag
back through a :class:`DoneFlag`.  A wait therefore resumes at most one chunk after the actuator
finished: with 1-10 ms chunks (5-50 ticks at 5 kHz) that is the latency of a real handshake
through HAL or a PLC scan.  Without an actuator every operation counts as done at once.

Driving it block by block
-------------------------
The program may be an iterable of lines read lazily (the executor reads only as far as the next
block needs), and ``lines_ready`` tells the CNC whether it may ask for the next block now: when
it returns False the CNC holds (state ``starved``) for the rest of the chunk, as a CNC whose DNC
buffer ran empty.  A serial (DNC, XON/XOFF) wrapper keeps a line buffer, returns True from
``lines_ready`` once it holds enough lines (or the transfer ended), and iterates the buffer as
the program.

Examples
--------
>>> cnc = MockCnc('''G21 G18 G8 G94
... G97 S600 M3
... G0 X10 Z1
... G95 G1 Z-1 F0.1
... M5
... M2''', dt_s=0.001, spindle=SpindleSettings(accel_rpm_per_s=6000.0, max_rpm=3000.0))
>>> trace = cnc.run(chunk_ticks=10)
>>> cnc.finished, cnc.alarm is None
(True, True)
>>> feed = trace.where("feed")           # 2 mm at 0.1 mm/rev x 10 rev/s = 2 s
>>> round(float(feed.sum()) * 0.001, 2), float(trace.z_mm[-1])
(2.0, -1.0)
"""

from __future__ import annotations

import copy
import math
import re
from collections import deque
from dataclasses import dataclass, field, fields
from typing import Callable, Iterable, Protocol, Sequence

import numpy as np

from actuator_rt import _rtcore
from actuator_rt.encoder_sim import EncoderSim, EncoderSpec
from gcode_ext.errors import Diagnostics
from gcode_ext.executor import execute
from gcode_ext.interpreter import InterpretedBlock, Interpreter
from gcode_ext.machine import MachineConfig
from gcode_ext.modal import ModalState
from gcode_ext.motion import Move, arc_sweep_rad
from gcode_ext.parameters import Parameters
from spindle_sync.cnc_trace import MOTION_CODES, CncTrace

_TRACE_FIELDS = tuple(f.name for f in fields(CncTrace))
_DONE, _SYNC = _TRACE_FIELDS.index("done"), _TRACE_FIELDS.index("sync_index")
from spindle_sync.spindle import SpeedCommand, SpindleModel, SpindleSettings

__all__ = ["ActuatorSide", "DoneFlag", "DelayedActuator", "CncSettings", "CncAlarm", "CncEvent",
           "MockCnc", "spindle_settings_for", "encoder_spec_for"]

_ALL_DONE = (1 << 31) - 1   # the done index without an actuator: everything, at once
_LINE_IN_MESSAGE = re.compile(r"\bline\s+(\d+)\b", re.IGNORECASE)


# ---------------------------------------------------------------------------------------- actuator
class ActuatorSide(Protocol):
    """What the mock CNC needs from the actuator side: which operations are complete."""

    def done_index(self, time_s: float, sync_index: int) -> int:
        """The highest sync index whose operation, and every one before it, is complete.

        Called once at the start of every chunk.

        Parameters
        ----------
        time_s : float
            Virtual time of the chunk start, s.
        sync_index : int
            The sync index the CNC has published so far (0 before the first).

        Returns
        -------
        int
            0 when none is complete; ``sync_index`` when everything published is.
        """


class DoneFlag:
    """An actuator side that is a flag: the dry run sets :attr:`done` from the C loop's output.

    The C loop's done output is high while every operation it has been told of is complete, so
    the flag stands for "done through the index published at the last query".

    Parameters
    ----------
    done : bool
        Initial value.

    Examples
    --------
    >>> flag = DoneFlag()
    >>> flag.done_index(0.0, 3)
    3
    >>> flag.done = False
    >>> flag.done_index(0.01, 4)
    3
    """

    def __init__(self, done: bool = True):
        self.done = bool(done)

    def done_index(self, time_s: float, sync_index: int) -> int:
        """See :meth:`ActuatorSide.done_index`."""
        return int(sync_index) if self.done else max(int(sync_index) - 1, 0)


class DelayedActuator:
    """A fake actuator: each operation takes a fixed time, in order, from when it is seen.

    Operation ``k`` starts when the CNC has published index ``k`` (seen at a chunk start) and
    operation ``k - 1`` is done; it is done ``op_time_s`` later.

    Parameters
    ----------
    op_time_s : float or sequence of float
        Duration of every operation, s, or one per sync index (1, 2, ...; the last repeats);
        ``math.inf`` never completes (to provoke a handshake timeout).

    Examples
    --------
    >>> act = DelayedActuator(0.5)
    >>> act.done_index(0.0, 1), act.done_index(0.4, 1), act.done_index(0.5, 1)
    (0, 0, 1)
    >>> act.done_at_s
    {1: 0.5}
    """

    def __init__(self, op_time_s: float | Sequence[float]):
        durations = [float(op_time_s)] if np.ndim(op_time_s) == 0 else [float(v) for v in op_time_s]
        if not durations or min(durations) < 0.0:
            raise ValueError(f"op_time_s must be >= 0 (one or more values), got {op_time_s!r}")
        self._durations = durations
        self.seen_at_s: dict[int, float] = {}
        """Virtual time each sync index was first seen, s."""
        self.done_at_s: dict[int, float] = {}
        """Virtual time each operation completes, s (filled as indices are seen)."""

    def _duration(self, k: int) -> float:
        return self._durations[min(k, len(self._durations)) - 1]

    def done_index(self, time_s: float, sync_index: int) -> int:
        """See :meth:`ActuatorSide.done_index`."""
        for k in range(len(self.seen_at_s) + 1, int(sync_index) + 1):
            self.seen_at_s[k] = time_s
            start = max(time_s, self.done_at_s.get(k - 1, time_s))
            self.done_at_s[k] = start + self._duration(k)
        done = 0
        while done + 1 in self.done_at_s and self.done_at_s[done + 1] <= time_s + 1e-12:
            done += 1
        return done


# ---------------------------------------------------------------------------------------- settings
@dataclass(frozen=True)
class CncSettings:
    """Behaviour of the mock CNC that the machine config does not describe.

    Parameters
    ----------
    x_limits_mm : tuple of float or None
        Soft limits of X as a radius ``(min, max)``, mm, program coordinates; ``None`` = none.
        A move that would leave them is refused with an ``E_SOFT_LIMIT`` alarm before it starts.
    z_limits_mm : tuple of float or None
        Soft limits of Z ``(min, max)``, mm; ``None`` = none.
    wait_at_speed : bool
        After M3/M4 hold the motion until the spindle drive is at speed (LinuxCNC with
        ``spindle.at-speed`` wired, a Fanuc spindle speed arrival signal).
    at_speed_tolerance_pct : float
        The drive is at speed within this share of the command, %.
    max_iterations : int
        Loop limit of the executor (a Fanuc handshake polls in a loop: 20 polls/s of waiting).
    lookahead_ticks : int
        Motion that does not depend on the actuator (no wait in progress) is computed in
        batches of up to this many ticks and served from them, which keeps the cost per move
        rather than per chunk; 0 computes chunk by chunk.  The results are the same; only
        :attr:`MockCnc.events` may hold entries up to one batch ahead of the ticks served.
    """

    x_limits_mm: tuple[float, float] | None = field(default=None, metadata={
        "unit": "mm", "doc": "soft limits of X (radius), program coordinates; none if omitted"})
    z_limits_mm: tuple[float, float] | None = field(default=None, metadata={
        "unit": "mm", "doc": "soft limits of Z, program coordinates; none if omitted"})
    wait_at_speed: bool = field(default=True, metadata={
        "doc": "after M3/M4 hold the motion until the spindle is at speed"})
    at_speed_tolerance_pct: float = field(default=1.0, metadata={
        "unit": "%", "doc": "at-speed window, share of the command", "min": 0.0, "max": 50.0})
    max_iterations: int = field(default=10_000_000, metadata={
        "doc": "executor loop limit", "min": 1})
    lookahead_ticks: int = field(default=5000, metadata={
        "unit": "ticks", "doc": "largest batch computed ahead of the chunks served", "min": 0})

    def __post_init__(self):
        for name in ("x_limits_mm", "z_limits_mm"):
            lim = getattr(self, name)
            if lim is not None and (len(lim) != 2 or lim[0] > lim[1]):
                raise ValueError(f"{name} must be (min, max) with min <= max, got {lim!r}")
        if not 0.0 <= self.at_speed_tolerance_pct <= 50.0:
            raise ValueError("at_speed_tolerance_pct must be 0-50 %, got "
                             f"{self.at_speed_tolerance_pct}")


@dataclass(frozen=True)
class CncAlarm:
    """Why the mock CNC stopped the program.

    Attributes
    ----------
    code : str
        ``E_ABORT`` (an ``(ABORT, ...)`` message), ``E_ALARM`` (Fanuc ``#3000``),
        ``E_SOFT_LIMIT``, ``E_SPINDLE_STOPPED`` (feed per revolution with the spindle off), or
        the code of a program error.
    message : str
    line : int
        Line of the CNC program (1-based).
    source_line : int or None
        Line of the extended source named in the message (the expansion writes "on line N"
        / "LINE N" into its handshake alarms), else None.
    time_s : float
        Virtual time of the alarm, s.
    """

    code: str
    message: str
    line: int
    source_line: int | None
    time_s: float

    def format(self) -> str:
        """One line for a report."""
        src = f" (source line {self.source_line})" if self.source_line is not None else ""
        return (f"alarm {self.code} at {self.time_s:.4f} s, CNC line {self.line}{src}: "
                f"{self.message}")


@dataclass(frozen=True)
class CncEvent:
    """Something the CNC did at one instant (for reports and tests).

    Attributes
    ----------
    time_s : float
        Virtual time, s.
    line : int
        CNC program line.
    kind : str
        ``sync`` (a sync index published; ``value`` is the index), ``wait`` (a handshake wait
        began; ``value`` the timeout s), ``wait_done`` (``value`` the wait's duration s),
        ``wait_timeout`` (``value`` the timeout s), ``digital_out`` (M62-M65; ``value``
        ``(pin, level)``), ``analog_out`` (M67/M68 other than the sync output; ``value``
        ``(pin, q)``), ``end`` or ``alarm``.
    value : object
    """

    time_s: float
    line: int
    kind: str
    value: object = None


def spindle_settings_for(machine: MachineConfig) -> SpindleSettings:
    """The spindle drive of a machine config: its acceleration and maximum speed, no errors.

    Parameters
    ----------
    machine : MachineConfig

    Returns
    -------
    SpindleSettings

    Examples
    --------
    >>> spindle_settings_for(MachineConfig()).accel_rpm_per_s
    500.0
    """
    return SpindleSettings(accel_rpm_per_s=machine.spindle.accel_rpm_per_s,
                           max_rpm=machine.spindle.max_rpm)


def encoder_spec_for(machine: MachineConfig) -> EncoderSpec:
    """The spindle encoder of a machine config (``encoder_counts_per_rev`` is x4 decoded).

    Parameters
    ----------
    machine : MachineConfig

    Returns
    -------
    EncoderSpec

    Raises
    ------
    ValueError
        If ``encoder_counts_per_rev`` is not a multiple of 4.

    Examples
    --------
    >>> encoder_spec_for(MachineConfig()).counts_per_rev
    4096
    """
    counts = int(machine.spindle.encoder_counts_per_rev)
    if counts % 4:
        raise ValueError(f"encoder_counts_per_rev {counts} is not a multiple of 4 (x4 decoding)")
    return EncoderSpec(lines=counts // 4)


# ---------------------------------------------------------------------------------------- segments
class _Chunk:
    """The arrays of one chunk, filled segment by segment."""

    __slots__ = ("x", "z", "speed", "state", "cmd", "rpm", "angle", "sync", "line", "done")

    def __init__(self, n: int):
        self.x = np.empty(n)
        self.z = np.empty(n)
        self.speed = np.zeros(n)
        self.state = np.empty(n, dtype=np.int8)
        self.cmd = np.empty(n)
        self.rpm = np.empty(n)
        self.angle = np.empty(n)
        self.sync = np.empty(n, dtype=np.int32)
        self.line = np.empty(n, dtype=np.int32)
        self.done = np.empty(n, dtype=np.bool_)


class _Segment:
    """A piece of work of one block; :meth:`run` fills up to ``n`` ticks from ``i0``."""

    finished = False

    def run(self, cnc: "MockCnc", buf: _Chunk, i0: int, n: int) -> int:
        raise NotImplementedError  # every concrete segment defines it


class _Hold(_Segment):
    """The tool stands still for a number of ticks (dwell, cycle, ended, alarm, starved)."""

    def __init__(self, state: str, ticks: float, *, end: tuple[float, float] | None = None):
        self.state = MOTION_CODES[state]
        self.remaining = ticks          # math.inf: until the end of every chunk
        self.end = end

    def run(self, cnc, buf, i0, n):
        k = n if self.remaining >= n else int(self.remaining)
        cnc._hold(buf, i0, k, self.state)
        self.remaining -= k
        if self.remaining <= 0:
            self.finished = True
            if self.end is not None:
                cnc._pos = self.end
        return k


class _Terminal(_Hold):
    """After the end or an alarm: hold for ever (the spindle runs down if it was stopped)."""

    def __init__(self, state: str):
        super().__init__(state, math.inf)

    def run(self, cnc, buf, i0, n):
        if cnc._end_tick is None:
            cnc._end_tick = cnc._computed + i0
        return super().run(cnc, buf, i0, n)


class _Starved(_Hold):
    """No block available: hold for the rest of this chunk, then ask again."""

    def __init__(self):
        super().__init__("starved", math.inf)

    def run(self, cnc, buf, i0, n):
        cnc._hold(buf, i0, n, self.state)
        self.finished = True
        return n


class _Wait(_Segment):
    """LinuxCNC M66: hold until a digital input has a level, or time out."""

    def __init__(self, pin: int, mode: int, timeout_s: float, dt_s: float, line: int):
        self.pin, self.mode, self.line = pin, mode, line
        self.timeout_s = timeout_s
        self.remaining = max(0, int(round(timeout_s / dt_s)))
        self.waited = 0
        self.started = False

    def run(self, cnc, buf, i0, n):
        level = cnc._input(self.pin)
        if not self.started:
            self.started = True
            if self.mode != 0:
                cnc._event("wait", self.line, self.timeout_s)
        # L1/L2 (edges) are taken as the level they lead to: the done input only rises once.
        want_high = self.mode in (1, 3)
        if self.mode == 0 or level == want_high:
            cnc._m66_result = 1.0 if level else 0.0
            if self.mode != 0:
                cnc._event("wait_done", self.line, self.waited * cnc.dt_s)
            self.finished = True
            return 0
        if self.remaining <= 0:
            cnc._m66_result = -1.0
            cnc._event("wait_timeout", self.line, self.timeout_s)
            self.finished = True
            return 0
        k = min(n, self.remaining)
        cnc._hold(buf, i0, k, MOTION_CODES["wait"])
        self.remaining -= k
        self.waited += k
        return k


class _SpindleWait(_Segment):
    """Hold after M3/M4 until the spindle drive is at speed."""

    def __init__(self, tolerance_pct: float):
        self.tol = tolerance_pct / 100.0

    def _gap_ok(self, drive, cmd):
        return np.abs(drive - cmd) <= self.tol * abs(cmd) + 1e-9

    def run(self, cnc, buf, i0, n):
        cmd = float(cnc._command.rpm(2.0 * abs(cnc._pos[0])))
        if self._gap_ok(cnc._spindle.drive_rpm, cmd):
            self.finished = True
            return 0

        def used(run):
            hit = np.flatnonzero(self._gap_ok(run.drive_rpm, cmd))
            return int(hit[0]) + 1 if hit.size else n
        k = cnc._hold(buf, i0, n, MOTION_CODES["spindle_wait"], used=used)
        if k < n or self._gap_ok(cnc._spindle.drive_rpm, cmd):
            self.finished = True
        return k


class _Motion(_Segment):
    """A straight move or an arc at a rapid, per-minute, per-revolution or inverse-time rate,
    stepped by the C motion with the spindle alongside (``csrc/cnc_motion.h``)."""

    def __init__(self, move: Move, rapid_mm_per_s: float):
        self.move = move
        self.length = move.length_mm
        self.s_done = 0.0
        self.vmax = float(rapid_mm_per_s)
        if move.kind == "rapid":
            self.state, self.mode = MOTION_CODES["rapid"], "rapid"
        else:
            self.state = MOTION_CODES[{"feed": "feed", "arc": "arc", "thread": "thread"}[move.kind]]
            self.mode = "per_rev" if move.kind == "thread" else move.feed_mode
        # the path as csrc/cnc_motion.h's pt_move_path takes it
        ends = (*map(float, move.start), *map(float, move.end), float(self.length))
        if move.kind == "arc" and move.centre is not None:
            (sx, sz), (ex, ez), (cx, cz) = move.start, move.end, move.centre
            self.path = (*ends, 1, int(bool(move.clockwise)), float(cx), float(cz),
                         math.hypot(sz - cz, sx - cx), math.hypot(ez - cz, ex - cx),
                         math.atan2(sx - cx, sz - cz),
                         float(arc_sweep_rad(move.start, move.end, move.centre, move.clockwise,
                                             move.turns)))
        else:
            self.path = (*ends, 0, 0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)

    def points(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Tool ``(x, z)`` after ``s`` mm along the path (the C motion's own formula)."""
        s = np.ascontiguousarray(s, dtype=np.float64)
        if not self.length > 0.0:
            return np.full(s.shape, self.move.end[0]), np.full(s.shape, self.move.end[1])
        x, z = np.empty(s.shape), np.empty(s.shape)
        _rtcore.move_points(self.path, s.reshape(-1), x.reshape(-1), z.reshape(-1))
        return x, z

    def _constant_speed(self) -> float:
        m = self.move
        if self.mode == "rapid":
            return self.vmax
        if self.mode == "per_min":
            return min(m.feed / 60.0, self.vmax)
        # inverse time: the whole move takes 1/F minutes
        return min(self.length * m.feed / 60.0, self.vmax)

    def run(self, cnc, buf, i0, n):
        if self.length - self.s_done <= 1e-12:
            self.finished = True
            cnc._pos = self.move.end
            return 0
        if self.mode != "per_rev":
            v = self._constant_speed()
            if v <= 0.0:
                cnc._raise_alarm("E_NO_FEED", "feed rate 0: the move cannot proceed",
                                 self.move.line)
                return 0
            rate = (0, v, 0.0, self.vmax)
        else:
            cmd0 = float(cnc._command.rpm(2.0 * abs(cnc._pos[0])))
            if cmd0 == 0.0 and abs(cnc._last_rpm) < 1e-9:
                cnc._raise_alarm("E_SPINDLE_STOPPED", "a feed per revolution with the spindle "
                                 "stopped can never finish", self.move.line)
                return 0
            rate = (1, 0.0, float(self.move.feed), self.vmax)
        k, self.s_done, finished = cnc._move(buf, i0, n, self.path,
                                             rate + cnc._command.c_terms(), self.s_done)
        buf.state[i0:i0 + k] = self.state
        if k:
            cnc._pos = (float(buf.x[i0 + k - 1]), float(buf.z[i0 + k - 1]))
        if finished:
            self.finished = True
            cnc._pos = self.move.end
        return k


# ---------------------------------------------------------------------------------------- the CNC
class MockCnc:
    """A CNC executing one program in virtual time, advanced in chunks of loop ticks.

    Parameters
    ----------
    program : str or iterable of str
        The CNC program (the output of the expansion), in the machine's output dialect.
    filename : str
        Its name, in alarms.
    machine : MachineConfig, optional
        Dialect, rapid rate, spindle limits, encoder, handshake wiring; the bundled LinuxCNC
        simulator lathe when omitted.
    dt_s : float
        Loop tick, s (the actuator config's ``plant.dt_s``: 0.0002 s = 5 kHz).
    spindle : SpindleSettings, optional
        The spindle drive (acceleration, maximum, speed error, ripple, sag); the machine's
        acceleration and maximum speed without errors when omitted.
    encoder : EncoderSpec, optional
        The spindle encoder (and injected faults); the machine's when omitted.
    actuator : ActuatorSide, optional
        Answers which operations are done, once per chunk; without it every operation is done
        as soon as it is published.
    settings : CncSettings, optional
        Soft limits, at-speed wait, executor loop limit.
    lines_ready : callable, optional
        ``lines_ready() -> bool``, asked before each block is read: False makes the CNC hold
        (``starved``) for the rest of the chunk (see "Driving it block by block" above).

    Examples
    --------
    >>> cnc = MockCnc("G4 P0.5\\nM2", dt_s=0.001)
    >>> t = cnc.advance(1000)
    >>> int(t.where("dwell").sum()), cnc.finished, round(cnc.time_s, 3)
    (500, True, 1.0)
    """

    def __init__(self, program: str | Iterable[str], *, filename: str = "<cnc program>",
                 machine: MachineConfig | None = None, dt_s: float = 0.0002,
                 spindle: SpindleSettings | None = None, encoder: EncoderSpec | None = None,
                 actuator: ActuatorSide | None = None, settings: CncSettings | None = None,
                 lines_ready: Callable[[], bool] | None = None):
        if not dt_s > 0.0:
            raise ValueError(f"dt_s must be > 0, got {dt_s}")
        self.machine = machine or MachineConfig()
        self.dt_s = float(dt_s)
        self.settings = settings or CncSettings()
        self.filename = filename
        self.actuator = actuator
        self.dialect = self.machine.output_dialect
        self.diagnostics = Diagnostics(max_items=100_000)
        """What the front end and interpreter reported while the CNC read the program."""
        self._params = Parameters(self.dialect)
        self._interp = Interpreter(self.machine, diagnostics=self.diagnostics,
                                   params=self._params, dialect=self.dialect)
        self._blocks = execute(program, filename=filename, dialect=self.dialect,
                               diagnostics=self.diagnostics, params=self._params,
                               max_iterations=self.settings.max_iterations)
        self._lines_ready = lines_ready
        self._spindle = SpindleModel(spindle or spindle_settings_for(self.machine), self.dt_s)
        self._encoder = EncoderSim(encoder or encoder_spec_for(self.machine))
        self._rapid_mm_per_s = self.machine.motion.rapid_mm_per_min / 60.0
        self._command = SpeedCommand(max_rpm=self.machine.spindle.max_rpm)
        self._pos = self._interp.position
        self._line = 0
        self._sync = 0
        self._done_index = 0
        self._m66_result = 0.0
        self._timer_base_s = 0.0              # Fanuc #3001: time at which it read 0
        self._timer_written: float | None = None
        self._pull_time_s = 0.0
        self._errors_seen = 0
        self._last_rpm = 0.0
        self._ticks = 0                       # ticks served by advance()
        self._computed = 0                    # ticks computed (look-ahead included)
        self._end_tick: int | None = None     # computed tick at which the end/alarm began
        self._served_sync = 0
        self._served_pos = self._pos
        self._ahead: list[np.ndarray] = []
        self._ahead_len = self._ahead_pos = 0
        spindle_settings = self._spindle.settings
        # Without load sag nothing the caller passes per chunk changes the motion, so stretches
        # that do not wait on the actuator are computed ahead in large batches.
        self._may_look_ahead = spindle_settings.sag_rpm_per_n_m == 0.0
        self._reads_depend = self.dialect == "fanuc" or lines_ready is not None
        self._torque: float | np.ndarray = 0.0
        self._queue: deque[_Segment] = deque()
        self._current: _Segment | None = None
        self._stopped = False                 # no more blocks will be read
        self.alarm: CncAlarm | None = None
        """The alarm that stopped the program, or None."""
        self.events: list[CncEvent] = []
        """Sync points, waits, outputs, the end or the alarm, in order."""
        self.digital_out: dict[int, bool] = {}
        """Digital outputs set by M62-M65, by pin."""
        self.digital_in: dict[int, bool] = {}
        """Digital inputs other than the done input (default low), for M66 on other pins."""

    # ------------------------------------------------------------------ state
    @property
    def time_s(self) -> float:
        """Virtual time of the last tick stepped, s."""
        return self._ticks * self.dt_s

    @property
    def ticks(self) -> int:
        """Number of ticks stepped."""
        return self._ticks

    @property
    def sync_index(self) -> int:
        """The sync index published up to the last tick served (0 before the first)."""
        return self._served_sync

    @property
    def position_mm(self) -> tuple[float, float]:
        """Tool ``(x_radius_mm, z_mm)`` at the last tick served."""
        return self._served_pos

    @property
    def finished(self) -> bool:
        """True after the program ended (M2/M30, its last line) or an alarm stopped it."""
        return self._end_tick is not None and self._ticks >= self._end_tick

    # ------------------------------------------------------------------ stepping
    def advance(self, n_ticks: int, *, torque_n_m: float | np.ndarray = 0.0) -> CncTrace:
        """Step ``n_ticks`` loop ticks; the actuator side is asked once, at the start.

        Parameters
        ----------
        n_ticks : int
            Ticks to step (the chunk).
        torque_n_m : float or array_like, optional
            Cutting torque at the spindle, N m, for the drive's load sag: one value or one per
            tick (a dry run passes the previous chunk's).  Ignored when the spindle settings
            have no sag.

        Returns
        -------
        CncTrace
            The ``n_ticks`` ticks.
        """
        n = int(n_ticks)
        if n < 0:
            raise ValueError(f"n_ticks must be >= 0, got {n_ticks}")
        if isinstance(torque_n_m, (int, float)):
            torque = float(torque_n_m)
        else:
            torque = np.asarray(torque_n_m, dtype=float)
            if torque.ndim == 0:
                torque = float(torque)
            elif torque.shape != (n,):
                raise ValueError(f"torque_n_m must be a scalar or have {n} values, got shape "
                                 f"{torque.shape}")
        if self.actuator is not None:
            self._done_index = int(self.actuator.done_index(self._ticks * self.dt_s,
                                                            self._served_sync))
        else:
            self._done_index = _ALL_DONE
        # the chunk is served from the batch computed ahead (see CncSettings.lookahead_ticks)
        parts = []
        got = 0
        while got < n:
            if self._ahead_pos >= self._ahead_len:
                batch = self._compute(n - got, torque if type(torque) is float else torque[got:])
                self._ahead = [getattr(batch, name) for name in _TRACE_FIELDS]
                self._ahead_len, self._ahead_pos = len(batch), 0
            p = self._ahead_pos
            take = min(n - got, self._ahead_len - p)
            parts.append([a[p:p + take] for a in self._ahead])
            self._ahead_pos = p + take
            got += take
        self._ticks += n
        if len(parts) == 1:
            arrays = parts[0]
        elif parts:
            arrays = [np.concatenate(col) for col in zip(*parts)]
        else:
            return CncTrace.empty()
        # the done signal is the answer of this chunk, whenever the ticks were computed
        arrays[_DONE] = arrays[_SYNC] <= self._done_index
        out = CncTrace(*arrays)
        self._served_sync = int(out.sync_index[-1])
        self._served_pos = (float(out.x_mm[-1]), float(out.z_mm[-1]))
        return out

    def run(self, *, chunk_ticks: int = 50, max_time_s: float = 3600.0,
            torque_n_m: float = 0.0) -> CncTrace:
        """Run the whole program (until it ends or an alarm stops it), in chunks.

        Parameters
        ----------
        chunk_ticks : int
            Ticks per chunk: the actuator side is asked once per chunk.
        max_time_s : float
            Stop after this much virtual time even if the program has not ended, s.
        torque_n_m : float
            Constant cutting torque for the load sag, N m.

        Returns
        -------
        CncTrace
            Every tick stepped by this call.
        """
        if chunk_ticks < 1:
            raise ValueError(f"chunk_ticks must be >= 1, got {chunk_ticks}")
        parts = []
        limit = self._ticks + int(round(max_time_s / self.dt_s))
        while not self.finished and self._ticks < limit:
            parts.append(self.advance(min(chunk_ticks, limit - self._ticks), torque_n_m=torque_n_m))
        return CncTrace.concat(parts)

    def _compute(self, need: int, torque) -> CncTrace:
        """Compute at least one and at most ``need`` ticks -- or more, up to the look-ahead,
        while nothing depends on the actuator side or on the caller.

        Waits, block reads that poll the actuator (Fanuc) or a drip feed, and the program's end
        are computed only for the chunk in hand, so that they see the actuator's latest answer;
        a batch stops before them.
        """
        ahead = self.settings.lookahead_ticks if self._may_look_ahead else 0
        n = max(need, ahead)
        limit = n
        self._torque = torque if not self._may_look_ahead else 0.0
        buf = _Chunk(n)
        i = 0
        self._fill = 0
        while i < limit:
            seg = self._current
            if seg is None or seg.finished:
                if self._reads_depend and not self._queue and not self._stopped:
                    # the next block read polls the actuator (Fanuc) or the drip feed
                    if i > 0:
                        break
                    limit = min(limit, need)
                seg = self._current = self._next_segment()
            if isinstance(seg, (_Wait, _Terminal, _Starved)):
                if i > 0:
                    break
                limit = min(limit, need)
            i += seg.run(self, buf, i, limit - i)
        self._computed += i
        return self._trace(buf, i)

    # ------------------------------------------------------------------ program
    def _next_segment(self) -> _Segment:
        while not self._queue:
            if self._stopped:
                return _Terminal("alarm" if self.alarm is not None else "ended")
            if self._lines_ready is not None and not self._lines_ready():
                return _Starved()
            self._read_block()
        return self._queue.popleft()

    def _read_block(self) -> None:
        """Read and plan the next block (sets the handshake inputs the executor will read)."""
        p = self._params
        if self.dialect == "linuxcnc":
            p.set_system(5399, self._m66_result)
        else:
            io = self.machine.fanuc
            p.set_system(io.done_index_var, float(self._done_index))
            # #3001 is a millisecond timer the program resets by assigning it
            now = self._now_s()
            v = p.get(3001)
            if v is not None and v != self._timer_written:
                self._timer_base_s = self._pull_time_s - v / 1000.0
            self._timer_written = round((now - self._timer_base_s) * 1000.0)
            p.set_system(3001, float(self._timer_written))
        self._pull_time_s = self._now_s()
        try:
            block = next(self._blocks)
        except StopIteration:
            block = None
        ib = self._interp.step(block) if block is not None else None
        if self._check_errors(ib):
            return
        if ib is None:
            self._end()
            return
        self._plan(ib)
        if self._interp.ended:
            self._end()

    def _check_errors(self, ib: InterpretedBlock | None) -> bool:
        d = self.diagnostics
        if d.count("error") == self._errors_seen:
            return False
        self._errors_seen = d.count("error")
        err = next((x for x in reversed(d.items) if x.severity == "error"), None)
        if err is None:
            self._raise_alarm("E_PROGRAM", "program error (diagnostic dropped)", self._line)
            return True
        message = err.message
        if err.code == "E_ABORT":
            # the block's message has its #parameters substituted, the diagnostic's not
            aborts = [text for kind, text, _ in ib.block.messages if kind == "ABORT"] if ib else []
            message = aborts[0].strip() if aborts else message.removeprefix("Program aborted: ")
        self._raise_alarm(err.code, message, err.span.line)
        return True

    def _plan(self, ib: InterpretedBlock) -> None:
        blk = ib.block
        self._line = blk.span.line
        self._command = self._speed_command(ib.state)
        codes = set(ib.codes)
        line = self._line
        if self.dialect == "linuxcnc":
            io = self.machine.linuxcnc
            for c in ("M67", "M68"):
                if c in codes:
                    pin, q = int(round(blk.get("E", 0.0))), blk.get("Q", 0.0)
                    if pin == io.sync_analog_out:
                        self._publish(int(round(q)), line)
                    else:
                        self._event("analog_out", line, (pin, q))
            for c, level in (("M62", True), ("M63", False), ("M64", True), ("M65", False)):
                if c in codes:
                    pin = int(round(blk.get("P", 0.0)))
                    self.digital_out[pin] = level
                    self._event("digital_out", line, (pin, level))
            if "M66" in codes:
                self._queue.append(_Wait(int(round(blk.get("P", 0.0))),
                                         int(round(blk.get("L", 0.0))),
                                         float(blk.get("Q", 0.0)), self.dt_s, line))
        else:
            io = self.machine.fanuc
            if f"M{io.sync_mcode}" in codes:
                self._publish(int(round(self._params.get(io.sync_index_var, 0.0))), line)
        moves = ib.moves
        if any(m.kind == "spindle" for m in moves) and self.settings.wait_at_speed:
            self._queue.append(_SpindleWait(self.settings.at_speed_tolerance_pct))
        for m in moves:
            if m.kind in ("rapid", "feed", "arc") or (m.kind == "thread" and m.code != "G33.1"):
                if not self._within_limits(m):
                    return
                self._queue.append(_Motion(m, self._rapid_mm_per_s))
            elif m.kind == "dwell":
                self._queue.append(_Hold("dwell", round(m.time_s / self.dt_s)))
            elif m.kind in ("cycle", "thread"):
                # canned cycles and rigid tapping: the interpreter's time estimate, then its end
                t = m.time_s if math.isfinite(m.time_s) else 0.0
                self._queue.append(_Hold("thread" if m.kind == "thread" else "cycle",
                                         round(t / self.dt_s), end=m.end))

    def _speed_command(self, s: ModalState) -> SpeedCommand:
        base = SpeedCommand(max_rpm=self.machine.spindle.max_rpm)
        if s.spindle_dir == "off":
            return base
        sign = 1.0 if s.spindle_dir == "cw" else -1.0
        if s.css:
            return base.g96(sign * s.surface_speed_m_per_min, clamp_rpm=s.css_max_rpm)
        return base.g97(sign * s.rpm)

    def _within_limits(self, m: Move) -> bool:
        lims = (self.settings.x_limits_mm, self.settings.z_limits_mm)
        if lims == (None, None):
            return True
        if m.kind == "arc":
            seg = _Motion(m, self._rapid_mm_per_s)
            xs, zs = seg.points(np.linspace(0.0, seg.length, 257))
        else:
            xs, zs = np.array([m.start[0], m.end[0]]), np.array([m.start[1], m.end[1]])
        for name, lim, v in (("X", lims[0], xs), ("Z", lims[1], zs)):
            if lim is not None and (v.min() < lim[0] - 1e-9 or v.max() > lim[1] + 1e-9):
                self._raise_alarm("E_SOFT_LIMIT", f"{m.code} would move {name} to "
                                  f"{v.min() if v.min() < lim[0] else v.max():.4f} mm, outside "
                                  f"the soft limits {lim[0]:g} .. {lim[1]:g} mm", m.line)
                return False
        return True

    def _publish(self, index: int, line: int) -> None:
        self._sync = index
        self._event("sync", line, index)

    def _input(self, pin: int) -> bool:
        if self.dialect == "linuxcnc" and pin == self.machine.linuxcnc.done_digital_in:
            return self._done_index >= self._sync
        return bool(self.digital_in.get(pin, False))

    def _event(self, kind: str, line: int, value=None) -> None:
        self.events.append(CncEvent(self._now_s(), line, kind, value))

    def _now_s(self) -> float:
        """Virtual time of the tick being computed (ahead of :attr:`time_s` in a batch), s."""
        return (self._computed + self._fill) * self.dt_s

    _fill = 0   # ticks of the batch being computed already filled (time stamps)

    def _end(self) -> None:
        self._stopped = True
        self._event("end", self._line)
        self._queue.append(_Terminal("ended"))

    def _raise_alarm(self, code: str, message: str, line: int) -> None:
        m = _LINE_IN_MESSAGE.search(message)
        self.alarm = CncAlarm(code, message, line, int(m.group(1)) if m else None,
                              self._now_s())
        self._event("alarm", line, code)
        self._stopped = True
        self._queue.clear()
        # an alarm stops the program and the spindle
        self._command = SpeedCommand(max_rpm=self.machine.spindle.max_rpm)
        self._current = None
        self._queue.append(_Terminal("alarm"))

    # ------------------------------------------------------------------ ticks
    def _spin(self, buf: _Chunk, i0: int, k: int, cmd, *, used=None) -> np.ndarray:
        """Run the spindle ``k`` ticks from chunk index ``i0``; ``used(run)`` may cut it short.

        Returns the actual rpm of the ticks kept (their count is the length).
        """
        torque = self._torque if np.ndim(self._torque) == 0 else self._torque[i0:i0 + k]
        snapshot = copy.copy(self._spindle) if used is not None else None
        run = self._spindle.advance(cmd, k, torque)
        if used is not None:
            m = used(run)
            if m < k:
                self._spindle = snapshot
                cmd = cmd if np.ndim(cmd) == 0 else cmd[:m]
                torque = torque if np.ndim(torque) == 0 else torque[:m]
                run = self._spindle.advance(cmd, m, torque)
                k = m
        j = i0 + k
        buf.cmd[i0:j] = cmd
        buf.rpm[i0:j] = run.rpm
        buf.angle[i0:j] = run.angle_rev
        buf.sync[i0:j] = self._sync
        buf.line[i0:j] = self._line
        buf.done[i0:j] = self._done_index >= self._sync
        if k:
            self._last_rpm = float(run.rpm[-1])
        self._fill = j
        return run.rpm

    def _move(self, buf: _Chunk, i0: int, n: int, path: tuple, rate: tuple,
              s_done_mm: float) -> tuple[int, float, bool]:
        """Up to ``n`` ticks of a move from chunk index ``i0``, the spindle alongside
        (``csrc/cnc_motion.h``); returns ``(ticks used, mm done along it, finished)``."""
        torque = self._torque if np.ndim(self._torque) == 0 else self._torque[i0:i0 + n]
        j = i0 + n
        spindle = self._spindle
        k, s_done_mm, finished, state = _rtcore.move_run(
            path, rate, spindle.c_config, spindle.c_state, s_done_mm, self._pos[0],
            self._last_rpm, np.ascontiguousarray(torque, dtype=np.float64).reshape(-1),
            buf.x[i0:j], buf.z[i0:j], buf.speed[i0:j], buf.cmd[i0:j], buf.rpm[i0:j],
            buf.angle[i0:j])
        spindle.take_state(state)
        j = i0 + k
        buf.sync[i0:j] = self._sync
        buf.line[i0:j] = self._line
        buf.done[i0:j] = self._done_index >= self._sync
        if k:
            self._last_rpm = float(buf.rpm[j - 1])
        self._fill = j
        return k, s_done_mm, finished

    def _hold(self, buf: _Chunk, i0: int, k: int, state, *, used=None) -> int:
        """The tool stands still at its position; returns the ticks used."""
        cmd = float(self._command.rpm(2.0 * abs(self._pos[0])))
        k = self._spin(buf, i0, k, cmd, used=used).size
        j = i0 + k
        buf.x[i0:j] = self._pos[0]
        buf.z[i0:j] = self._pos[1]
        buf.speed[i0:j] = 0.0
        buf.state[i0:j] = state
        return k

    def _trace(self, buf: _Chunk, n: int) -> CncTrace:
        self._fill = 0
        t = (self._computed - n + np.arange(1, n + 1)) * self.dt_s
        angle = buf.angle[:n]
        count, latch, serial = self._encode(angle)
        return CncTrace(time_s=t, x_mm=buf.x[:n], z_mm=buf.z[:n], speed_mm_per_s=buf.speed[:n],
                        state=buf.state[:n], command_rpm=buf.cmd[:n], rpm=buf.rpm[:n],
                        angle_rev=angle, encoder_count=count, index_latch=latch,
                        index_serial=serial, sync_index=buf.sync[:n], done=buf.done[:n],
                        line=buf.line[:n])

    def _encode(self, angle: np.ndarray):
        """The encoder at the chunk's angles (:meth:`EncoderSim.run`)."""
        return self._encoder.run(angle)
