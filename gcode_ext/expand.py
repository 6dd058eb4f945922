"""Expansion: an extended program -> a plain CNC program + an ActuatorJob.

Every line of the source is kept as it is, except the M150-M159 lines, which become handshakes
in the machine's output dialect (see :mod:`gcode_ext.emit_linuxcnc`, :mod:`gcode_ext.emit_fanuc`
and ``docs/expansion.md``):

* every operation is a sync point: the CNC publishes its index (1, 2, ... counted at run time);
* M152 also sets the reduced speed as ``G97 S<rpm>`` (in G96: the rpm at the present diameter),
  M153 gives back the mode and speed it replaced (``G96 ... S<v>`` or ``S<rpm>``);
* M159 waits for the add-on's *done* signal, with its timeout and an alarm;
* before each M5, M2 and M30 executed after an operation the CNC also waits, so that no ramp
  counted in spindle revolutions is still running when the spindle stops.

The program must check without errors first; the operations must be alone on their lines
(rule ``E_OP_NOT_ALONE``), so whole lines are replaced.

Examples
--------
>>> src = '''G21 G18 G7
... G97 S1280 M3
... G0 X50 Z1
... M150 P-15
... M151 P15
... M5
... M2'''
>>> out = expand_program(src, filename="p.ngc")
>>> print(out.program_text, end="")
#<_pz_op> = 0 (piezoturn: actuator sync point counter)
G21 G18 G7
G97 S1280 M3
G0 X50 Z1
; piezoturn: M150 P-15
#<_pz_op> = [#<_pz_op> + 1]
M68 E0 Q#<_pz_op>
; piezoturn: M151 P15
#<_pz_op> = [#<_pz_op> + 1]
M68 E0 Q#<_pz_op>
M66 P0 L3 Q10
o<pz_e6> if [#5399 LT 0]
  (ABORT, actuator operations on line 6 not done)
o<pz_e6> endif
M5
M2
>>> [op.kind for op in out.job.ops]
['cut', 'retract']
"""

from __future__ import annotations

import os
import re
import tempfile
from dataclasses import dataclass
from pathlib import Path

from gcode_ext.check import CheckResult, check_program
from gcode_ext.emit_fanuc import FanucEmitter
from gcode_ext.emit_linuxcnc import LinuxcncEmitter
from gcode_ext.errors import Diagnostics, GcodeError
from gcode_ext.job import ActuatorJob
from gcode_ext.machine import MachineConfig
from gcode_ext.source import Span
from gcode_ext.validate import LATHE_STROKE_UM

__all__ = ["Expansion", "ExpandError", "expand_program", "write_expansion"]


class ExpandError(GcodeError):
    """The program cannot be expanded; :attr:`diagnostics` holds every reason."""

    def __init__(self, diagnostics: Diagnostics):
        first = next((d for d in diagnostics.items if d.severity == "error"), None)
        span = first.span if first else Span("<program>", 0, 0, 0)
        super().__init__(first.code if first else "E_EXPAND",
                         first.message if first else "cannot expand", span)
        self.diagnostics = diagnostics


@dataclass
class Expansion:
    """The two halves of an expanded program.

    Attributes
    ----------
    program_text : str
        The CNC program.
    job : ActuatorJob
        The actuator job.
    check : CheckResult
        The check it was made from.
    line_map : tuple of int
        For each line of ``program_text`` (entry 0 = its line 1), the line of the extended
        source it came from: the source line itself, or the one whose operation or implicit
        wait it replaces or precedes (the dialect header: the first source line after it).
    """

    program_text: str
    job: ActuatorJob
    check: CheckResult
    line_map: tuple = ()

    def source_line(self, cnc_line: int) -> int:
        """The source line behind line ``cnc_line`` (1-based) of the CNC program (0: none).

        Examples
        --------
        >>> e = expand_program("G21 G18 G7\\nS600 M3\\nM150 P-5\\nM2\\n", filename="t.ngc")
        >>> [e.source_line(k) for k in range(1, len(e.program_text.splitlines()) + 1)]
        [1, 1, 2, 3, 3, 3, 4, 4, 4, 4, 4]
        """
        return self.line_map[cnc_line - 1] if 0 < cnc_line <= len(self.line_map) else 0


def expand_program(text: str, *, filename: str = "<program>", machine: MachineConfig | None = None,
                   stroke_min_um: float = LATHE_STROKE_UM[0],
                   stroke_max_um: float = LATHE_STROKE_UM[1],
                   max_iterations: int = 100_000) -> Expansion:
    """Check ``text`` and expand it.

    Parameters
    ----------
    text : str
        The extended program.
    filename : str
        Its name (diagnostics, job).
    machine : MachineConfig, optional
        Dialects, I/O numbers, defaults.
    stroke_min_um, stroke_max_um : float
        The actuator's stroke.
    max_iterations : int
        Executor loop limit.

    Returns
    -------
    Expansion

    Raises
    ------
    ExpandError
        When the check found errors, or the expansion itself cannot be made
        (``E_DIALECT_TRANSLATION``, ``E_EXPAND_VARIES``).
    """
    machine = machine or MachineConfig()
    emitter = (LinuxcncEmitter(machine.linuxcnc) if machine.output_dialect == "linuxcnc"
               else FanucEmitter(machine.fanuc))
    # What the expansion needs of each block, collected while the check streams: the lines
    # that replace an operation's line, and the stops (M5/M2/M30) that may need a wait.
    events: list[tuple] = []

    def collect(ib) -> None:
        span = ib.block.span
        if span.file != filename:
            return
        if ib.ops:
            events.append((span.line, not any(op.kind == "wait" for op in ib.ops),
                           _op_lines(ib, emitter, machine), ib.ops[0].span, ib.block.text))
        elif not ib.skipped and (ib.has("M5") or ib.has("M2") or ib.has("M30")):
            events.append((span.line, None, None, None, None))

    result = check_program(text, filename=filename, machine=machine, stroke_min_um=stroke_min_um,
                           stroke_max_um=stroke_max_um, max_iterations=max_iterations,
                           on_block=collect)
    diags = result.diagnostics
    lines = text.splitlines()
    if machine.input_dialect != machine.output_dialect:
        diags.error("E_DIALECT_TRANSLATION", f"the machine reads {machine.input_dialect} programs "
                    f"but its CNC speaks {machine.output_dialect}: translating whole programs "
                    "between dialects is not supported", Span(filename, 1, 1, 2),
                    lines[0] if lines else "")
    if diags.has_errors:
        raise ExpandError(diags)
    replacements: dict[int, list[str]] = {}
    waits_before: set[int] = set()
    pending = False  # an operation has been issued since the last wait
    for line_no, op_pending, new, span, source in events:
        if new is not None:
            pending = op_pending
            old = replacements.get(line_no)
            if old is not None and old != new:
                diags.error("E_EXPAND_VARIES", f"line {line_no} runs more than once with different "
                            "results (e.g. M152 at different diameters): the CNC program cannot "
                            "hold both; move it out of the loop or subroutine", span, source)
            replacements[line_no] = new
        elif pending:
            waits_before.add(line_no)
            pending = False
    if diags.has_errors:
        raise ExpandError(diags)
    out: list[str] = []
    src: list[int] = []        # the source line of every line of out

    def put(i: int, new_lines) -> None:
        for x in new_lines:
            out.append(x)
            src.append(i)

    header_at = _header_position(lines, machine.output_dialect)
    for i, line in enumerate(lines, start=1):
        if i - 1 == header_at:
            put(i, emitter.header())
        indent = re.match(r"\s*", line).group(0)
        if i in replacements:
            put(i, [indent + emitter.comment(line.strip())])
            put(i, (indent + x for x in replacements[i]))
            continue
        if i in waits_before:
            put(i, (indent + x for x in emitter.wait(
                line=i, timeout_s=machine.mcodes.wait_timeout_s,
                what="actuator operations", tag="e")))
        put(i, [line])
    if header_at >= len(lines):
        put(len(lines), emitter.header())
    text = "\n".join(out) + "\n"
    # the emitters return whole lines; a line break inside one would shift the map
    assert len(src) == text.count("\n"), "an emitted line holds a line break"
    return Expansion(text, result.job, result, tuple(src))


def _op_lines(ib, emitter, machine) -> list[str]:
    line = ib.block.span.line
    lines: list[str] = []
    for op in ib.ops:
        lines.extend(emitter.sync(line=line))
        p = op.params
        if op.kind == "speed_reduction":
            lines.extend(emitter.spindle_rpm(p["rpm"]))
        elif op.kind == "speed_restore":
            if "surface_speed_m_per_min" in p:
                v = p["surface_speed_m_per_min"]
                if ib.state.units == "G20":
                    v /= 0.3048
                lines.extend(emitter.spindle_css(v, p.get("max_rpm")))
            elif "rpm" in p:
                lines.extend(emitter.spindle_rpm(p["rpm"]))
        elif op.kind == "wait":
            what = ("actuator op #<_pz_op>" if emitter.dialect == "linuxcnc" else "ACTUATOR OP")
            if emitter.dialect == "linuxcnc":
                what = f"actuator op {emitter.counter}"
            lines.extend(emitter.wait(line=line, timeout_s=p["timeout_s"], what=what))
    return lines


def _header_position(lines: list[str], dialect: str) -> int:
    """Index of the line before which the header goes (after ``%`` and a Fanuc O number)."""
    i = 0
    while i < len(lines) and not lines[i].strip():
        i += 1
    if i < len(lines) and lines[i].strip().startswith("%"):
        i += 1
        if dialect == "fanuc" and i < len(lines) and re.match(r"\s*O\d+", lines[i], re.I):
            i += 1
    elif dialect == "fanuc" and i < len(lines) and re.match(r"\s*O\d+", lines[i], re.I):
        i += 1
    return i


def write_expansion(expansion: Expansion, out_dir: str | os.PathLike, stem: str,
                    extension: str) -> tuple[Path, Path]:
    """Write ``<stem>.cnc.<extension>`` and ``<stem>.job.json`` atomically into ``out_dir``.

    Parameters
    ----------
    expansion : Expansion
        What :func:`expand_program` returned.
    out_dir : str or os.PathLike
        Directory to write into (created if missing).
    stem : str
        File name stem of both outputs.
    extension : str
        Extension of the CNC program, without the dot (the machine's ``program_extension``).

    Returns
    -------
    tuple of pathlib.Path
        The CNC program and the job file.
    """
    d = Path(out_dir)
    d.mkdir(parents=True, exist_ok=True)
    prog = d / f"{stem}.cnc.{extension}"
    job = d / f"{stem}.job.json"
    _atomic_write(prog, expansion.program_text)
    _atomic_write(job, expansion.job.to_json())
    return prog, job


def _atomic_write(path: Path, text: str) -> None:
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="\n") as fh:
            fh.write(text)
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
