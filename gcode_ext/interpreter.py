"""The lathe interpreter: executable blocks -> modal state, canonical moves, actuator ops.

It consumes the :class:`~gcode_ext.blocks.Block` stream of :func:`gcode_ext.executor.execute`
(parameters, expressions and control flow already resolved) and, block by block, applies the
codes in LinuxCNC's order of execution (feed mode, F, S, T, I/O, M6, spindle, modal save,
coolant, M100-M199 -- our M150-M159 --, dwell, plane, units, compensation, offsets, distance
mode, reference moves and offsets, motion, stop).  Fanuc programs are read with Fanuc's
meanings: U/W incremental, X/U diameters, G98/G99 feed per minute/revolution, G50 S clamp,
G04 P in milliseconds, and numbers without a decimal point in the least input increment.

What comes out is one :class:`InterpretedBlock` per block: the modal state after it, its moves
(mm, X as a radius, program coordinates, like LinuxCNC's canonical calls) and its actuator
operations with their CNC context.  Errors that make a block meaningless (two codes of one
modal group, a repeated word, a missing word, an arc that does not close) are reported to the
:class:`~gcode_ext.errors.Diagnostics` and the block is skipped, so one run reports them all.

It provides the system parameters a program may read (``#5420``/``#<_x>``,
``#5422``/``#<_z>``, ``#5400``, ``#<_imperial>``, ``#<_task>`` ..., see ``docs/language.md``)
to the shared :class:`~gcode_ext.parameters.Parameters`: bound with
:meth:`~gcode_ext.parameters.Parameters.bind_system`, they are computed from the state after
the last block when the lazy executor reads them for the next one, as LinuxCNC computes its
predefined parameters; ``#5399`` (M66) is written.  Most blocks of a turning program (G0/G1
with X, Z, F; an M150-M159 with its words) take a fast path that gives the same result as
the general one.

Examples
--------
>>> from gcode_ext.blocks import Block, Word
>>> from gcode_ext.errors import Diagnostics
>>> from gcode_ext.source import Span
>>> def blk(n, text):
...     words, col = [], 1
...     for tok in text.split():
...         words.append(Word(tok[0], float(tok[1:]), Span("t.ngc", n, col, col + len(tok))))
...         col += len(tok) + 1
...     return Block(Span("t.ngc", n, 1, len(text) + 1), text, None, tuple(words))
>>> d = Diagnostics()
>>> it = Interpreter(diagnostics=d)
>>> out = list(it.run([blk(1, "G21 G7 G18"), blk(2, "G0 X40 Z2"), blk(3, "G1 Z-10 F100")]))
>>> out[2].moves[0].end, round(out[2].moves[0].time_s, 2), d.has_errors
((20.0, -10.0), 7.2, False)
"""

from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass, field
from typing import Iterable, Iterator, NamedTuple

from gcode_ext.actuator_ops import OP_CODES, OP_WORDS, ActuatorOp, CncContext, make_op
from gcode_ext.blocks import Block, Word
from gcode_ext.drill_cycles import DRILL_CYCLES, DrillParams, drill_moves
from gcode_ext.errors import Diagnostics, WordError
from gcode_ext.fanuc_interp import FanucCycles, FanucWords
from gcode_ext.machine import MachineConfig
from gcode_ext.modal import CANNED_CYCLES, ModalState, code_name, g_group, m_group
from gcode_ext.motion import (ArcError, Move, arc_centre_from_offsets, arc_centre_from_radius,
                              arc_point, feed_time_s, new_move, straight_point)
from gcode_ext.offset_params import G92_NUMBERS, HOME_NUMBERS, OffsetParameters, g5x_numbers
from gcode_ext.source import Span

__all__ = ["InterpretedBlock", "Interpreter", "interpret", "MM_PER_INCH", "NOT_SIMPLE"]

MM_PER_INCH = 25.4
# Interpreter.simple_move: "not a simple block, take the general path".
NOT_SIMPLE = object()

# G-codes of group 0 that take the block's axis words for themselves.
_AXIS_USERS = {"linuxcnc": {"G10", "G28", "G30", "G52", "G92"},
               "fanuc": {"G4", "G10", "G28", "G30", "G50"}}
_LINUXCNC_AXES_ELSEWHERE = "YABCUVW"
_FANUC_AXES_ELSEWHERE = "YABCV"
_LITERAL_INTEGER = re.compile(r"^\s*[+-]?\s*\d+\s*$")
_FANUC_DECIMAL_LETTERS = frozenset("XZUWIKRC")

# Codes the interpreter knows it cannot follow off-line.
_UNSUPPORTED = {
    "G38.2": "probing (G38.2) cannot be interpreted off-line: where the probe trips is unknown",
    "G38.3": "probing (G38.3) cannot be interpreted off-line: where the probe trips is unknown",
    "G38.4": "probing (G38.4) cannot be interpreted off-line: where the probe trips is unknown",
    "G38.5": "probing (G38.5) cannot be interpreted off-line: where the probe trips is unknown",
    "G5": "cubic splines (G5) are not supported on a lathe",
    "G5.1": "quadratic splines (G5.1) are not supported on a lathe",
    "G5.2": "NURBS (G5.2) are not supported on a lathe",
    "G31": "skip function (G31) cannot be interpreted off-line",
    "G66": "modal macro calls (G66) are not supported",
    "G12.1": "polar coordinate interpolation (G12.1) needs a C axis this lathe does not have",
    "G112": "polar coordinate interpolation (G112) needs a C axis this lathe does not have",
    "G7.1": "cylindrical interpolation (G7.1) needs a C axis this lathe does not have",
}
# Fanuc's group 10 (LinuxCNC's G81-G89 are expanded, see gcode_ext.drill_cycles).
_UNSUPPORTED_FANUC = {**_UNSUPPORTED, **{
    c: (f"{c} is a drilling cycle of a lathe with live tools (group 10): not followed here; "
        "drill on the spindle axis with G74") for c in ("G83", "G84", "G85", "G87", "G88", "G89")}}


class InterpretedBlock(NamedTuple):
    """One block after interpretation.

    Parameters
    ----------
    block : Block
        The executable block.
    state : ModalState
        Modal state after the block.
    codes : tuple of str
        Its G- and M-codes, e.g. ``('G1', 'M8')``.
    moves : tuple of Move
        Canonical moves it made (possibly none).
    ops : tuple of ActuatorOp
        Actuator operations (M150-M159) it issued.
    position : tuple of float
        ``(x_radius_mm, z_mm)`` after the block.
    canned_cycle : str or None
        The canned cycle it ran (passed to the CNC unchanged).
    skipped : bool
        True when the block was not executed (an error, or the profile of a Fanuc cycle).

    Notes
    -----
    A named tuple (one is made for every block of a program); it compares equal to a tuple
    of the same fields.
    """

    block: Block
    state: ModalState
    codes: tuple[str, ...]
    moves: tuple[Move, ...] = ()
    ops: tuple[ActuatorOp, ...] = ()
    position: tuple[float, float] = (0.0, 0.0)
    canned_cycle: str | None = None
    skipped: bool = False

    @property
    def time_s(self) -> float:
        """Estimated duration of the block."""
        return sum(m.time_s for m in self.moves)

    def has(self, code: str) -> bool:
        """True when the block contains ``code`` (``'M5'``, ``'G0'`` ...)."""
        return code in self.codes


def _new_ib(block, state, codes, moves, ops, position, canned_cycle, skipped,
            _new=tuple.__new__) -> InterpretedBlock:
    # InterpretedBlock(...) in one step: one is made for every block.
    return _new(InterpretedBlock, (block, state, codes, moves, ops, position, canned_cycle,
                                   skipped))


# M-code values of the actuator operations, for the interpreter's fast path.
_FAST_OP_CODES = {float(c[1:]): c for c in OP_CODES}

# Simpson's rule over 16 intervals, as motion.feed_time_s integrates 1/rpm along a move.
_SIMPSON_N = 16
_SIMPSON = tuple((i / _SIMPSON_N, 1 if i in (0, _SIMPSON_N) else (4 if i % 2 else 2))
                 for i in range(_SIMPSON_N + 1))


@dataclass
class _Offsets:
    g5x: dict = field(default_factory=lambda: {n: [0.0, 0.0] for n in range(1, 10)})
    g92: list = field(default_factory=lambda: [0.0, 0.0])
    g52: list = field(default_factory=lambda: [0.0, 0.0])
    home_g28: list = field(default_factory=lambda: [0.0, 0.0])
    home_g30: list = field(default_factory=lambda: [0.0, 0.0])


_COORD_INDEX = {"G54": 1, "G55": 2, "G56": 3, "G57": 4, "G58": 5, "G59": 6, "G59.1": 7,
                "G59.2": 8, "G59.3": 9}


class Interpreter(FanucCycles, FanucWords, OffsetParameters):
    """Interpret executable blocks of one program.

    Parameters
    ----------
    machine : MachineConfig, optional
        The lathe (dialect, spindle limits, defaults of M150-M159); the bundled LinuxCNC
        simulator lathe when omitted.
    diagnostics : Diagnostics, optional
        Receives every error, warning and note.
    params : Parameters, optional
        Shared with the executor: the interpreter writes system parameters into it.
    dialect : str, optional
        Overrides ``machine.input_dialect``.
    user_mcode_dirs : tuple of str, optional
        Folders where LinuxCNC's user M-code files (``M100``-``M199``) would be; a user
        M-code whose file is not in one of them gets a note.
    """

    def __init__(self, machine: MachineConfig | None = None, *, diagnostics: Diagnostics | None = None,
                 params=None, dialect: str | None = None, user_mcode_dirs: tuple = ()):
        self.machine = machine or MachineConfig()
        self.diagnostics = diagnostics if diagnostics is not None else Diagnostics()
        self.params = params
        self.dialect = dialect or self.machine.input_dialect
        self.user_mcode_dirs = tuple(str(d) for d in user_mcode_dirs)
        fanuc = self.dialect == "fanuc"
        self.state = ModalState(
            diameter_mode=(self.machine.fanuc.diameter_programming if fanuc
                           else self.machine.motion.diameter_mode_at_start),
            feed_mode="per_rev" if fanuc else "per_min",
            # rs274ngc starts in G80 (no motion mode: a bare X1 is an error) and G99
            motion="G0" if fanuc else None, canned_return="G98" if fanuc else "G99")
        self.position = (0.0, 0.0)
        self.offsets = _Offsets()
        if fanuc:
            # a Fanuc's reference point is a machine parameter, clear of the work (a fresh
            # LinuxCNC's G28/G30 positions are its parameters #5161.., all 0)
            ref = list(self.machine.fanuc.reference_position_mm)
            self.offsets.home_g28, self.offsets.home_g30 = ref, list(ref)
        self.selected_tool = 0
        self.sync_count = 0
        self.ended = False
        self.aborted = False
        self._saved: list[tuple[int, ModalState]] = []   # M70/M73 saves: (call depth, state)
        self._autorestore: list[tuple[int, ModalState]] = []
        self._last_depth = 0
        self._init_fanuc_cycles()
        self._drill_sticky: dict[str, float] = {}   # R, Z, P, Q, I, J, K of the cycle in force
        self._motion_before: str | None = None
        self._cycle_initial_z = 0.0
        self._m66_value = 0.0
        self._reductions: list[ModalState] = []
        self._fast = self.dialect == "linuxcnc"
        self._max_rpm = self.machine.spindle.max_rpm
        self._rapid_mm_per_min = self.machine.motion.rapid_mm_per_min
        self._eager = False
        if params is not None and hasattr(params, "bind_system"):
            # Computed when the program reads them, from the state after the last block --
            # what LinuxCNC's predefined parameters give -- so that no block pays for them.
            values = self._system_values()
            params.bind_system(self._system_value, names=[k for k in values if type(k) is str],
                               numbers=[k for k in values if type(k) is int])
            if self.dialect == "linuxcnc":
                # Set once: the program may assign these (o-word returns write #<_value>).
                for name in ("_value", "_value_returned"):
                    if not params.exists(name):
                        params[name] = 0.0
        elif params is not None:
            self._eager = True
        self._set_5399()
        self._publish()

    # ------------------------------------------------------------------ public
    def run(self, blocks: Iterable[Block]) -> Iterator[InterpretedBlock]:
        """Interpret ``blocks`` lazily, yielding one :class:`InterpretedBlock` each.

        Stops after M2/M30 or an ``(ABORT, ...)`` message.
        """
        for block in blocks:
            ib = self.step(block)
            yield ib
            if self.ended:
                break

    def step(self, block: Block) -> InterpretedBlock:
        """Interpret one block."""
        if self._autorestore:
            self._restore_on_return(block)
        if self._skip_until is not None:
            return self._profile_block(block)
        if self._data_setting:
            return self._data_block(block)
        self._current_text = block.text
        if self._fast and not block.messages:
            ib = self._fast_step(block)
            if ib is not None:
                if self._eager:
                    self._publish()
                return ib
        try:
            ib = self._execute(block)
        except _BlockError as exc:
            self.diagnostics.error(exc.code, exc.message, exc.span, block.text)
            ib = None
        if ib is None:
            codes = tuple(code_name(w.letter, w.value) for w in block.words if w.letter in "GM")
            self._assume_reached(block, codes)
            ib = _new_ib(block, self.state, codes, (), (), self.position, None, True)
        for kind, text, span in block.messages:
            if kind == "ABORT":
                self.diagnostics.note("N_ABORT", f"the program aborts here: {text.strip()}", span,
                                      block.text)
                self.aborted = True
                self.ended = True
        if self._eager:
            self._publish()
        return ib

    def _assume_reached(self, block: Block, codes: tuple) -> None:
        """After a block refused for an error: take the tool to its end point anyway, so that
        the blocks after it are checked from where the program meant to be (one mistake, one
        error -- not a cascade of false arc errors)."""
        if any(c in ("G10", "G28", "G30", "G50", "G52", "G53", "G92") for c in codes):
            return
        f = block.get("F")
        if f is not None and f >= 0 and self.state.feed_mode != "inverse_time":
            self.state = self.state.evolve(feed_mm=f * _unit_scale(self.state.units))
        words: dict[str, Word] = {}
        for w in block.words:
            if w.letter in "XZUW" and w.letter not in words:
                words[w.letter] = w
        if not words or (self.dialect != "fanuc" and not {"X", "Z"} & set(words)):
            return
        self._current_text = block.text
        self.position = self._target(words, False)

    def finish(self) -> None:
        """After the last block: report what the end of the program leaves open (a Fanuc
        cycle profile whose last block never came)."""
        self._finish_fanuc_cycles()

    def context(self) -> CncContext:
        """The CNC context at the present block, for actuator operations."""
        s = self.state
        css = s.css
        return CncContext(spindle_mode=s.spindle_mode, spindle_dir=s.spindle_dir,
                          rpm=self.rpm_at(self.position[0]),
                          surface_speed_m_per_min=s.surface_speed_m_per_min if css else None,
                          x_radius_mm=self.position[0], z_mm=self.position[1], motion=s.motion,
                          feed_mm=s.feed_mm, feed_mode=s.feed_mode, tool=s.tool)

    def rpm_at(self, radius_mm: float) -> float:
        """Spindle speed at a tool radius in the present state (machine limit applied)."""
        return self.state.rpm_at(radius_mm, max_rpm=self.machine.spindle.max_rpm)

    # ------------------------------------------------------------------ fast path
    def _fast_step(self, block: Block) -> InterpretedBlock | None:
        """A LinuxCNC block of only G0/G1, X, Z and F words -- most of a turning program.

        Gives exactly what :meth:`_execute` gives for it, without the general machinery; returns
        None, having changed nothing, for any other block or for one with an error to report,
        which then takes the general path.
        """
        g = x = z = f = None
        for w in block.words:  # a Word is (letter, value, ...)
            letter = w[0]
            if letter == "X":
                if x is not None:
                    return None
                x = w[1]
            elif letter == "Z":
                if z is not None:
                    return None
                z = w[1]
            elif letter == "F":
                if f is not None:
                    return None
                f = w[1]
            elif letter == "G":
                if g is not None:
                    return None
                v = w[1]
                if v == 0.0:
                    g = "G0"
                elif v == 1.0:
                    g = "G1"
                else:
                    return None
            elif letter == "M" and g is None and x is None and z is None and f is None:
                return self._fast_op(block)
            else:
                return None
        mv = self.simple_move(g, x, z, f, block.span.line)
        if mv is NOT_SIMPLE:
            return None
        codes = (g,) if g is not None else ()
        return _new_ib(block, self.state, codes, (mv,) if mv is not None else (), (),
                       self.position, None, False)

    def simple_move(self, g: str | None, x: float | None, z: float | None, f: float | None,
                    line: int, rapid_ok: bool = True):
        """A LinuxCNC block of only G0/G1 (as ``g``), X, Z and F: its move, or None for a
        block that moves nothing (F alone); :data:`NOT_SIMPLE`, having changed nothing, for a
        block the general path must take (an error to report, another motion mode, a rapid
        when ``rapid_ok`` is False).  What :meth:`_execute` gives for the same block.
        """
        s = self.state
        motion = g or s.motion
        moving = x is not None or z is not None
        if not moving:
            if g is not None or f is None:
                return NOT_SIMPLE  # rs274ngc moves to where the tool is: the general path
        elif motion != "G1" and (motion != "G0" or not rapid_ok):
            return NOT_SIMPLE
        inch = s.units == "G20"
        feed_mm = s.feed_mm
        if f is not None:
            if f < 0:
                return NOT_SIMPLE
            feed_mm = f * (1.0 if s.feed_mode == "inverse_time" else (MM_PER_INCH if inch else 1.0))
        if moving and motion == "G1" and (
                (s.feed_mode == "inverse_time" and f is None) or feed_mm <= 0.0
                or (s.feed_mode == "per_rev" and not self._speed_programmed(s))):
            return NOT_SIMPLE
        if feed_mm != s.feed_mm or motion != s.motion:
            s = s.evolve(feed_mm=feed_mm, motion=motion)
            self.state = s
        if not moving:
            return None
        start = self.position
        px, pz = start
        incremental = s.distance == "G91"
        scale = MM_PER_INCH if inch else 1.0
        if x is not None:
            v = x * scale
            if s.diameter_mode:
                v /= 2.0
            px = px + v if incremental else v
        if z is not None:
            v = z * scale
            pz = pz + v if incremental else v
        end = (px, pz)
        self.position = end
        length = math.hypot(px - start[0], pz - start[1])
        if motion == "G0":
            return new_move("rapid", "G0", start, end, None, False, 0, 0.0, "per_min",
                            60.0 * length / self._rapid_mm_per_min, line)
        return new_move("feed", "G1", start, end, None, False, 0, s.feed_mm, s.feed_mode,
                        self._straight_time_s(length, s, start[0], px), line)

    @property
    def takes_simple_lines(self) -> bool:
        """True when :meth:`simple_move` may take a line now (LinuxCNC; no M73 save to
        restore, no Fanuc profile or data block being read)."""
        return self._fast and not self._autorestore and self._skip_until is None \
            and not self._data_setting

    def _fast_op(self, block: Block) -> InterpretedBlock | None:
        """A block of one of M150-M159 and its own P/Q/R/K words: what :meth:`_execute` gives
        for it (the operation, no other change), or None for any other block."""
        m = None
        words: dict[str, Word] = {}
        for w in block.words:
            letter = w[0]
            if letter == "M":
                if m is not None:
                    return None
                m = w
            elif letter == "P" or letter == "Q" or letter == "R" or letter == "K":
                if letter in words:
                    return None
                words[letter] = w
            else:
                return None
        code = _FAST_OP_CODES.get(m[1])
        if code is None:
            return None
        spec = OP_WORDS[code]
        self.sync_count += 1
        op = make_op(code, {k: w[1] for k, w in words.items() if k in spec}, self.context(),
                     m.span, self.machine, self.diagnostics, sync_index=self.sync_count,
                     source_line=block.text, word_spans={k: w.span for k, w in words.items()})
        if op is None:
            self.sync_count -= 1
            ops = ()
        else:
            self._speed_change(op)
            ops = (op,)
        return _new_ib(block, self.state, (code,), (), ops, self.position, None, False)

    def _straight_time_s(self, length: float, s: ModalState, x0: float, x1: float) -> float:
        """motion.feed_time_s for a straight move from radius ``x0`` to ``x1``.

        Simpson's rule integrates 1/rpm exactly where it is linear along the move: constant
        (G97, or G96 clamped all along) or proportional to the diameter (G96 unclamped, the
        move not crossing the axis).  Those cases take the exact mean, equal to the 17-point
        sum to rounding; a move partly clamped takes the sum.
        """
        feed, mode = s.feed_mm, s.feed_mode
        if length <= 0.0:
            return 0.0
        if mode == "inverse_time":
            return 60.0 / feed if feed > 0 else math.inf
        if feed <= 0.0:
            return math.inf
        if mode == "per_min":
            return 60.0 * length / feed
        if s.spindle_dir == "off":
            return math.inf
        max_rpm = self._max_rpm
        if s.spindle_mode != "G96":
            rpm = min(s.rpm, max_rpm)
            if rpm <= 0.0:
                return math.inf
            return 60.0 * length / feed / rpm
        clamp = max_rpm if s.css_max_rpm is None else min(s.css_max_rpm, max_rpm)
        v1000 = 1000.0 * s.surface_speed_m_per_min
        d0, d1 = 2.0 * abs(x0), 2.0 * abs(x1)
        d_lo, d_hi = (d0, d1) if d0 < d1 else (d1, d0)
        if clamp > 0.0 and v1000 > 0.0 and (x0 >= 0.0) == (x1 >= 0.0):
            if d_lo > 0.0 and v1000 / (math.pi * d_lo) < clamp:
                return 60.0 * length / feed * (math.pi * 0.5 * (d0 + d1) / v1000)
            if d_hi <= 0.0 or v1000 / (math.pi * d_hi) >= clamp:
                return 60.0 * length / feed / clamp
        total = 0.0
        dx = x1 - x0
        for u, w in _SIMPSON:
            d_mm = 2.0 * abs(x0 + u * dx)
            rpm = clamp if d_mm <= 0.0 else min(clamp, v1000 / (math.pi * d_mm))
            if rpm <= 0.0:
                return math.inf
            total += w / rpm
        return 60.0 * length / feed * (total / (3 * _SIMPSON_N))

    # ------------------------------------------------------------------ words
    def _execute(self, block: Block) -> InterpretedBlock | None:
        fanuc = self.dialect == "fanuc"
        g_words = [w for w in block.words if w.letter == "G"]
        m_words = [w for w in block.words if w.letter == "M"]
        words: dict[str, Word] = {}
        bad = False
        for w in block.words:
            if w.letter in "GM":
                continue
            if w.letter in words:
                self._err("E_WORD_REPEATED", f"{w.letter} appears twice in this block "
                          f"({_fmt(words[w.letter].value)} and {_fmt(w.value)}): a word may "
                          "appear only once", w.span, block)
                bad = True
            else:
                words[w.letter] = w
        codes, groups, conflict = self._codes_and_groups(block, g_words, m_words)
        bad = bad or conflict
        unsupported = _UNSUPPORTED_FANUC if fanuc else _UNSUPPORTED
        for c in codes:
            if c in unsupported:
                w = next(x for x in g_words + m_words if code_name(x.letter, x.value) == c)
                self._err("E_UNSUPPORTED", unsupported[c], w.span, block)
                bad = True
        if not fanuc:
            polar = words.get("@") or words.get("^")
            if polar is not None:
                if self.state.plane != "G17":
                    self._err("E_POLAR_PLANE", "Cannot use polar coordinate except in G17 "
                              "plane", polar.span, block)
                else:
                    self._err("E_AXIS_NOT_ON_MACHINE", "polar coordinates (@ ^) move in the XY "
                              "plane, which a lathe does not have", polar.span, block)
                bad = True
        elsewhere = _FANUC_AXES_ELSEWHERE if fanuc else _LINUXCNC_AXES_ELSEWHERE
        for letter in elsewhere:
            if letter == "A" and fanuc and "G76" in codes:
                continue  # the tool angle of the one-block G76
            if letter in words:
                hint = (" (U and W are incremental X and Z only in the Fanuc dialect)"
                        if letter in "UW" else "")
                self._err("E_AXIS_NOT_ON_MACHINE", f"{letter} is an axis this lathe does not "
                          f"have: it has X and Z{hint}", words[letter].span, block)
                bad = True
        if fanuc:
            for a, b in (("X", "U"), ("Z", "W")):
                if a in words and b in words:
                    self._err("E_AXIS_CONFLICT", f"{a} and {b} both move the {a} axis: use "
                              f"{a} (absolute) or {b} (incremental), not both", words[b].span, block)
                    bad = True
        if bad:
            return None
        code_set = set(codes)
        motion_code = groups.get("G:motion", (None,))[0]
        nonmodal = groups.get("G:non_modal", (None,))[0]
        axis_letters = [l for l in ("X", "Z", "U", "W") if l in words and (fanuc or l in "XZ")]
        if nonmodal in _AXIS_USERS[self.dialect] and motion_code and axis_letters:
            self._err("E_AXIS_WORD_CONFLICT", f"{nonmodal} and {motion_code} both use axis words: "
                      "put them on separate blocks", groups["G:non_modal"][1].span, block)
            return None
        self._check_unused(block, words, code_set, motion_code, nonmodal, fanuc)
        return self._apply(block, words, codes, code_set, groups, motion_code, nonmodal,
                           axis_letters)

    def _codes_and_groups(self, block, g_words, m_words):
        """The block's G/M codes, each group's code and word, and whether one was refused.

        Two codes of one modal group: an error in LinuxCNC; on a Fanuc the last one counts
        (the operator's manuals: "only the last G code specified is valid"), with a warning.
        """
        fanuc = self.dialect == "fanuc"
        codes: list[str] = []
        groups: dict[str, tuple[str, Word]] = {}
        bad = False
        if not fanuc and len(m_words) > 4:
            self._err("E_TOO_MANY_M", "Too many m codes on line: LinuxCNC takes at most 4",
                      m_words[4].span, block)
            bad = True
        for w in g_words + m_words:
            c = code_name(w.letter, w.value)
            if w.letter == "G":
                grp = g_group(c, self.dialect)
                if grp is None:
                    self._err("E_UNKNOWN_G", f"{c} is not a G-code of the {self.dialect} "
                              "lathe dialect", w.span, block)
                    bad = True
                    continue
            else:
                grp, refused = self._m_group(w, c, block)
                if refused:
                    bad = True
                    continue
                if grp is None:
                    codes.append(c)
                    continue
            key = f"{w.letter}:{grp}"
            if key in groups:
                other = groups[key][0]
                if not fanuc:
                    self._err("E_MODAL_CONFLICT", f"{other} and {c} are both in the "
                              f"{grp.replace('_', ' ')} modal group: a block may hold only one "
                              "code of each group", w.span, block)
                    bad = True
                    continue
                self.diagnostics.warning("W_MODAL_LAST_WINS", f"{other} and {c} are both in the "
                                         f"{grp.replace('_', ' ')} group: the control takes the "
                                         f"last one, {c}", w.span, block.text)
                codes.remove(other)
            groups[key] = (c, w)
            codes.append(c)
        return codes, groups, bad

    def _m_group(self, w, c, block) -> tuple[str | None, bool]:
        """Modal group of an M word (None: a code passed through), and whether it is refused.

        LinuxCNC (rs274ngc): a negative or fractional M, an M above 199, or an M below 100 it
        does not define are errors; M100-M199 run the user M-code file of that name.
        """
        grp = m_group(c)
        if grp is not None:
            return grp, False
        if self.dialect == "fanuc":
            self.diagnostics.note("N_UNKNOWN_M", f"{c} is not a code piezoturn knows: it is "
                                  "passed to the CNC unchanged (a PLC M-code)", w.span, block.text)
            return None, False
        v = w.value
        if v < 0:
            self._err("E_NEGATIVE_M", "Negative m code used", w.span, block)
        elif abs(v - round(v)) > 1e-4:
            self._err("E_NON_INTEGER", f"{c}: Non integer value for integer (M-codes are "
                      "whole numbers)", w.span, block)
        elif v > 199.5:
            self._err("E_M_ABOVE_199", f"M-code greater than 199: {c}", w.span, block)
        elif v < 99.5:
            self._err("E_UNKNOWN_M", f"Unknown m code used: {c} (LinuxCNC defines M0-M9, M19, "
                      "M30, M48-M53, M60-M68, M70-M73; user M-codes are M100-M199)", w.span, block)
        else:
            self._user_mcode_note(w, c, block)
            return "user", False
        return None, True

    def _user_mcode_note(self, w, c, block) -> None:
        found = next((d for d in self.user_mcode_dirs
                      if os.path.isfile(os.path.join(d, c))), None)
        if found is None:
            where = (" (not found in " + ", ".join(self.user_mcode_dirs) + ")"
                     if self.user_mcode_dirs else "")
            self.diagnostics.note("N_USER_MCODE", f"{c} is a user M-code: LinuxCNC runs the "
                                  f"executable file {c} from its USER_M_PATH, and refuses the "
                                  f"program without it{where}", w.span, block.text)

    def _check_unused(self, block, words, code_set, motion_code, nonmodal, fanuc):
        motion = motion_code or self.state.motion
        has_axes = any(l in words for l in "XZUW")
        user_m = any(c in OP_CODES or m_group(c) is None for c in code_set if c[0] == "M")
        cycle = motion in CANNED_CYCLES[self.dialect] and (motion_code or has_axes)
        # An arc's words belong to a block that moves, or (LinuxCNC) that names the motion.
        arc_block = has_axes or (motion_code is not None and not fanuc)
        rules = {
            "I": (motion in ("G2", "G3") and arc_block) or cycle or "G10" in code_set,
            "K": (motion in ("G2", "G3", "G33", "G33.1") and arc_block) or cycle or user_m
                 or "G10" in code_set,
            "R": (motion in ("G2", "G3") and arc_block) or cycle or "G10" in code_set or user_m,
            "J": cycle or "G10" in code_set,
            "D": bool(code_set & {"G96", "G41", "G42", "G41.1", "G42.1"}) or cycle,
            "L": bool(code_set & {"G10", "M66", "G41.1", "G42.1"}) or cycle,
            "E": bool(code_set & {"M66", "M67", "M68"}) or cycle,
            "H": bool(code_set & {"G43", "G43.1", "G43.2", "G10"}) or cycle,
        }
        if fanuc:
            rules["P"] = True  # G04 P, M98 P, G65 P, G70-G73 P, ... checked by those codes
            rules["Q"] = True
            rules["I"] = rules["I"] or (motion in ("G2", "G3", "G90", "G92", "G94"))
            rules["R"] = True
            rules["K"] = True
            rules["D"] = True
            rules["L"] = True
            rules["$"] = False
        else:
            rules["P"] = bool(code_set & {"G4", "G10", "G64", "M66", "M62", "M63", "M64", "M65",
                                          "G2", "G3", "M50", "M51", "M52", "M53"}) or cycle \
                or user_m or motion in ("G2", "G3")
            rules["Q"] = bool(code_set & {"M66", "M67", "M68", "M61", "G64"}) or cycle or user_m
            rules["$"] = bool(code_set & {"M3", "M4", "M5", "M19", "M51", "G33", "G33.1", "G76",
                                          "G95", "G96", "G97"})
            if "$" in words and round(words["$"].value) not in (0, -1):
                raise _BlockError("E_SPINDLE_NUMBER", f"Invalid spindle ($) number "
                                  f"{_fmt(words['$'].value)}: this lathe has spindle $0 only",
                                  words["$"].span)
        for letter, allowed in rules.items():
            if letter in words and not allowed:
                raise _BlockError("E_WORD_UNUSED", _unused_message(letter), words[letter].span)

    # ------------------------------------------------------------------ execution
    def _apply(self, block, words, codes, code_set, groups, motion_code, nonmodal, axis_letters):
        fanuc = self.dialect == "fanuc"
        s = self.state
        moves: list[Move] = []
        ops: list[ActuatorOp] = []
        units_before = s.units
        # 3. feed mode
        if fanuc:
            new_mode = {"G98": "per_min", "G99": "per_rev"}.get(groups.get("G:feed_mode", (None,))[0])
        else:
            new_mode = {"G93": "inverse_time", "G94": "per_min", "G95": "per_rev"}.get(
                groups.get("G:feed_mode", (None,))[0])
        if new_mode:
            # LinuxCNC resets the feed rate to zero whenever the feed mode is programmed.
            s = s.evolve(feed_mode=new_mode, feed_mm=s.feed_mm if fanuc else 0.0)
        # 4. feed rate (in the units in force before this block's G20/G21, as rs274 does)
        if "F" in words and not (fanuc and motion_code == "G32"):
            f = words["F"].value
            if f < 0:
                raise _BlockError("E_NEGATIVE_VALUE", f"F {_fmt(f)}: a feed rate cannot be "
                                  "negative", words["F"].span)
            scale = 1.0 if s.feed_mode == "inverse_time" else _unit_scale(units_before)
            s = s.evolve(feed_mm=f * scale)
        # 5. spindle mode and speed
        spindle_mode = groups.get("G:spindle_mode", (None,))[0]
        if spindle_mode == "G96":
            if "S" not in words:
                raise _BlockError("E_CSS_NO_SPEED", "G96 needs an S word: the surface speed "
                                  "(m/min, or ft/min in G20)", groups["G:spindle_mode"][1].span)
            clamp = s.css_max_rpm
            if "D" in words and not fanuc:
                clamp = words["D"].value
            s = s.evolve(spindle_mode="G96", css_max_rpm=clamp)
        elif spindle_mode == "G97":
            if s.css and "S" not in words:
                # LinuxCNC keeps the one S number (now read as rpm); Fanuc keeps the speed the
                # spindle has at that moment.
                keep = (self.rpm_at(self.position[0]) if fanuc
                        else s.surface_speed_m_per_min / (0.3048 if units_before == "G20" else 1.0))
                self.diagnostics.warning("W_G97_NO_S", f"G97 without S: the spindle goes on at "
                                         f"{keep:.0f} rpm; give the speed with S",
                                         groups["G:spindle_mode"][1].span, block.text)
                s = s.evolve(rpm=keep)
            s = s.evolve(spindle_mode="G97", css_max_rpm=None if not fanuc else s.css_max_rpm)
        if fanuc and nonmodal == "G50" and "S" in words:
            s = s.evolve(css_max_rpm=words["S"].value)
        elif "S" in words:
            sv = words["S"].value
            if sv < 0:
                raise _BlockError("E_NEGATIVE_VALUE", f"S {_fmt(sv)}: a spindle speed cannot be "
                                  "negative", words["S"].span)
            if s.css:
                metres = sv * (0.3048 if units_before == "G20" else 1.0)
                s = s.evolve(surface_speed_m_per_min=metres)
            else:
                s = s.evolve(rpm=sv)
        # 6. tool select
        if "T" in words:
            tv = words["T"].value
            if abs(tv - round(tv)) > 1e-4:
                # rs274: "Non integer value for integer" (read_integer_value)
                raise _BlockError("E_NON_INTEGER", f"T {_fmt(tv)}: a tool number must be a "
                                  "whole number", words["T"].span)
            self.selected_tool = int(round(tv))
            if fanuc:
                s = s.evolve(tool=self.selected_tool // 100 if self.selected_tool >= 100
                             else self.selected_tool)
        # 7. I/O
        if "M66" in code_set:
            mode = int(round(words["L"].value)) if "L" in words else 0
            self._m66_value = 1.0 if mode in (1, 3) else 0.0
            self._set_5399()
        # 8. tool change
        if "M6" in code_set:
            s = s.evolve(tool=self.selected_tool)
        if "M61" in code_set:
            if "Q" not in words:
                raise _BlockError("E_MISSING_WORD", "M61 needs a Q word: the tool number",
                                  groups["M:tool_change"][1].span)
            s = s.evolve(tool=int(round(words["Q"].value)))
        # 9. spindle
        spindle_before = s.spindle_dir
        if "M3" in code_set:
            s = s.evolve(spindle_dir="cw")
        elif "M4" in code_set:
            s = s.evolve(spindle_dir="ccw")
        elif "M5" in code_set or "M19" in code_set:
            s = s.evolve(spindle_dir="off")
        # 10. modal state save/restore (M70-M73)
        if "M70" in code_set or "M73" in code_set:
            entry = (block.call_depth, s)
            (self._autorestore if "M73" in code_set else self._saved).append(entry)
        elif "M72" in code_set:
            if not self._saved:
                raise _BlockError("E_NO_SAVED_STATE", "M72 restores a state that no M70 saved",
                                  groups["M:modal_save"][1].span)
            s = _restore(s, self._saved.pop()[1])
        elif "M71" in code_set:
            self._saved.clear()
        # 11. coolant
        if "M9" in code_set:
            s = s.evolve(coolant=frozenset())
        for c in ("M7", "M8"):
            if c in code_set:
                s = s.evolve(coolant=s.coolant | {c})
        self.state = s
        # 13. user M-codes: the actuator operations
        for c in codes:
            if c in OP_CODES:
                w = groups["M:actuator"][1]
                op_words = {k: v.value for k, v in words.items() if k in OP_WORDS[c]}
                self.sync_count += 1
                op = make_op(c, op_words, self.context(), w.span, self.machine, self.diagnostics,
                             sync_index=self.sync_count, source_line=block.text,
                             word_spans={k: v.span for k, v in words.items()})
                if op is None:
                    self.sync_count -= 1
                else:
                    self._speed_change(op)
                    ops.append(op)
        s = self.state
        # 14. dwell
        if "G4" in code_set:
            moves.append(self._dwell(block, words, groups["G:non_modal"][1]))
        # 15-22. plane, units, compensation, offsets selection, path, distance modes
        plane = groups.get("G:plane", (None,))[0]
        if plane:
            s = s.evolve(plane=plane)
        units = groups.get("G:units", (None,))[0]
        if units:
            s = s.evolve(units=units)
        dm = groups.get("G:diameter_mode", (None,))[0]
        if dm:
            s = s.evolve(diameter_mode=dm == "G7")
        for grp, attr in (("cutter_comp", "cutter_comp"), ("tool_length", "tool_length"),
                          ("path_control", "path_control"), ("distance", "distance"),
                          ("arc_distance", "arc_distance"), ("canned_return", "canned_return")):
            if fanuc and grp == "distance":
                continue
            c = groups.get(f"G:{grp}", (None,))[0]
            if c:
                s = s.evolve(**{attr: c})
        cs = groups.get("G:coord_system", (None,))[0]
        if cs and cs != s.coord_system:
            mx, mz = self._to_machine(self.position, s)
            s = s.evolve(coord_system=cs)
            n = _COORD_INDEX[cs]
            self.offsets.g5x[n] = self._load(g5x_numbers(n), self.offsets.g5x[n])
            self.position = self._from_machine((mx, mz), s)
        elif cs:
            s = s.evolve(coord_system=cs)
        self.state = s
        # 23. reference moves and offsets
        if nonmodal in ("G28", "G30"):
            moves.extend(self._reference(block, words, nonmodal))
        elif nonmodal in ("G28.1", "G30.1"):
            target = self.offsets.home_g28 if nonmodal == "G28.1" else self.offsets.home_g30
            target[:] = list(self._to_machine(self.position, s))
            self._store(HOME_NUMBERS[nonmodal[:3]], target)
        elif nonmodal == "G10" and fanuc:
            self._fanuc_g10(block, words, groups["G:non_modal"][1])
        elif nonmodal == "G10":
            self._g10(words, groups["G:non_modal"][1])
        elif nonmodal in ("G92", "G50") and (nonmodal == "G92" or axis_letters):
            self._g92(words)
            if nonmodal == "G92":
                self._store_g92(True)
        elif nonmodal in ("G92.1", "G92.2", "G92.3"):
            mx, mz = self._to_machine(self.position, s)
            if nonmodal == "G92.3":   # back to the offset the parameters hold
                self.offsets.g92 = self._load(G92_NUMBERS, self.offsets.g92)
            else:
                self.offsets.g92 = [0.0, 0.0]
            self._store_g92(nonmodal == "G92.3", keep_parameters=nonmodal != "G92.1")
            self.position = self._from_machine((mx, mz), s)
        elif nonmodal == "G52":
            mx, mz = self._to_machine(self.position, s)
            self.offsets.g52 = [self._lin(words["X"]) if "X" in words else 0.0,
                                self._lin(words["Z"]) if "Z" in words else 0.0]
            self.position = self._from_machine((mx, mz), s)
        # 24. motion
        cycle = None
        self._motion_before = s.motion
        if motion_code:
            s = s.evolve(motion=motion_code)
            self.state = s
        motion = s.motion
        cycles = CANNED_CYCLES[self.dialect]
        axis_users = nonmodal in _AXIS_USERS[self.dialect]
        if nonmodal in cycles:
            cycle = nonmodal
            moves.extend(self._canned(block, words, nonmodal, True, groups["G:non_modal"][1]))
        elif axis_letters and not axis_users and (motion is None or motion == "G80"):
            raise _BlockError("E_AXIS_WITHOUT_MOTION", "axis words with G80 in force: there "
                              "is no motion mode to use them (program G0 or G1)",
                              words[axis_letters[0]].span)
        elif motion in cycles and (motion_code or (axis_letters and not axis_users)):
            cycle = motion
            moves.extend(self._canned(block, words, motion, motion_code is not None,
                                      groups.get("G:motion", (None, None))[1]))
        elif axis_letters and not axis_users:
            if fanuc and "G53" in code_set:
                motion = "G0"  # a Fanuc's G53 is a rapid in machine coordinates
            moves.extend(self._motion(block, words, motion, "G53" in code_set,
                                      groups.get("G:motion", (None, None))[1]))
        elif motion_code and motion_code != "G80" and not axis_users and not fanuc:
            moves.extend(self._motion_in_place(block, words, motion_code, groups["G:motion"][1]))
        if "G53" in code_set and not axis_letters:
            raise _BlockError("E_MISSING_WORD", "G53 needs axis words: it only modifies the "
                              "motion of its own block", groups["G:non_modal"][1].span)
        # 25. stop
        if code_set & {"M2", "M30"}:
            self.ended = True
            self.state = _program_end(self.state, fanuc)
        self._spindle_event(spindle_before, moves)
        return _new_ib(block, self.state, tuple(codes), tuple(moves), tuple(ops), self.position,
                       cycle, False)

    # ------------------------------------------------------------------ helpers
    def _err(self, code, message, span, block):
        self.diagnostics.error(code, message, span, block.text)

    def _lin(self, word: Word, *, diameter: bool = False) -> float:
        """A length word in mm (units, Fanuc least input increment, diameter halving)."""
        v = word.value
        if self.dialect == "fanuc" and word.letter in _FANUC_DECIMAL_LETTERS:
            if self.machine.fanuc.decimal_point == "standard" and self._literal_integer(word):
                # Least input increment: 0.001 mm (IS-B) in G21, 0.0001 inch in G20.
                v *= (0.0001 if self.state.units == "G20"
                      else self.machine.fanuc.least_input_increment_mm)
        v *= _unit_scale(self.state.units)
        if diameter:
            v /= 2.0
        return v

    def _literal_integer(self, word: Word) -> bool:
        # The front end gives values only; whether the number had a decimal point is read from
        # the source text under the word's span.  Parameters and expressions count as decimal.
        return False if _raw_number(self._current_text, word) is None else \
            bool(_LITERAL_INTEGER.match(_raw_number(self._current_text, word)))

    _current_text = ""

    def _target(self, words, motion_g53: bool) -> tuple[float, float]:
        s = self.state
        fanuc = self.dialect == "fanuc"
        x, z = self.position
        if motion_g53:
            mx, mz = self._to_machine(self.position, s)
            if "X" in words:
                mx = self._lin(words["X"], diameter=s.diameter_mode)
            if "Z" in words:
                mz = self._lin(words["Z"])
            return self._from_machine((mx, mz), s)
        incremental = (s.distance == "G91") and not fanuc
        if "X" in words:
            v = self._lin(words["X"], diameter=s.diameter_mode)
            x = x + v if incremental else v
        if "Z" in words:
            v = self._lin(words["Z"])
            z = z + v if incremental else v
        if fanuc:
            if "U" in words:
                x += self._lin(words["U"], diameter=s.diameter_mode)
            if "W" in words:
                z += self._lin(words["W"])
        return x, z

    def _motion(self, block, words, motion, g53, mword) -> list[Move]:
        s = self.state
        start = self.position
        end = self._target(words, g53)
        span = mword.span if mword is not None else block.span
        line = block.span.line
        if motion == "G0":
            self.position = end
            dist = math.hypot(end[0] - start[0], end[1] - start[1])
            return [Move("rapid", "G0", start, end,
                         time_s=60.0 * dist / self.machine.motion.rapid_mm_per_min, line=line)]
        if motion in ("G1", "G2", "G3"):
            if s.feed_mode == "inverse_time" and "F" not in words:
                raise _BlockError("E_NO_FEED", f"{motion} in inverse time mode (G93) needs an F "
                                  "word on every block", span)
            if s.feed_mm <= 0.0:
                unit = {"per_min": "per minute (G94)", "per_rev": "per revolution (G95)"}.get(
                    s.feed_mode, "")
                if self.dialect == "fanuc":
                    unit = unit.replace("G94", "G98").replace("G95", "G99")
                raise _BlockError("E_NO_FEED", f"{motion} needs a feed rate: no F is in force "
                                  f"for feed {unit}", span)
            if s.feed_mode == "per_rev" and not self._speed_programmed(s):
                raise _BlockError("E_NO_SPINDLE_SPEED", f"{motion}: Cannot feed with zero "
                                  "spindle speed in feed per rev mode (program S)", span)
        if motion in ("G33", "G33.1", "G32") and s.spindle_dir == "off":
            # A Fanuc waits for the one-revolution signal that never comes.
            raise _BlockError("E_SPINDLE_OFF", f"Spindle not turning in {motion}: start it "
                              "with M3 or M4", span)
        if motion == "G1":
            self.position = end
            length = math.hypot(end[0] - start[0], end[1] - start[1])
            t = feed_time_s(length, s.feed_mm, s.feed_mode,
                            lambda u: straight_point(start, end, u)[0], self.rpm_at)
            return [Move("feed", "G1", start, end, feed=s.feed_mm, feed_mode=s.feed_mode,
                         time_s=t, line=line)]
        if motion in ("G2", "G3"):
            return [self._arc(block, words, motion, start, end, span)]
        if motion in ("G33", "G32"):
            letter = "K" if motion == "G33" else "F"
            if letter not in words:
                raise _BlockError("E_THREAD_NO_PITCH", f"{motion} needs a {letter} word: the "
                                  "thread pitch (distance per revolution)", span)
            pitch = words[letter].value * _unit_scale(s.units)
            self.position = end
            length = math.hypot(end[0] - start[0], end[1] - start[1])
            t = feed_time_s(length, pitch, "per_rev", lambda u: start[0], self.rpm_at)
            return [Move("thread", motion, start, end, feed=pitch, feed_mode="per_rev",
                         time_s=t, line=line)]
        if motion == "G33.1":
            if "K" not in words:
                raise _BlockError("E_THREAD_NO_PITCH", "G33.1 needs a K word: the tap pitch", span)
            pitch = words["K"].value * _unit_scale(s.units)
            length = abs(end[1] - start[1])
            t = 2 * feed_time_s(length, pitch, "per_rev", lambda u: start[0], self.rpm_at)
            self.position = (end[0], start[1])
            return [Move("thread", "G33.1", start, (end[0], start[1]), feed=pitch,
                         feed_mode="per_rev", time_s=t, line=line)]
        raise _BlockError("E_UNSUPPORTED", f"motion mode {motion} cannot be interpreted here",
                          span)

    @staticmethod
    def _speed_programmed(s: ModalState) -> bool:
        # rs274ngc looks at the S number in force (rpm, or surface speed in G96), not at M3.
        return (s.surface_speed_m_per_min if s.css else s.rpm) > 0.0

    def _motion_in_place(self, block, words, motion, mword) -> list[Move]:
        """A LinuxCNC motion code without axis words, as rs274ngc takes it: G0/G1 move to
        where the tool is, G2/G3 with I/K make a full circle; the rest are errors."""
        if motion in ("G2", "G3"):
            if "R" in words:
                raise _BlockError("E_ARC_NO_END", f"{motion}: X and Z words missing for arc in "
                                  "XZ plane (a radius R needs an end point)", mword.span)
            if "I" not in words and "K" not in words:
                raise _BlockError("E_ARC_NO_CENTRE", f"{motion} needs I and/or K (centre "
                                  "offsets) or R (radius)", mword.span)
        elif motion not in ("G0", "G1"):
            raise _BlockError("E_MISSING_WORD", f"All axes missing with motion code {motion}",
                              mword.span)
        return self._motion(block, words, motion, False, mword)

    def _arc(self, block, words, motion, start, end, span) -> Move:
        s = self.state
        fanuc = self.dialect == "fanuc"
        if s.plane != "G18":
            raise _BlockError("E_ARC_PLANE", f"{motion} in plane {s.plane}: a lathe's arcs lie in "
                              "the XZ plane, program G18", span)
        clockwise = motion == "G2"
        has_r = "R" in words
        has_ik = "I" in words or "K" in words
        if has_r and has_ik:
            raise _BlockError("E_ARC_MIXED", f"{motion} with both R and I/K: give the centre "
                              "either way, not both", words["R"].span)
        if not has_r and not has_ik:
            raise _BlockError("E_ARC_NO_CENTRE", f"{motion} needs I and/or K (centre offsets) "
                              "or R (radius)", span)
        turns = 0
        if "P" in words and not fanuc:
            p = words["P"].value
            if p < 1 or abs(p - round(p)) > 1e-9:
                raise _BlockError("E_ARC_TURNS", f"{motion} P {_fmt(p)}: the number of turns must "
                                  "be a whole number of at least 1", words["P"].span)
            turns = int(round(p)) - 1
        self._current_text = block.text
        try:
            if has_r:
                r = self._lin(words["R"])
                tol = 0.0005 * MM_PER_INCH if s.units == "G20" else 0.005
                centre = arc_centre_from_radius(start, end, r, clockwise=clockwise,
                                                tolerance_mm=tol)
            else:
                if s.arc_distance == "G90.1" and not fanuc:
                    cx = self._lin(words["I"]) if "I" in words else start[0]
                    cz = self._lin(words["K"]) if "K" in words else start[1]
                else:
                    cx = start[0] + (self._lin(words["I"]) if "I" in words else 0.0)
                    cz = start[1] + (self._lin(words["K"]) if "K" in words else 0.0)
                tol = self.machine.motion.arc_radius_tolerance_mm
                if s.units == "G20" and not fanuc:
                    tol = 2 * 0.001 * math.sqrt(2) * MM_PER_INCH
                centre = arc_centre_from_offsets(start, end, (cx, cz), abs_tolerance_mm=tol)
        except ArcError as exc:
            where = words["R"].span if has_r else (words.get("I") or words.get("K")).span
            raise _BlockError(exc.code, f"{motion}: {exc}", where) from None
        self.position = end
        move = Move("arc", motion, start, end, centre=centre, clockwise=clockwise, turns=turns,
                    feed=s.feed_mm, feed_mode=s.feed_mode, line=block.span.line)
        t = feed_time_s(move.length_mm, s.feed_mm, s.feed_mode,
                        lambda u: arc_point(start, end, centre, clockwise, u, turns)[0], self.rpm_at)
        return Move("arc", motion, start, end, centre=centre, clockwise=clockwise, turns=turns,
                    feed=s.feed_mm, feed_mode=s.feed_mode, time_s=t, line=block.span.line)

    def _dwell(self, block, words, gword) -> Move:
        fanuc = self.dialect == "fanuc"
        self._current_text = block.text
        if fanuc:
            try:
                seconds = self._fanuc_dwell_s(words, gword)
            except WordError as exc:
                raise _BlockError(exc.code, str(exc), words[exc.letter].span if exc.letter
                                  else gword.span) from None
        else:
            if "P" not in words:
                raise _BlockError("E_DWELL_NO_TIME", "G4 needs a P word: the dwell time in "
                                  "seconds", gword.span)
            seconds = words["P"].value
        if seconds < 0:
            raise _BlockError("E_NEGATIVE_VALUE", f"dwell of {_fmt(seconds)} s: a dwell "
                              "cannot be negative", gword.span)
        return Move("dwell", "G4", self.position, self.position, time_s=seconds,
                    line=block.span.line)

    def _reference(self, block, words, code) -> list[Move]:
        s = self.state
        home = self.offsets.home_g28 if code == "G28" else self.offsets.home_g30
        home[:] = self._load(HOME_NUMBERS[code], home)
        moves = []
        line = block.span.line
        rapid = self.machine.motion.rapid_mm_per_min
        axis_given = any(l in words for l in "XZUW")
        if self.dialect == "fanuc" and not axis_given:
            if self.machine.fanuc.variant != "haas":
                # A Fanuc returns only the axes named (Haas: G28 alone homes every axis).
                self.diagnostics.note("N_G28_NO_AXIS", f"{code} without axis words moves "
                                      f"nothing on a Fanuc: write {code} U0 W0 to go home",
                                      block.span, block.text)
                return []
        # LinuxCNC always moves through the intermediate point (the present position when no
        # axis word is given), so the canonical output has two traverses.
        mid = self._target(words, False)
        start = self.position
        moves.append(Move("rapid", code, start, mid,
                          time_s=60.0 * math.dist(start, mid) / rapid, line=line))
        self.position = mid
        hx, hz = self._from_machine(tuple(home), s)
        start = self.position
        if axis_given:
            end = (hx if ("X" in words or "U" in words) else start[0],
                   hz if ("Z" in words or "W" in words) else start[1])
        else:
            end = (hx, hz)
        moves.append(Move("rapid", code, start, end, time_s=60.0 * math.dist(start, end) / rapid,
                          line=line))
        self.position = end
        return moves

    def _g10(self, words, gword):
        if "L" not in words:
            raise _BlockError("E_MISSING_WORD", "G10 needs an L word (L2, L20: work offsets; "
                              "L1, L10, L11: tool table)", gword.span)
        L = int(round(words["L"].value))
        if L not in (2, 20):
            return  # tool table edits: no tool table is modelled
        p = int(round(words["P"].value)) if "P" in words else 0
        s = self.state
        n = _COORD_INDEX[s.coord_system] if p == 0 else p
        if not 1 <= n <= 9:
            raise _BlockError("E_G10_P", f"G10 L{L} P{p}: the coordinate system number must be "
                              "0 (active) or 1 to 9", words["P"].span)
        mx, mz = self._to_machine(self.position, s)
        off = self.offsets.g5x[n]
        if L == 2:
            if "X" in words:
                off[0] = self._lin(words["X"], diameter=s.diameter_mode)
            if "Z" in words:
                off[1] = self._lin(words["Z"])
        else:
            if "X" in words:
                off[0] = mx - self.offsets.g92[0] - self._lin(words["X"], diameter=s.diameter_mode)
            if "Z" in words:
                off[1] = mz - self.offsets.g92[1] - self._lin(words["Z"])
        self._store(g5x_numbers(n), off)
        self.position = self._from_machine((mx, mz), s)

    def _g92(self, words):
        s = self.state
        x, z = self.position
        if "X" in words:
            v = self._lin(words["X"], diameter=s.diameter_mode)
            self.offsets.g92[0] += x - v
            x = v
        if "Z" in words:
            v = self._lin(words["Z"])
            self.offsets.g92[1] += z - v
            z = v
        self.position = (x, z)

    def _to_machine(self, pos, s):
        n = _COORD_INDEX.get(s.coord_system, 1)
        g5x = self.offsets.g5x[n]
        return (pos[0] + g5x[0] + self.offsets.g92[0] + self.offsets.g52[0],
                pos[1] + g5x[1] + self.offsets.g92[1] + self.offsets.g52[1])

    def _from_machine(self, mpos, s):
        n = _COORD_INDEX.get(s.coord_system, 1)
        g5x = self.offsets.g5x[n]
        return (mpos[0] - g5x[0] - self.offsets.g92[0] - self.offsets.g52[0],
                mpos[1] - g5x[1] - self.offsets.g92[1] - self.offsets.g52[1])

    def _canned(self, block, words, cycle, explicit, gword) -> list[Move]:
        """A canned cycle: passed to the CNC unchanged; its end point and time estimated."""
        s = self.state
        fanuc = self.dialect == "fanuc"
        span = gword.span if gword is not None else block.span
        if explicit:
            self.diagnostics.note("N_CANNED_CYCLE", f"{cycle} is a canned cycle: it is passed to "
                                  "the CNC unchanged and its time is estimated", span, block.text)
        start = self.position
        line = block.span.line
        self._current_text = block.text
        if fanuc:
            try:
                return self._fanuc_cycle(block, words, cycle, span)
            except WordError as exc:
                w = words.get(exc.letter) if exc.letter else None
                raise _BlockError(exc.code, str(exc), w.span if w else span) from None
        if cycle == "G76":
            return self._g76_linuxcnc(words, start, line, span)
        if cycle in ("G70", "G71", "G71.1", "G71.2", "G72", "G72.1", "G72.2"):
            if "Q" not in words:
                raise _BlockError("E_MISSING_WORD", f"{cycle} needs a Q word: the number of the "
                                  "subroutine holding the profile", span)
            # The profile lives in a subroutine the CNC reads itself: the time is not estimated.
            return [Move("cycle", cycle, start, start, line=line)]
        if cycle in DRILL_CYCLES:
            return self._drill(block, words, cycle, span)
        raise _BlockError("E_UNSUPPORTED", f"{cycle} cannot be interpreted here", span)

    def _drill(self, block, words, cycle, span) -> list[Move]:
        """A LinuxCNC drilling cycle, made into rs274ngc's moves (:mod:`gcode_ext.drill_cycles`)."""
        s = self.state
        if s.plane != "G17":
            raise _BlockError("E_UNSUPPORTED", f"{cycle} in plane {s.plane} drills along Y, "
                              "which a lathe does not have: drill on the spindle axis in G17",
                              span)
        if s.feed_mm <= 0.0:
            raise _BlockError("E_NO_FEED", f"{cycle}: Cannot feed with zero feed rate", span)
        if s.feed_mode == "inverse_time":
            raise _BlockError("E_CYCLE_FEED_MODE", "Cannot use inverse time feed with canned "
                              "cycles (G93): program G94 or G95", span)
        if s.cutter_comp != "G40":
            raise _BlockError("E_CYCLE_CUTTER_COMP", "Cannot use canned cycles with cutter "
                              "compensation on: G40 first", span)
        same = self._motion_before == cycle
        sticky = self._drill_sticky if same else {}
        given = {k: self._lin(words[k]) for k in ("R", "Z", "Q", "I", "K") if k in words}
        for letter, what in (("R", "R clearance plane unspecified in canned cycle"),
                             ("Z", "Z value unspecified in XY plane canned cycle")):
            if letter not in given and letter not in sticky:
                raise _BlockError("E_MISSING_WORD", f"{cycle}: {what}", span)
        if "P" in words:
            given["P"] = words["P"].value
        needs = {"G82": "P", "G86": "P", "G88": "P", "G89": "P", "G73": "Q", "G83": "Q"}
        need = needs.get(cycle)
        if need and need not in given and need not in sticky:
            what = "Dwell time P word" if need == "P" else "Q word"
            raise _BlockError("E_MISSING_WORD", f"{what} missing with {cycle}", span)
        if cycle == "G87":
            for letter in "IJK":
                if letter not in words and letter not in sticky:
                    raise _BlockError("E_MISSING_WORD", f"{letter} word missing with G87", span)
            if "J" in words:
                given["J"] = words["J"].value
        if cycle == "G84" and s.spindle_dir != "cw":
            raise _BlockError("E_SPINDLE_OFF", "Spindle not turning clockwise in G84", span)
        if cycle in ("G86", "G87", "G88") and s.spindle_dir == "off":
            raise _BlockError("E_SPINDLE_OFF", f"Spindle not turning in {cycle}", span)
        repeats = 1
        if "L" in words:
            repeats = int(round(words["L"].value))
            if repeats == 0:
                raise _BlockError("E_CYCLE_REPEATS", "Cannot do zero repeats of cycle",
                                  words["L"].span)
        v = {**sticky, **given}
        self._drill_sticky = {k: val for k, val in v.items() if k != "L"}
        start = self.position
        if not same:
            self._cycle_initial_z = start[1]
        if s.distance == "G91":
            x_step = self._lin(words["X"], diameter=s.diameter_mode) if "X" in words else 0.0
            r_abs = v["R"] + self._cycle_initial_z
            p = DrillParams(x_mm=start[0] + x_step, bottom_z_mm=r_abs + v["Z"], r_mm=r_abs,
                            repeats=repeats, x_step_mm=x_step)
        else:
            x = self._lin(words["X"], diameter=s.diameter_mode) if "X" in words else start[0]
            p = DrillParams(x_mm=x, bottom_z_mm=v["Z"], r_mm=v["R"], repeats=repeats)
        p.dwell_s = v.get("P", 0.0) if cycle != "G84" else 0.0
        p.peck_mm = v.get("Q", 0.0)
        p.offset_x_mm = p.x_mm + v.get("I", 0.0)
        p.middle_z_mm = v.get("K", 0.0) + (p.bottom_z_mm if s.distance == "G91" else 0.0)
        try:
            steps = drill_moves(cycle, p, start=start, retract_old_z=s.canned_return == "G98",
                                initial_z_mm=self._cycle_initial_z)
        except WordError as exc:
            w = words.get(exc.letter) if exc.letter else None
            raise _BlockError(exc.code, f"{cycle}: {exc}", w.span if w else span) from None
        return self._cycle_moves(cycle, steps, block.span.line, start, p, s)

    def _cycle_moves(self, cycle, steps, line, start, p, s) -> list[Move]:
        rapid = self.machine.motion.rapid_mm_per_min
        moves, here = [], start
        for kind, a, b in steps:
            if kind == "dwell":
                moves.append(Move("dwell", cycle, here, here, time_s=a, line=line))
                continue
            end = (a, b)
            dist = math.dist(here, end)
            if kind == "rapid":
                moves.append(Move("rapid", cycle, here, end, time_s=60.0 * dist / rapid,
                                  line=line))
            else:
                t = feed_time_s(dist, s.feed_mm, s.feed_mode, lambda u: end[0], self.rpm_at)
                moves.append(Move("feed", cycle, here, end, feed=s.feed_mm,
                                  feed_mode=s.feed_mode, time_s=t, line=line))
            here = end
        old_z = p.r_mm if self._cycle_initial_z < p.r_mm else start[1]
        clear = p.r_mm if s.canned_return == "G99" else old_z
        self.position = (p.x_mm + p.x_step_mm * (p.repeats - 1), clear)
        return moves

    def _g76_linuxcnc(self, words, start, line, span) -> list[Move]:
        """LinuxCNC's G76, made into rs274ngc's passes (:mod:`gcode_ext.thread_cycle`)."""
        from gcode_ext.thread_cycle import g76_moves
        s = self.state
        missing = [l for l in "PIJK" if l not in words]
        if missing or words["P"].value <= 0.0:
            raise _BlockError("E_MISSING_WORD", "G76 needs P (pitch), I (thread peak offset), "
                              "J (first cut depth) and K (thread depth)"
                              + (f"; missing: {', '.join(missing)}" if missing else
                                 "; P must be positive"), span)
        if not ({"X", "Z"} & set(words)):
            raise _BlockError("E_MISSING_WORD", "G76 needs the end point: X and/or Z (All "
                              "axes missing with motion code)", span)
        if s.spindle_dir == "off":
            raise _BlockError("E_SPINDLE_OFF", "Spindle not turning in G76", span)
        if s.cutter_comp != "G40":
            raise _BlockError("E_CYCLE_CUTTER_COMP", "Cannot use G76 threading cycle with "
                              "cutter radius compensation on", span)
        d = s.diameter_mode
        end = self._target(words, False)
        try:
            steps = g76_moves(
                start, end, i_mm=self._lin(words["I"], diameter=d),
                j_mm=self._lin(words["J"], diameter=d), k_mm=self._lin(words["K"], diameter=d),
                pitch_mm=self._lin(words["P"]),
                degression=words["R"].value if "R" in words else None,
                compound_deg=words["Q"].value if "Q" in words else 0.0,
                spring_passes=int(round(words["H"].value)) if "H" in words else 0,
                taper_mm=self._lin(words["E"]) if "E" in words else 0.0,
                taper_ends=int(round(words["L"].value)) if "L" in words else 0)
        except WordError as exc:
            w = words.get(exc.letter) if exc.letter else None
            raise _BlockError(exc.code, str(exc), w.span if w else span) from None
        rapid = self.machine.motion.rapid_mm_per_min
        moves, here = [], start
        for kind, x, z, *pitch in steps:
            dist = math.dist(here, (x, z))
            if kind == "rapid":
                moves.append(Move("rapid", "G76", here, (x, z), time_s=60.0 * dist / rapid,
                                  line=line))
            else:
                t = feed_time_s(dist, pitch[0], "per_rev", lambda u: x, self.rpm_at)
                moves.append(Move("thread", "G76", here, (x, z), feed=pitch[0],
                                  feed_mode="per_rev", time_s=t, line=line))
            here = (x, z)
        self.position = end
        return moves

    def _speed_change(self, op: ActuatorOp) -> None:
        # M152 runs the spindle at a percentage of its present speed (G96: the rpm at the
        # present diameter, as G97); M153 gives back the mode and speed it replaced.
        s = self.state
        if op.kind == "speed_reduction":
            self._reductions.append(s)
            rpm = op.context.rpm * op.params["percent"] / 100.0
            op.params["rpm"] = rpm
            self.state = s.evolve(spindle_mode="G97", rpm=rpm)
        elif op.kind == "speed_restore" and self._reductions:
            saved = self._reductions.pop()
            self.state = s.evolve(spindle_mode=saved.spindle_mode, rpm=saved.rpm,
                                  surface_speed_m_per_min=saved.surface_speed_m_per_min,
                                  css_max_rpm=saved.css_max_rpm)
            if saved.css:
                op.params["surface_speed_m_per_min"] = saved.surface_speed_m_per_min
                if saved.css_max_rpm is not None:
                    op.params["max_rpm"] = saved.css_max_rpm
            else:
                op.params["rpm"] = saved.rpm

    def _spindle_event(self, dir_before, moves):
        s = self.state
        if dir_before == "off" and s.spindle_dir != "off":
            rpm = self.rpm_at(self.position[0])
            moves.append(Move("spindle", "M3" if s.spindle_dir == "cw" else "M4", self.position,
                              self.position, time_s=rpm / self.machine.spindle.accel_rpm_per_s))

    def _restore_on_return(self, block: Block):
        depth = block.call_depth
        while self._autorestore and depth < self._autorestore[-1][0]:
            self.state = _restore(self.state, self._autorestore.pop()[1])
        self._last_depth = depth

    def _system_value(self, key: int | str) -> float | None:
        return self._system_values().get(key)

    def _system_values(self) -> dict:
        """Every system parameter the interpreter provides, from its present state."""
        s = self.state
        pos = self.position
        scale = _unit_scale(s.units)
        x, z = pos[0] / scale, pos[1] / scale
        if self.dialect == "fanuc":
            # Fanuc system variables: #5001/#5002 end point of the last block (X as a diameter
            # with diameter programming), #4001.. modal G-codes are not modelled.
            xd = x * (2 if s.diameter_mode else 1)
            return {5041: xd, 5042: z, 5001: xd, 5002: z}
        mx, mz = self._to_machine(pos, s)
        values = {5420: x, 5421: 0.0, 5422: z, "_x": x, "_y": 0.0, "_z": z,
                  "_abs_x": mx / scale, "_abs_y": 0.0, "_abs_z": mz / scale}
        values.update(self._modal_numbered(s))
        values.update(self._modal_named(s, scale))
        return values

    def _publish(self):
        # A parameter store without bind_system: write every value after each block.
        p = self.params
        if p is None or not self._eager:
            return
        for k, v in self._system_values().items():
            try:
                p.set_system(k, v)
            except Exception:  # pragma: no cover - a store that refuses a key keeps its value
                pass

    def _modal_numbered(self, s: ModalState) -> dict:
        # The offset parameters (#5161.., #5211.., #5221..) are stored, not computed: the
        # program may write them (gcode_ext.offset_params).  #5399 is written
        # (see _set_5399), not computed: a CNC model sets it too, from its M66 input.
        return {5400: float(s.tool), 5220: float(_COORD_INDEX.get(s.coord_system, 1))}

    def _set_5399(self) -> None:
        if self.params is not None and self.dialect == "linuxcnc":
            try:
                self.params.set_system(5399, self._m66_value)
            except Exception:  # pragma: no cover - a store that refuses a key keeps its value
                pass

    def _modal_named(self, s: ModalState, scale: float) -> dict:
        # LinuxCNC's predefined named parameters (G-code manual, "Predefined Named
        # Parameters"); values as LinuxCNC 2.9's rs274 prints them for the same program.
        css = s.css
        return {
            "_imperial": float(s.units == "G20"), "_metric": float(s.units == "G21"),
            "_absolute": float(s.distance == "G90"), "_incremental": float(s.distance == "G91"),
            "_inverse_time": float(s.feed_mode == "inverse_time"),
            "_units_per_minute": float(s.feed_mode == "per_min"),
            "_units_per_rev": float(s.feed_mode == "per_rev"),
            "_ijk_absolute_mode": float(s.arc_distance == "G90.1"),
            "_lathe_diameter_mode": float(s.diameter_mode),
            "_lathe_radius_mode": float(not s.diameter_mode),
            "_spindle_rpm_mode": float(not css), "_spindle_css_mode": float(css),
            "_spindle_on": float(s.spindle_dir != "off"),
            "_spindle_cw": float(s.spindle_dir == "cw"),
            "_mist": float("M7" in s.coolant), "_flood": float("M8" in s.coolant),
            "_ccomp": float(_code_number(s.cutter_comp.split(".")[0], 400.0)),
            "_retract_old_z": float(s.canned_return == "G98"),
            "_retract_r_plane": float(s.canned_return == "G99"),
            "_coord_system": _code_number(s.coord_system, 540.0),
            "_plane": _code_number(s.plane, 180.0),
            "_motion_mode": _code_number(s.motion, 800.0),
            "_current_tool": float(s.tool), "_selected_tool": float(self.selected_tool),
            "_current_pocket": float(s.tool), "_selected_pocket":
                float(self.selected_tool) if self.selected_tool else -1.0,
            "_tool_offset": 0.0,  # no tool table is modelled: every offset is zero
            "_feed": s.feed_mm / (1.0 if s.feed_mode == "inverse_time" else scale),
            # S as programmed: rpm in G97, the surface speed (m/min or ft/min) in G96
            "_rpm": (s.surface_speed_m_per_min / (0.3048 if s.units == "G20" else 1.0)
                     if css else s.rpm),
            "_speed_override": 1.0, "_feed_override": 1.0, "_adaptive_feed": 0.0,
            "_feed_hold": 1.0,
            # 0 as in LinuxCNC's preview and standalone rs274: the program is not run by task
            "_task": 0.0, "_remap_level": 0.0,
            "_vmajor": 2.9, "_vminor": 0.0,
        }


class _BlockError(Exception):
    def __init__(self, code: str, message: str, span: Span):
        super().__init__(message)
        self.code, self.message, self.span = code, message, span


def _code_number(code: str | None, default: float) -> float:
    # LinuxCNC's number of a modal code in its parameters: G33.1 -> 331, G59.3 -> 593.
    if not code:
        return default
    return float(round(float(code[1:]) * 10))


def _unit_scale(units: str) -> float:
    return MM_PER_INCH if units == "G20" else 1.0


def _fmt(v: float) -> str:
    return f"{v:g}"


def _raw_number(text: str, word: Word) -> str | None:
    """The characters of ``word``'s value in its source line, None for an expression/param."""
    if not text or word.span.end_column <= word.span.column:
        return None
    raw = text[word.span.column:word.span.end_column - 1]
    if "#" in raw or "[" in raw:
        return None
    return raw


def _unused_message(letter: str) -> str:
    return {
        "I": "I word with no G2/G3 arc (or canned cycle) to use it",
        "K": "K word with no G2/G3 arc, G33 thread or canned cycle to use it",
        "R": "R word with no G2/G3 arc or canned cycle to use it",
        "J": "J word with no canned cycle to use it (a lathe's arcs use I and K)",
        "D": "D word with no G96 (maximum rpm) or cutter compensation to use it",
        "L": "L word with no G10, M66 or canned cycle to use it",
        "E": "E word with no M66-M68 to use it",
        "H": "H word with no G43 or canned cycle to use it",
        "P": "P word with no G4, G10, G64, M50-M53, M62-M66 or M-code to use it",
        "Q": "Q word with no M66-M68, M61, G64, canned cycle or M-code to use it",
        "$": "$ (spindle selection) word with no M3, M4, M5, M19, M51, G33, G33.1, G76, G95, "
             "G96 or G97 to use it",
    }[letter]


def _restore(now: ModalState, saved: ModalState) -> ModalState:
    # M72/M73 restore the modal codes, F and S; the tool and motion mode stay as they are.
    return saved.evolve(tool=now.tool, motion=now.motion)


def _program_end(s: ModalState, fanuc: bool) -> ModalState:
    # M2/M30 reset (LinuxCNC: G54, G17, G90, G94, M5, M9, G40, G80 ...; plane left as is here
    # because a lathe program continues in G18 after a restart).
    return s.evolve(distance="G90", feed_mode="per_rev" if fanuc else "per_min",
                    spindle_dir="off", coolant=frozenset(), cutter_comp="G40", motion="G1",
                    coord_system="G54")


def interpret(blocks: Iterable[Block], machine: MachineConfig | None = None, *,
              diagnostics: Diagnostics | None = None, params=None,
              dialect: str | None = None) -> Iterator[InterpretedBlock]:
    """Interpret a block stream; see :class:`Interpreter`.

    Parameters
    ----------
    blocks : iterable of Block
        Executable blocks in execution order.
    machine : MachineConfig, optional
        The lathe.
    diagnostics : Diagnostics, optional
        Receives the problems found.
    params : Parameters, optional
        Shared with the executor.
    dialect : str, optional
        Overrides the machine's input dialect.

    Returns
    -------
    iterator of InterpretedBlock
    """
    return Interpreter(machine, diagnostics=diagnostics, params=params, dialect=dialect).run(blocks)
