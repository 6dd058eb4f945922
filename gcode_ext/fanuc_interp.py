"""The Fanuc lathe's canned cycles inside the interpreter (a mixin of :class:`Interpreter`).

Fanuc's cycles are passed to the CNC unchanged: the interpreter checks their words as the
control does (:mod:`gcode_ext.fanuc_cycles`), estimates their time and knows where the tool is
after them.  G71-G73 (and a G70 that comes first) are followed by the blocks of their profile,
``N(P)`` to ``N(Q)``: the control runs them inside the cycle, so here they are read into the
profile and skipped (interpreted on a copy of the state, their faults reported).  A profile
whose ``N(Q)`` never comes, or that does not start with ``N(P)``, is an error.

Examples
--------
>>> from gcode_ext.check import check_program
>>> from gcode_ext.machine import FanucIo, MachineConfig
>>> m = MachineConfig(input_dialect="fanuc", output_dialect="fanuc")
>>> r = check_program('''O1
... G21 G99 G97 S800 M3
... G0 X50. Z2.
... G71 U2. R0.5
... G71 P10 Q20 U0.4 W0.1 F0.25
... N10 G0 X30.
... G1 Z-20.
... N20 X50.
... G70 P10 Q20 F0.1
... M30''', machine=m)
>>> r.ok, [b.canned_cycle for b in r.blocks if b.canned_cycle]
(True, ['G71', 'G71', 'profile', 'profile', 'G71', 'G70'])
"""

from __future__ import annotations

from gcode_ext.errors import Diagnostics, WordError
from gcode_ext.fanuc_cycles import (ROUGHING, CycleMemory, g76_passes,
                                    g76_thread, remember, roughing_depth_mm, roughing_passes)
from gcode_ext.motion import Move, feed_time_s

__all__ = ["FanucCycles"]


class FanucCycles:
    """Fanuc cycle handling; expects the :class:`~gcode_ext.interpreter.Interpreter` state."""

    _cycle_memory: CycleMemory
    _skip_until: float | None
    _collect: list | None

    def _init_fanuc_cycles(self) -> None:
        self._cycle_memory = CycleMemory()
        self._profiles: dict[float, list] = {}   # profile blocks by their P
        self._skip_until = None                  # N(Q) that ends the profile being read
        self._collect = None
        self._profile_of: dict = {}              # the cycle that is reading a profile

    # ------------------------------------------------------------------ dispatch
    def _fanuc_cycle(self, block, words, cycle, span) -> list[Move]:
        values = {k: w.value for k, w in words.items()}
        if cycle in ROUGHING + ("G74", "G75", "G76"):
            scaled = {k: self._lin(words[k]) for k in ("U", "W") if k in words}
            if cycle in ("G71", "G72") and "R" in words:
                scaled["R"] = self._lin(words["R"])
            if cycle == "G76" and "Q" in words:
                scaled["Q_mm"] = words["Q"].value * self._increment_mm()
            if remember(cycle, {**values, **scaled}, self._cycle_memory):
                return []   # the first block of the two-block format: parameters only
        if cycle in ROUGHING or (cycle == "G70" and words.get("P") is not None and
                                 words["P"].value not in self._profiles):
            return self._start_profile(block, words, cycle)
        if cycle == "G70":
            return [self._finishing(block, words)]
        if cycle == "G76":
            return [self._thread_cycle(block, words)]
        return [self._straight_cycle(block, words, cycle)]

    def _increment_mm(self) -> float:
        return 0.0254 * 0.1 if self.state.units == "G20" else \
            self.machine.fanuc.least_input_increment_mm

    # ------------------------------------------------------------------ G70-G73 profiles
    def _start_profile(self, block, words, cycle) -> list[Move]:
        for letter in "PQ":
            if letter not in words:
                raise WordError("E_MISSING_WORD", f"{cycle} needs P and Q: the sequence "
                                      "numbers of the first and last block of the profile -- "
                                      "alarm PS0062", None)
        s = self.state
        cut = None
        if cycle in ("G71", "G72"):
            d = words.get("D")
            one_block = None
            if d is not None:
                one_block = d.value * (self._increment_mm() if self._literal_integer(d) else 1.0)
                one_block *= 25.4 if (s.units == "G20" and not self._literal_integer(d)) else 1.0
            cut = roughing_depth_mm(cycle, one_block, self._cycle_memory)
        divisions = None
        if cycle == "G73":
            divisions = words["D"].value if "D" in words else (
                self._cycle_memory.g73[2] if self._cycle_memory.g73 else 1.0)
        self._skip_until = words["Q"].value
        self._collect = []
        self._profiles[words["P"].value] = self._collect
        self._profile_of = {"cycle": cycle, "p": words["P"].value, "q": words["Q"].value,
                            "line": block.span.line, "cut": cut, "divisions": divisions,
                            "feed": words["F"].value if "F" in words else s.feed_mm,
                            "span": words["P"].span, "text": block.text}
        return []   # the estimate is made when the profile has been read

    def _profile_block(self, block):
        from gcode_ext.interpreter import InterpretedBlock
        first = not self._collect
        self._collect.append(block)
        info = self._profile_of
        if first and (block.line_number is None or abs(block.line_number - info["p"]) > 1e-9):
            self.diagnostics.error("E_CYCLE_PROFILE", f"{info['cycle']} P{info['p']:g}: its "
                                   f"profile must follow it, starting with N{info['p']:g} -- "
                                   "alarm PS0063, the block of P is not found here",
                                   info["span"], info["text"])
        if block.line_number is not None and abs(block.line_number - self._skip_until) < 1e-9:
            self._skip_until = None
            return InterpretedBlock(block, self.state, (), (self._profile_estimate(block),),
                                    position=self.position, canned_cycle=info["cycle"],
                                    skipped=True)
        from gcode_ext.modal import code_name
        codes = tuple(code_name(w.letter, w.value) for w in block.words if w.letter in "GM")
        return InterpretedBlock(block, self.state, codes, position=self.position, skipped=True,
                                canned_cycle="profile")

    def _profile_estimate(self, block) -> Move:
        info = self._profile_of
        length, depth = self._sandbox(self._collect, self.diagnostics)
        start = self.position
        if info["cycle"] == "G70":
            passes = 1
        else:
            passes = roughing_passes(info["cycle"], depth, info["cut"], info["divisions"])
        feed = info["feed"] or self.state.feed_mm
        t = passes * feed_time_s(length, max(feed, 1e-9), self.state.feed_mode,
                                 lambda u: start[0], self.rpm_at)
        return Move("cycle", info["cycle"], start, start, time_s=t, line=block.span.line)

    def _sandbox(self, blocks, diagnostics=None) -> tuple[float, float]:
        """Path length and radial depth of a cycle profile, interpreted on a copy (its faults
        reported to ``diagnostics`` the first time it is read)."""
        sub = type(self)(self.machine, diagnostics=diagnostics or Diagnostics(),
                         dialect=self.dialect)
        sub.state, sub.position = self.state, self.position
        length, xs = 0.0, [self.position[0]]
        for b in blocks:
            ib = sub.step(b)
            for m in ib.moves:
                length += m.length_mm
                xs.append(m.end[0])
        return length, abs(max(xs) - min(xs))

    def _finishing(self, block, words) -> Move:
        s = self.state
        start = self.position
        length, _ = self._sandbox(self._profiles[words["P"].value])
        feed = self._lin(words["F"]) if "F" in words else s.feed_mm
        t = feed_time_s(length, max(feed, 1e-9), s.feed_mode, lambda u: start[0], self.rpm_at)
        return Move("cycle", "G70", start, start, time_s=t, line=block.span.line)

    def _finish_fanuc_cycles(self) -> None:
        """End of the program: a profile still being read never found its N(Q)."""
        if self._skip_until is not None:
            info = self._profile_of
            self.diagnostics.error("E_CYCLE_PROFILE", f"{info['cycle']} on line {info['line']}: "
                                   f"the program has no block N{info['q']:g} to end its "
                                   f"profile (Q{info['q']:g}) -- alarm PS0063",
                                   info["span"], info["text"])
            self._skip_until = None

    # ------------------------------------------------------------------ G74-G76, G90-G94
    def _thread_cycle(self, block, words) -> Move:
        s = self.state
        start = self.position
        end = self._target(words, False)
        values = {k: w.value for k, w in words.items()}
        if "K" in words:
            values["K"] = self._lin(words["K"], diameter=False)
            if "D" in words:
                d = words["D"]
                values["D"] = d.value * (self._increment_mm() if self._literal_integer(d)
                                         else (25.4 if s.units == "G20" else 1.0))
        height, first, finishing = g76_thread(values, self._cycle_memory, self._increment_mm())
        lead = self._lin(words["F"]) if "F" in words else 0.0
        if lead <= 0.0:
            raise WordError("E_THREAD_NO_PITCH", "G76 needs F: the thread lead -- alarm "
                                  "PS0062", None)
        passes = g76_passes(height_mm=height, first_mm=first, finishing=finishing)
        length = abs(end[1] - start[1])
        t_pass = feed_time_s(length, lead, "per_rev", lambda u: start[0], self.rpm_at)
        t = passes * (t_pass + 60.0 * (length + 2 * height) / self.machine.motion.rapid_mm_per_min)
        return Move("cycle", "G76", start, start, time_s=t, line=block.span.line)

    def _straight_cycle(self, block, words, cycle) -> Move:
        """G74/G75 (peck drilling, grooving), G90/G92/G94 (turning, threading, facing):
        the tool is back at the start point afterwards."""
        s = self.state
        start = self.position
        end = self._target(words, False)
        dist = abs(end[1] - start[1]) + abs(end[0] - start[0])
        if cycle == "G92":
            pitch = self._lin(words["F"]) if "F" in words else s.feed_mm
            t = feed_time_s(abs(end[1] - start[1]), max(pitch, 1e-9), "per_rev",
                            lambda u: end[0], self.rpm_at)
        else:
            t = feed_time_s(dist, max(s.feed_mm, 1e-9), s.feed_mode, lambda u: end[0],
                            self.rpm_at)
        t += 60.0 * dist / self.machine.motion.rapid_mm_per_min
        return Move("cycle", cycle, start, start, time_s=t, line=block.span.line)


class FanucWords:
    """Fanuc words the interpreter reads the Fanuc way (a mixin of the interpreter)."""

    _data_setting = False   # between G10 L50 and G11: parameter data blocks

    def _fanuc_g10(self, block, words, gword) -> None:
        """G10: offsets or parameters written into the control (G10 L50 ... G11: a block of
        parameter data).  Passed to the CNC with a note; nothing here depends on them."""
        if "L" in words and round(words["L"].value) == 50:
            self._data_setting = True
        self.diagnostics.note("N_DATA_SETTING", "G10 writes offset or parameter data into the "
                              "control: passed to the CNC unchanged, not modelled here",
                              gword.span, block.text)

    def _data_block(self, block):
        """A block of G10 L50 parameter data, up to G11 (skipped)."""
        from gcode_ext.interpreter import InterpretedBlock
        if any(w.letter == "G" and abs(w.value - 11.0) < 1e-9 for w in block.words):
            self._data_setting = False
        return InterpretedBlock(block, self.state, (), position=self.position, skipped=True,
                                canned_cycle="data")

    def _fanuc_dwell_s(self, words, gword) -> float:
        """G04: P in ms (integer), or X/U in seconds; Haas takes P with a decimal point as
        seconds."""
        if "P" in words:
            p = words["P"]
            if not self._literal_integer(p) and "." in (self._current_text[
                    p.span.column:p.span.end_column - 1]):
                if self.machine.fanuc.variant == "haas":
                    return p.value
                raise WordError("E_DECIMAL_POINT", "G04 P is the dwell in milliseconds and "
                                      "takes no decimal point (write X1.5 or P1500) -- alarm "
                                      "PS0007, illegal use of decimal point", "P")
            return p.value / 1000.0
        w = words.get("X") or words.get("U")
        if w is None:
            raise WordError("E_DWELL_NO_TIME", "G04 needs P (milliseconds) or X/U "
                                  "(seconds)", None)
        v = w.value
        if self.machine.fanuc.decimal_point == "standard" and self._literal_integer(w):
            v *= 0.001
        return v
