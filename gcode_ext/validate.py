"""Program-level rules of the extended language, checked over the interpreted blocks.

The interpreter already rejects blocks that cannot be executed (modal conflicts, missing words,
arcs that do not close, ...).  The rules here need the program's history or the machine:

=========================== =====================================================================
code                        rule
=========================== =====================================================================
``E_RPM_LIMIT``             an S word (G97) above the machine's ``spindle.max_rpm``
``W_CSS_CLAMP``             a G96 clamp (``D`` / ``G50 S``) above the machine's maximum
``E_STROKE``                an actuator position (offset, plus and minus half a profile's
                            peak-to-peak) outside the actuator's stroke
``E_PROFILE_AT_RAPID``      a rapid move (G0, G28, G30) while an M154 or M156 profile is active
``E_PROFILE_AT_SPINDLE_STOP`` M5 (or M19) while an M154 or M156 profile is active
``E_PROFILE_AT_END``        the program ends (M2, M30 or its last line) with a profile active
``E_OP_IN_CYCLE``           an actuator operation inside a canned cycle (its profile blocks,
                            or while a modal cycle such as G81 is in force)
``E_OP_NOT_ALONE``          M150-M159 must be alone on their block (N word and comments aside)
``E_OP_BLOCK_DELETE``       M150-M159 on a block-delete (``/``) line
``E_OP_SPINDLE_OFF``        M150, M152-M156 while the spindle is stopped (ramps are counted
                            in spindle revolutions)
``E_RESTORE_WITHOUT_REDUCTION`` M153 with no M152 in force
``E_REDUCTION_NESTED``      M152 while an M152 is already in force
``W_NO_PROFILE``            M155 with no profile active
``W_REDUCTION_AT_END``      the program ends with an M152 speed reduction in force
=========================== =====================================================================

Examples
--------
>>> from gcode_ext.errors import Diagnostics
>>> v = Validator(diagnostics=Diagnostics(), stroke_min_um=-16.9, stroke_max_um=16.9)
>>> v.stroke_range_um(offset_um=-15.0, pp_um=30.0)
(-30.0, 0.0)
"""

from __future__ import annotations

from gcode_ext.errors import Diagnostics
from gcode_ext.interpreter import InterpretedBlock
from gcode_ext.machine import MachineConfig
from gcode_ext.modal import CANNED_CYCLES
from gcode_ext.actuator_ops import OP_CODES

__all__ = ["Validator", "LATHE_STROKE_UM"]

# The lathe actuator's stroke (configs/actuators/lathe.toml): 0.0339 um/V x +-500 V.
LATHE_STROKE_UM = (-16.9, 16.9)

_ALLOWED_WITH_OP = frozenset("PQRKN")


class Validator:
    """Checks the rules above block by block; call :meth:`finish` after the last block.

    Parameters
    ----------
    machine : MachineConfig, optional
        Spindle limit and dialect.
    diagnostics : Diagnostics
        Receives the findings.
    stroke_min_um, stroke_max_um : float
        The actuator's travel relative to the CNC-commanded tool position.
    """

    def __init__(self, machine: MachineConfig | None = None, *, diagnostics: Diagnostics,
                 stroke_min_um: float = LATHE_STROKE_UM[0],
                 stroke_max_um: float = LATHE_STROKE_UM[1]):
        if stroke_min_um >= stroke_max_um:
            raise ValueError("stroke_min_um must be below stroke_max_um")
        self.machine = machine or MachineConfig()
        self.diagnostics = diagnostics
        self.stroke_min_um = stroke_min_um
        self.stroke_max_um = stroke_max_um
        self.offset_um = 0.0
        self.profile_pp_um = 0.0
        self.profile_block: InterpretedBlock | None = None
        self.profile_code = "M154"       # the code of the profile in force (M154 or M156)
        self.reductions: list[InterpretedBlock] = []
        self.last: InterpretedBlock | None = None
        self._ended = False

    def stroke_range_um(self, *, offset_um: float, pp_um: float) -> tuple[float, float]:
        """Lowest and highest actuator position of an offset with a profile around it."""
        return offset_um - pp_um / 2.0, offset_um + pp_um / 2.0

    # ------------------------------------------------------------------ per block
    def check(self, ib: InterpretedBlock) -> None:
        """Apply every rule to one interpreted block."""
        self.last = ib
        b = ib.block
        m_words = None
        has_s = False
        for w in b.words:
            letter = w[0]  # Word.letter
            if letter == "M":
                if m_words is None:
                    m_words = [w]
                else:
                    m_words.append(w)
            elif letter == "S":
                has_s = True
        if m_words is None:
            # No M word: of the rules below only the spindle speed (an S word) and a rapid
            # move under a profile can apply.
            if ib.skipped:
                return
            if has_s:
                self._spindle_rules(ib)
            if self.profile_block is not None:
                self._profile_rapid(ib)
            return
        op_words = [w for w in m_words if _name(w) in OP_CODES]
        if ib.skipped and ib.canned_cycle == "profile" and op_words:
            self._error("E_OP_IN_CYCLE", f"{_name(op_words[0])} inside the profile of a canned "
                        "cycle: the CNC runs these blocks itself, the add-on cannot follow them",
                        op_words[0].span, b)
        if ib.skipped:
            return
        self._spindle_rules(ib)
        if op_words:
            self._op_block_rules(ib, op_words)
        for op in ib.ops:
            self._op_rules(ib, op)
        if self.profile_block is not None:
            self._profile_rapid(ib)
            stop = _word(b, "M", 5) or _word(b, "M", 19)
            if stop is not None:
                self._error("E_PROFILE_AT_SPINDLE_STOP", f"{_name(stop)} stops the spindle while "
                            f"the {self.profile_code} profile of line {self.profile_block.block.span.line} is "
                            "active: end it with M155 first", stop.span, b)
        end = _word(b, "M", 2) or _word(b, "M", 30)
        if end is not None:
            self._at_end(end.span, b)

    def _profile_rapid(self, ib: InterpretedBlock) -> None:
        for rapid in ib.moves:
            if rapid[0] == "rapid":  # Move.kind
                break
        else:
            return
        if not self.diagnostics.storing:
            self.diagnostics.count_dropped("error")  # a program full of one mistake
            return
        b = ib.block
        w = _word(b, "G", 0) or _word(b, "G", 28) or _word(b, "G", 30)
        self._error("E_PROFILE_AT_RAPID", f"rapid move ({rapid.code}) while the {self.profile_code} "
                    f"profile of line {self.profile_block.block.span.line} is active: "
                    "end it with M155 first", w.span if w else b.span, b)

    def finish(self) -> None:
        """End-of-program rules (for a program that stops without M2/M30)."""
        if self._ended or self.last is None:
            return
        self._at_end(self.last.block.span, self.last.block)

    # ------------------------------------------------------------------ rules
    def _at_end(self, span, block) -> None:
        self._ended = True
        if self.profile_block is not None:
            self._error("E_PROFILE_AT_END", f"the program ends while the {self.profile_code} profile of line "
                        f"{self.profile_block.block.span.line} is active: end it with M155 "
                        "and retract with M151", span, block)
            self.profile_block = None
        if self.reductions:
            self.diagnostics.warning("W_REDUCTION_AT_END", "the program ends with the M152 speed "
                                     f"reduction of line {self.reductions[-1].block.span.line} in "
                                     "force (M153 restores the speed)", span, block.text)

    def _spindle_rules(self, ib: InterpretedBlock) -> None:
        b = ib.block
        s_word = b.word("S")
        max_rpm = self.machine.spindle.max_rpm
        if s_word is None:
            return
        g50 = _word(b, "G", 50) if b.dialect == "fanuc" else None
        clamp_word = b.word("D") if (_word(b, "G", 96) and b.dialect != "fanuc") else None
        if g50 is not None:
            if s_word.value > max_rpm:
                self.diagnostics.warning("W_CSS_CLAMP", f"G50 S{s_word.value:g} is above the "
                                         f"machine's maximum of {max_rpm:g} rpm: the spindle "
                                         "stops there", s_word.span, b.text)
            return
        if clamp_word is not None and clamp_word.value > max_rpm:
            self.diagnostics.warning("W_CSS_CLAMP", f"G96 D{clamp_word.value:g} is above the "
                                     f"machine's maximum of {max_rpm:g} rpm: the spindle stops "
                                     "there", clamp_word.span, b.text)
        if not ib.state.css and s_word.value > max_rpm:
            self._error("E_RPM_LIMIT", f"S{s_word.value:g} is above the machine's maximum "
                        f"spindle speed of {max_rpm:g} rpm (machine config spindle.max_rpm)",
                        s_word.span, b)

    def _op_block_rules(self, ib: InterpretedBlock, op_words) -> None:
        b = ib.block
        w0 = op_words[0]
        others = [w for w in b.words if w is not w0 and
                  (w.letter in "GM" or w.letter not in _ALLOWED_WITH_OP)]
        if others:
            o = others[0]
            self._error("E_OP_NOT_ALONE", f"{_name(w0)} must be alone on its block (its own words, "
                        f"an N number and comments aside): move {o.letter}"
                        f"{o.value:g} to another block", o.span, b)
        if b.block_delete:
            self._error("E_OP_BLOCK_DELETE", f"{_name(w0)} on a block-delete line: the add-on "
                        "cannot know whether the CNC skips it", w0.span, b)
        if ib.state.motion in CANNED_CYCLES.get(b.dialect, ()) and ib.state.motion not in (
                "G70", "G71", "G72", "G76"):
            self._error("E_OP_IN_CYCLE", f"{_name(w0)} while the canned cycle {ib.state.motion} "
                        "is in force: cancel it with G80 first", w0.span, b)

    def _op_rules(self, ib: InterpretedBlock, op) -> None:
        b = ib.block
        p = op.params
        ctx = op.context
        spindle_needed = op.kind in ("cut", "speed_reduction", "speed_restore", "profile",
                                     "profile_end", "profile_table")
        if spindle_needed and ctx.spindle_dir == "off":
            self._error("E_OP_SPINDLE_OFF", f"{op.code} with the spindle stopped: its ramp and "
                        "timing are counted in spindle revolutions; start the spindle (M3/M4) "
                        "first", op.span, b)
        if op.kind == "cut":
            lo, hi = self.stroke_range_um(offset_um=p["depth_um"], pp_um=self.profile_pp_um)
            what = f"M150 P{p['depth_um']:g}" + (
                f" with the active profile of {self.profile_pp_um:g} um p-p" if self.profile_pp_um else "")
            self._stroke(what, lo, hi, op, b)
            self.offset_um = p["depth_um"]
        elif op.kind == "retract":
            self._stroke(f"M151 P{p['retract_um']:g}", -p["retract_um"], -p["retract_um"], op, b)
            self.offset_um = -p["retract_um"]
            self.profile_pp_um = 0.0
            self.profile_block = None
        elif op.kind == "profile":
            lo, hi = self.stroke_range_um(offset_um=self.offset_um, pp_um=p.get("pp_um", 0.0))
            self._stroke(f"M154 P{p.get('pp_um', 0.0):g} around the offset {self.offset_um:g} um",
                         lo, hi, op, b)
            self.profile_pp_um = p.get("pp_um", 0.0)
            self.profile_block = ib
            self.profile_code = "M154"
        elif op.kind == "profile_table":
            # its shape is in a file: the scheduler (spindle_sync) checks its stroke
            self.profile_pp_um = 0.0
            self.profile_block = ib
            self.profile_code = "M156"
        elif op.kind == "profile_end":
            if self.profile_block is None:
                self.diagnostics.warning("W_NO_PROFILE", "M155 with no M154 profile active: "
                                         "nothing to end", op.span, b.text)
            self.profile_pp_um = 0.0
            self.profile_block = None
        elif op.kind == "speed_reduction":
            if self.reductions:
                self._error("E_REDUCTION_NESTED", "M152 while the M152 of line "
                            f"{self.reductions[-1].block.span.line} is in force: restore with "
                            "M153 first", op.span, b)
            self.reductions.append(ib)
        elif op.kind == "speed_restore":
            if not self.reductions:
                self._error("E_RESTORE_WITHOUT_REDUCTION", "M153 with no M152 speed reduction in "
                            "force: nothing to restore", op.span, b)
            else:
                self.reductions.pop()

    def _stroke(self, what, lo, hi, op, b) -> None:
        if lo < self.stroke_min_um - 1e-9 or hi > self.stroke_max_um + 1e-9:
            reach = f"{lo:g}..{hi:g} um" if lo != hi else f"{lo:g} um"
            self._error("E_STROKE", f"{what} reaches {reach}, beyond the actuator's stroke of "
                        f"{self.stroke_min_um:g}..{self.stroke_max_um:g} um", op.span, b)

    def _error(self, code, message, span, block) -> None:
        self.diagnostics.error(code, message, span, block.text)


def _name(word) -> str:
    v = word.value
    return f"{word.letter}{int(v)}" if abs(v - round(v)) < 1e-9 else f"{word.letter}{v:g}"


def _word(block, letter, value):
    for w in block.words:
        if w.letter == letter and abs(w.value - value) < 1e-6:
            return w
    return None
