"""One call to check a program: parse, execute, interpret and validate.

:func:`check_program` runs the front end (:func:`gcode_ext.executor.execute`), the interpreter
and the validator over a program, block by block, and returns a :class:`CheckResult` holding
every diagnostic, the actuator operations, the :class:`ActuatorJob` and the program's totals.
It streams: memory does not grow with the program (a million-line file is checked in a few
tens of MB) unless ``keep=True`` asks for every interpreted block.  ``result.blocks`` and
``result.moves`` are still there for a program given as a string or a list of lines: it is
checked again, keeping the blocks, the first time they are asked for.

Examples
--------
>>> r = check_program('''G21 G18 G7
... G0 X50 Z2
... G97 S1280 M3
... M150 P-15
... G1 Z-5 F100
... M151 P15
... M5
... M2''', filename="p.ngc")
>>> r.ok, len(r.ops), [op.code for op in r.ops], round(r.estimated_time_s, 2)
(True, 2, ['M150', 'M151'], 7.06)
>>> r.summary()["blocks"], r.blocks[1].moves[0].end
(8, (25.0, 2.0))
>>> r = check_program("G1 G0 X1", filename="bad.ngc")
>>> print(r.diagnostics.items[0].format())
bad.ngc:1:4: error: G1 and G0 are both in the motion modal group: a block may hold only one code of each group [E_MODAL_CONFLICT]
  G1 G0 X1
     ^~
"""

from __future__ import annotations

import math
import os
from typing import Callable, Iterable, Sequence

from gcode_ext.actuator_ops import ActuatorOp
from gcode_ext.dialect_hint import HINT_LINES, hint_message, looks_like
from gcode_ext.errors import Diagnostics
from gcode_ext.executor import execute, execute_simple
from gcode_ext.interpreter import NOT_SIMPLE, InterpretedBlock, Interpreter
from gcode_ext.job import ActuatorJob, JobOp
from gcode_ext.machine import MachineConfig
from gcode_ext.motion import Move
from gcode_ext.parameters import Parameters
from gcode_ext.source import Span
from gcode_ext.validate import LATHE_STROKE_UM, Validator

__all__ = ["CheckResult", "check_program", "MAX_REPEATED_REPORTS"]

# Problems reported again (the same code at the same place) before the check gives up: the
# CNC would have stopped at the first of them.
MAX_REPEATED_REPORTS = 1000


class CheckResult:
    """Everything :func:`check_program` found.

    Parameters
    ----------
    filename : str
    machine : MachineConfig
    diagnostics : Diagnostics
    blocks : list of InterpretedBlock or None
        Every interpreted block in execution order, or None when they were not kept.
    job : ActuatorJob
        The actuator operations (also when errors were found: then it must not be run).
    ops : list of ActuatorOp, optional
        With ``blocks=None``: the operations in sync-index order.
    totals : dict, optional
        With ``blocks=None``: ``blocks`` and ``moves`` (counts, moves without dwells and
        spindle ramps) and ``time_s`` (the sum of the move times, in order).
    again : callable, optional
        With ``blocks=None``: returns the blocks by checking the program again.
    """

    def __init__(self, filename: str, machine: MachineConfig, diagnostics: Diagnostics,
                 blocks: list[InterpretedBlock] | None, job: ActuatorJob, *,
                 ops: list[ActuatorOp] | None = None, totals: dict | None = None,
                 again: Callable[[], list[InterpretedBlock]] | None = None):
        self.filename = filename
        self.machine = machine
        self.diagnostics = diagnostics
        self.job = job
        self._blocks = blocks
        self._ops = ops
        self._totals = totals
        self._again = again

    def __repr__(self) -> str:
        return (f"CheckResult(filename={self.filename!r}, ok={self.ok}, "
                f"summary={self.summary()!r})")

    @property
    def blocks(self) -> list[InterpretedBlock]:
        """Every interpreted block, in execution order (re-checks a streamed program once).

        Raises
        ------
        ValueError
            For a streamed program read from an iterator (a file): check it with
            ``keep=True`` to have its blocks.
        """
        if self._blocks is None:
            if self._again is None:
                raise ValueError(f"{self.filename}: the blocks were not kept and the program "
                                 "was read from an iterator; check it with keep=True")
            self._blocks = self._again()
        return self._blocks

    @blocks.setter
    def blocks(self, value: list[InterpretedBlock]) -> None:
        self._blocks = value
        self._ops = self._totals = None

    @property
    def kept(self) -> bool:
        """True when the blocks are in memory (``keep=True``, or asked for once)."""
        return self._blocks is not None

    @property
    def ok(self) -> bool:
        """True when no error was found (warnings and notes allowed)."""
        return not self.diagnostics.has_errors

    @property
    def moves(self) -> list[Move]:
        """Every canonical move, in order (see :attr:`blocks`)."""
        return [m for b in self.blocks for m in b.moves]

    @property
    def ops(self) -> list[ActuatorOp]:
        """Every actuator operation, in sync-index order."""
        if self._ops is not None:
            return self._ops
        return [op for b in self.blocks for op in b.ops]

    @property
    def estimated_time_s(self) -> float:
        """Estimated duration of the program (inf when a feed move can never finish)."""
        if self._totals is not None:
            return self._totals["time_s"]
        return sum(m.time_s for m in self.moves)

    def summary(self) -> dict:
        """Counts for a report: blocks, moves, ops, diagnostics by severity, time."""
        t = self.estimated_time_s
        if self._totals is not None:
            n_blocks, n_moves = self._totals["blocks"], self._totals["moves"]
        else:
            n_blocks = len(self.blocks)
            n_moves = sum(1 for m in self.moves if m.kind not in ("dwell", "spindle"))
        return {"blocks": n_blocks,
                "moves": n_moves,
                "ops": len(self.ops),
                "errors": self.diagnostics.count("error"),
                "warnings": self.diagnostics.count("warning"),
                "notes": self.diagnostics.count("note"),
                "estimated_time_s": round(t, 3) if math.isfinite(t) else None}

    def to_dict(self) -> dict:
        """The ``piezoturn check --json`` document."""
        return {"ok": self.ok, "file": self.filename,
                "diagnostics": [{"severity": d.severity, "line": d.span.line,
                                 "column": d.span.column, "end_column": d.span.end_column,
                                 "code": d.code, "message": d.message}
                                for d in self.diagnostics.items],
                "summary": self.summary()}


def check_program(text_or_lines: str | Iterable[str], *, filename: str = "<program>",
                  machine: MachineConfig | None = None,
                  stroke_min_um: float = LATHE_STROKE_UM[0],
                  stroke_max_um: float = LATHE_STROKE_UM[1],
                  max_iterations: int = 100_000, block_delete: bool = False,
                  keep: bool = False,
                  on_block: Callable[[InterpretedBlock], None] | None = None,
                  subprogram_dirs: Sequence[str | os.PathLike] = (),
                  diagnostics: Diagnostics | None = None,
                  params: Parameters | None = None) -> CheckResult:
    """Check a program completely and collect every problem.

    Parameters
    ----------
    text_or_lines : str or iterable of str
        The program: its text, a list of lines, or any iterable of lines (an open file is
        read as the check goes).
    filename : str
        Name used in diagnostics.
    machine : MachineConfig, optional
        The lathe; the LinuxCNC simulator lathe when omitted.
    stroke_min_um, stroke_max_um : float
        The actuator's stroke (default: the lathe actuator, +-16.9 um).
    max_iterations : int
        Loop limit of the executor (a runaway loop is an error).
    block_delete : bool
        The CNC's block-delete switch.
    keep : bool
        Keep every interpreted block in the result (memory grows with the program).  When
        False, ``result.blocks`` checks a string or list program again on first use.
    on_block : callable, optional
        Called with each :class:`InterpretedBlock` after it was validated, in execution
        order (to collect what a caller needs while streaming).
    subprogram_dirs : sequence of path
        Folders holding what the program calls but does not contain: LinuxCNC subroutine
        files (``name.ngc``) and user M-codes (``M100``-``M199``), Fanuc programs stored in the
        control (``O0002.nc``); see :func:`gcode_ext.executor.execute`.  ``piezoturn check``
        passes the program's own folder unless ``--subprograms`` says otherwise.
    diagnostics : Diagnostics, optional
        Collect into this (e.g. to see, from ``on_block``, what was reported so far).
    params : Parameters, optional
        The parameter store to start from, e.g. with the machine's live inputs bound (a
        Fanuc PLC interface variable the add-on answers through).

    Returns
    -------
    CheckResult
    """
    machine = machine or MachineConfig()
    diagnostics = Diagnostics() if diagnostics is None else diagnostics
    source = _Head(text_or_lines)
    dialect = machine.input_dialect
    params = Parameters(dialect) if params is None else params
    dirs = tuple(str(d) for d in subprogram_dirs)
    interp = Interpreter(machine, diagnostics=diagnostics, params=params, user_mcode_dirs=dirs)
    validator = Validator(machine, diagnostics=diagnostics, stroke_min_um=stroke_min_um,
                          stroke_max_um=stroke_max_um)
    options = dict(filename=filename, dialect=dialect, diagnostics=diagnostics, params=params,
                   max_iterations=max_iterations, block_delete=block_delete,
                   subprogram_dirs=dirs, variant=machine.fanuc.variant)
    if keep or on_block is not None:
        stream, block_of = execute(source.lines, **options), None
    else:
        # Streaming with nothing asking for the blocks: most lines of a turning program are
        # interpreted without making a Block for them (execute_simple).
        stream, block_of = execute_simple(source.lines, **options)
    ops, blocks, n_blocks, n_moves, total = _check_stream(stream, block_of, interp, validator,
                                                          diagnostics, keep, on_block)
    stream.close()  # reports what the executor keeps to the end (lines never run)
    interp.finish()
    validator.finish()
    # A program for the other dialect always has errors here: only then is it looked at.
    looks, evidence = looks_like(source.head) if diagnostics.has_errors else (None, [])
    if looks is not None and looks != dialect:
        diagnostics.add("note", "N_DIALECT_HINT", hint_message(dialect, looks, evidence),
                        Span(filename, 1, 1, 2), source.head[0] if source.head else "",
                        first=True)
    job = ActuatorJob(program=filename, machine=machine.description,
                      dialect=machine.output_dialect, ops=tuple(JobOp.from_op(op) for op in ops),
                      estimated_time_s=total, stroke_um=(stroke_min_um, stroke_max_um))
    again = None
    if blocks is None and isinstance(text_or_lines, (str, list, tuple)):
        def again() -> list[InterpretedBlock]:
            return check_program(text_or_lines, filename=filename, machine=machine,
                                 stroke_min_um=stroke_min_um, stroke_max_um=stroke_max_um,
                                 max_iterations=max_iterations, block_delete=block_delete,
                                 keep=True, subprogram_dirs=dirs).blocks
    return CheckResult(filename, machine, diagnostics, blocks, job, ops=ops,
                       totals={"blocks": n_blocks, "moves": n_moves, "time_s": total},
                       again=again)


def _check_stream(stream, block_of, interp, validator, diagnostics, keep, on_block):
    """Interpret and validate every block of the executor's stream, in execution order.

    Returns ``(ops, blocks, n_blocks, n_moves, total_time_s)``; the totals are summed in
    execution order, as sum() over the kept moves would.
    """
    check = validator.check
    ops: list[ActuatorOp] = []
    blocks: list[InterpretedBlock] | None = [] if keep else None
    n_blocks = n_moves = 0
    total = 0
    step = interp.step  # Interpreter.run without its generator layer
    simple_move = interp.simple_move
    last_simple = None
    for item in stream:
        if type(item) is tuple:
            # A plain G0/G1 X Z F line (execute_simple): the interpreter's simple path, and of
            # the validator's rules only "no rapid under a profile" can apply to it.
            pc, m = item
            if interp.takes_simple_lines:
                g, x, z, f = m.group(1, 2, 3, 4)
                mv = simple_move(None if g is None else ("G0" if g == "0" else "G1"),
                                 None if x is None else float(x), None if z is None else float(z),
                                 None if f is None else float(f), pc + 1,
                                 validator.profile_block is None)
                if mv is not NOT_SIMPLE:
                    n_blocks += 1
                    if mv is not None:
                        total += mv[9]  # Move.time_s
                        n_moves += 1
                    last_simple = pc
                    continue
            block = block_of(pc)
        else:
            block = item
        last_simple = None
        ib = step(block)
        check(ib)
        n_blocks += 1
        moves = ib.moves
        if moves:
            for m in moves:
                total += m[9]  # Move.time_s
                kind = m[0]
                if kind != "dwell" and kind != "spindle":
                    n_moves += 1
        if ib.ops:
            ops.extend(ib.ops)
        if blocks is not None:
            blocks.append(ib)
        if on_block is not None:
            on_block(ib)
        if interp.ended:
            break
        if diagnostics.repeats > MAX_REPEATED_REPORTS:
            diagnostics.note("N_CHECK_STOPPED", f"the same problems came back more than "
                             f"{MAX_REPEATED_REPORTS} times (a loop or a subroutine that "
                             "repeats them): checking stopped here; each is reported once "
                             "above", ib.block.span, ib.block.text)
            break
    if last_simple is not None:
        # The end-of-program rules name the last block.
        validator.last = InterpretedBlock(block_of(last_simple), interp.state, (),
                                          position=interp.position)
    return ops, blocks, n_blocks, n_moves, total


class _Head:
    """The program's lines, keeping the first :data:`HINT_LINES` of them as they are read."""

    def __init__(self, text_or_lines) -> None:
        self.head: list[str] = []
        if isinstance(text_or_lines, str):
            self.head = text_or_lines.split("\n", HINT_LINES)[:HINT_LINES]
            self.lines = text_or_lines
        elif isinstance(text_or_lines, (list, tuple)):
            self.head = list(text_or_lines[:HINT_LINES])
            self.lines = text_or_lines
        else:
            self.lines = self._recording(iter(text_or_lines))

    def _recording(self, it):
        head = self.head
        for line in it:
            if len(head) < HINT_LINES:
                head.append(line)
            yield line
