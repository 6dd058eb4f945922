"""Executor: runs a program's control flow and yields the executable blocks, lazily.

:func:`execute` reads the program line by line (raw text is kept compactly so that loops,
subroutine calls and GOTOs can go back; parse results are cached by line text, never kept per
line), evaluates parameter assignments and expressions, follows LinuxCNC o-word control flow
(``sub/endsub/call/return``, ``if/elseif/else/endif``, ``while/endwhile``, ``do/while``,
``repeat/endrepeat``, ``break/continue``) and Fanuc subprograms and Custom Macro B (``M98 P L``,
``M99``, ``G65``, ``IF[..]GOTO``, ``IF[..]THEN``, ``GOTO``, ``WHILE[..]DO``/``END``, ``#3000``
alarms), and yields one :class:`~gcode_ext.blocks.Block` per executable line, in execution
order.  It is a generator: a block's expressions are evaluated only when the consumer asks for
it, after the consumer (the interpreter) has processed the previous block and possibly written
system parameters (``#5399``, ``#<_x>`` ...) into ``params``.

What is not yielded: blank and comment-only lines, ``%`` lines, o-word lines, Fanuc ``O`` lines
and macro statements, ``G65`` blocks.  ``M98``/``M99`` blocks are yielded only when they carry
other words, with the ``M98 P L``/``M99 P`` words removed.  A Fanuc word whose value is a
vacant variable is omitted, as on the control.  Blocks ending the program (``M2``, ``M30``) are
yielded, then execution stops.

Examples
--------
>>> from gcode_ext.errors import Diagnostics
>>> prog = '''#1 = 2
... o100 while [#1 GT 0]
...   G1 X#1
...   #1 = [#1 - 1]
... o100 endwhile
... M2'''
>>> d = Diagnostics()
>>> [(b.span.line, [(w.letter, w.value) for w in b.words], b.in_loop)
...  for b in execute(prog, filename="p.ngc", dialect="linuxcnc", diagnostics=d)]
[(3, [('G', 1.0), ('X', 2.0)], True), (3, [('G', 1.0), ('X', 1.0)], True), (6, [('M', 2.0)], False)]
>>> d.has_errors
False
"""

from __future__ import annotations

import os
import re
from array import array
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field

from gcode_ext.blocks import Block, Word, new_block
from gcode_ext.dialect import FANUC_ARGUMENT_PARAM, get_dialect
from gcode_ext.errors import Diagnostics
from gcode_ext.expressions import EvalError
from gcode_ext.parameters import ParameterError, Parameters, normalize_name
from gcode_ext.parser import LINUXCNC_MAX_LINE, READ_ERRORS, ParsedLine, get_parser
from gcode_ext.source import new_span

__all__ = ["execute", "execute_simple", "LineStore", "MAX_CALL_DEPTH"]

MAX_CALL_DEPTH = 50
_SUBST = r"#\s*<([^>]*)>|#\s*([0-9]+)"   # (DEBUG, ...) substitution; compiled by re's cache
_NUM = r"[-+]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)"
# A plain LinuxCNC line: [G0|G1] [X] [Z] [F] [(comment)] -- see execute_simple.
_SIMPLE = re.compile(r"[ \t]*(?:[gG]0*([01])(?![0-9.])[ \t]*)?(?:[xX](" + _NUM + r")[ \t]*)?"
                     r"(?:[zZ](" + _NUM + r")[ \t]*)?(?:[fF](" + _NUM + r")[ \t]*)?"
                     r"(?:\((?![ \t]*(?:msg|debug|print|abort)[ \t]*,)[^()]*\)[ \t]*)?",
                     re.IGNORECASE)


class LineStore:
    """Lines of a program read on demand from a string or any iterable of lines.

    Every line read is kept as UTF-8 bytes in one ``bytearray`` with an offset table (about
    the size of the file, no per-line Python objects), so control flow can jump back.

    Parameters
    ----------
    source : str or iterable of str
        The whole text, or lines (e.g. an open file).

    Examples
    --------
    >>> s = LineStore("G0 X1\\nG1 X2\\n")
    >>> s.get(1), s.get(0), s.get(2)
    ('G1 X2', 'G0 X1', None)
    """

    def __init__(self, source: str | Iterable[str]) -> None:
        self._iter = _str_lines(source) if isinstance(source, str) else iter(source)
        self._buf = bytearray()
        self._off = array("q", [0])
        self._done = False
        self._last_i = -1
        self._last = ""

    @property
    def count_read(self) -> int:
        """Number of lines read so far."""
        return len(self._off) - 1

    def get(self, i: int) -> str | None:
        """Line ``i`` (0-based) without its newline, or None past the end."""
        off = self._off
        if i == self._last_i:
            return self._last
        n = len(off) - 1
        if i < n:
            return self._buf[off[i]:off[i + 1]].decode("utf-8", "surrogateescape")
        line = None
        while n <= i and not self._done:
            try:
                line = next(self._iter)
            except StopIteration:
                self._done = True
                return None
            if line[-1:] == "\n":
                line = line[:-1]
            if line[-1:] == "\r":
                line = line[:-1]
            self._buf += line.encode("utf-8", "surrogateescape")
            off.append(len(self._buf))
            n += 1
        if n <= i:
            return None
        self._last_i, self._last = i, line
        return line


def _str_lines(text: str) -> Iterator[str]:
    start, n = 0, len(text)
    while start < n:
        end = text.find("\n", start)
        if end < 0:
            yield text[start:]
            return
        yield text[start:end]
        start = end + 1


@dataclass
class _Frame:
    kind: str            # 'sub' (LinuxCNC call), 'm98', 'g65'
    name: object
    return_pc: int
    call_pc: int
    start_pc: int
    loops_depth: int
    repeats_left: int = 0
    program: int | None = None
    goto_regions: list = field(default_factory=list)
    return_src: "_Source | None" = None     # the file to go back to (another for a file call)


@dataclass
class _Loop:
    kind: str            # 'while' 'do' 'repeat' (LinuxCNC), 'fwhile' 'fdo' (Fanuc)
    name: object
    start_pc: int
    frame_depth: int
    remaining: int = 0


class _Source:
    """One file of a run: its lines, and what was learnt about them (all by line index)."""

    def __init__(self, store: LineStore, file: str) -> None:
        self.store = store
        self.file = file
        self.subs: dict[object, tuple[int, int]] = {}
        self.programs: dict[int, int] = {}
        self.scanned_to = 0            # lines below this were scanned for sub/O definitions
        self.reported_syntax: set[int] = set()
        self.unrun_syntax: dict[int, tuple] = {}   # syntax errors of lines only scanned
        self.jump_cache: dict[tuple, int | None] = {}
        self.labels: dict[int, dict[int, list[int]]] = {}


class _SkippingParams:
    """The parameters as rs274ngc reads values on lines it skips: a named parameter not set
    reads 0 there (a sub's ``endsub [#<x>]`` returns a local it sets when it runs)."""

    def __init__(self, params: Parameters) -> None:
        self._params = params

    def named(self, name: str) -> float:
        try:
            return self._params.named(name)
        except ParameterError:
            return 0.0

    def __getattr__(self, attr):
        return getattr(self._params, attr)


class _Stop(Exception):
    """Execution cannot go on (iteration cap, alarm, abort, missing structure)."""


def execute(text_or_lines: str | Iterable[str], *, filename: str, dialect: str,
            diagnostics: Diagnostics, params: Parameters | None = None,
            max_iterations: int = 100_000, block_delete: bool = False,
            subprogram_dirs: Iterable[str | os.PathLike] = (),
            variant: str = "fanuc") -> Iterator[Block]:
    """Execute a program's control flow; yield its executable blocks in execution order.

    Parameters
    ----------
    text_or_lines : str or iterable of str
        The program text, or its lines (an open file streams).
    filename : str
        Name shown in spans and diagnostics.
    dialect : str
        ``'linuxcnc'`` or ``'fanuc'``.
    diagnostics : Diagnostics
        Receives every error, warning and note; execution carries on after an error whenever
        it sensibly can.
    params : Parameters, optional
        Parameter store shared with the interpreter (created if omitted).
    max_iterations : int
        Cap on loop iterations, backward GOTOs and subprogram repeats together; reaching it is
        an ``E_ITERATION_LIMIT`` error and ends execution.
    block_delete : bool
        The block-delete switch: when True, lines starting with ``/`` are skipped entirely
        (their assignments too).  When False they run and their blocks carry
        ``block_delete=True``.
    subprogram_dirs : iterable of path
        Folders searched, in order, for what the program calls but does not hold: a LinuxCNC
        ``o<name> call`` reads ``name.ngc`` (as from LinuxCNC's SUBROUTINE_PATH); a Fanuc
        ``M98 P2``/``G65 P2`` reads ``O0002.nc``, ``0002.nc`` or a file whose name starts with
        ``O0002`` (a program stored in the control).
    variant : str
        Fanuc dialect: ``'haas'`` adds M97 local subprograms (``M97 P<n> L<count>``).

    Returns
    -------
    iterator of Block
        Closing it (or running it to the end) reports, as warnings, the syntax errors of
        lines that were read but never executed (a subroutine nobody calls, a branch not
        taken): the CNC does not look at them either.
    """
    d = get_dialect(dialect)
    if params is None:
        params = Parameters(d.name)
    elif params.dialect != d.name:
        raise ValueError(f"params are for dialect {params.dialect!r}, program is {d.name!r}")
    run = _Run(LineStore(text_or_lines), filename, d.name, diagnostics, params, max_iterations,
               block_delete, tuple(str(p) for p in subprogram_dirs), variant)
    return run.blocks()


def execute_simple(text_or_lines: str | Iterable[str], **options):
    """:func:`execute`, except that a plain LinuxCNC line of G0/G1, X, Z and F words (in that
    order; a comment after them) comes out as ``(line_index, match)``, its words in
    ``match.group(1)`` (``'0'``/``'1'``/None), ``group(2)`` X, ``group(3)`` Z, ``group(4)`` F
    as text: most of a turning program, with no Block made for it.

    Returns
    -------
    iterator, callable
        The stream, and ``block_of(line_index)`` giving the :class:`Block` of such a line
        (call it before taking the next item).
    """
    d = get_dialect(options["dialect"])
    params = options.get("params") or Parameters(d.name)
    run = _Run(LineStore(text_or_lines), options["filename"], d.name, options["diagnostics"],
               params, options.get("max_iterations", 100_000), options.get("block_delete", False),
               tuple(str(p) for p in options.get("subprogram_dirs", ())),
               options.get("variant", "fanuc"))
    run.simple_lines = d.name == "linuxcnc"
    return run.blocks(), run.block_of


class _Run:
    def __init__(self, store, filename, dialect, diags, params, max_iterations, block_delete,
                 subprogram_dirs=(), variant="fanuc"):
        self.variant = variant
        self.src = self.main_src = _Source(store, filename)
        self.subprogram_dirs = subprogram_dirs
        self.loaded: dict[str, _Source | None] = {}
        self.dialect = dialect
        self.fanuc = dialect == "fanuc"
        self.diags = diags
        self.params = params
        self.max_iterations = max_iterations
        self.skip_block_delete = block_delete
        self.parser = get_parser(dialect)
        self.iterations = 0
        self.frames: list[_Frame] = []
        self.loops: list[_Loop] = []
        self.reported_runtime: set[tuple] = set()
        self.main_program: int | None = None
        self.main_start = 0
        self.percent_open = False
        self.seen_content = False
        self.ended = False
        self.main_goto_regions: list[tuple[int, int]] = []
        self.pending_stop = False
        self.stale_break = False      # rs274ngc's doing_break / doing_continue (see break_continue)
        self.stale_continue = False

    # ------------------------------------------------------------------ diagnostics
    def error(self, code, message, pc, col=1, end=None, severity="error"):
        src = self.src
        text = src.store.get(pc) or ""
        if end is None:
            end = max(col + 1, len(text) + 1)
        key = (src.file, pc, col, code)
        if key in self.reported_runtime:
            return
        self.reported_runtime.add(key)
        self.diags.add(severity, code, message, new_span(src.file, pc + 1, col, end), text)

    def parsed(self, pc: int, run: bool = False) -> ParsedLine | None:
        """Parse line ``pc`` of the present file (cached by text).

        A syntax error is reported once, as an error when the line runs (``run``); a line
        only scanned (looking for a sub, an END, a label) keeps it for :meth:`report_unrun`.
        """
        src = self.src
        raw = src.store.get(pc)
        if raw is None:
            return None
        pl = self.parser.parse(raw)
        if pl.error is not None and pc not in src.reported_syntax:
            if run or pl.error[0] in READ_ERRORS:  # rs274 refuses these as it reads them
                src.reported_syntax.add(pc)
                src.unrun_syntax.pop(pc, None)
                code, msg, col, end = pl.error
                self.diags.add("error", code, msg, new_span(src.file, pc + 1, col, end), raw)
            else:
                src.unrun_syntax.setdefault(pc, pl.error)
        return pl

    def report_unrun(self) -> None:
        """Syntax errors of lines read but never run: warnings (the CNC skips them too)."""
        for src in [self.main_src] + [s for s in self.loaded.values() if s is not None]:
            for pc in sorted(src.unrun_syntax):
                if pc in src.reported_syntax:
                    continue
                src.reported_syntax.add(pc)
                code, msg, col, end = src.unrun_syntax[pc]
                self.diags.add("warning", "W_SYNTAX_NOT_RUN", f"{msg} [{code}] -- this line "
                               "does not run in this program; the CNC would refuse it if it did",
                               new_span(src.file, pc + 1, col, end), src.store.get(pc) or "")
            src.unrun_syntax.clear()

    def count_iteration(self, pc: int) -> None:
        self.iterations += 1
        if self.iterations > self.max_iterations:
            self.error("E_ITERATION_LIMIT", f"Iteration limit of {self.max_iterations} loop "
                       "iterations, backward jumps and repeats reached: runaway loop? "
                       "(raise max_iterations if the program is right)", pc)
            raise _Stop

    # ------------------------------------------------------------------ main loop
    def blocks(self) -> Iterator[Block]:
        try:
            yield from self._blocks()
        finally:
            self.report_unrun()

    simple_lines = False   # execute_simple: plain G0/G1 X Z F lines come out as matches

    def block_of(self, pc: int) -> Block | None:
        """The Block of line ``pc`` of the present file (for a simple line just given out)."""
        raw = self.src.store.get(pc)
        return self.make_block(pc, self.parser.parse(raw), raw)

    def _blocks(self) -> Iterator[Block]:
        pc = 0
        src = self.src
        get = src.store.get
        parse = self.parser.parse
        simple = _SIMPLE.fullmatch if self.simple_lines else None
        try:
            while True:
                if self.src is not src:  # a call into, or a return from, another file
                    src = self.src
                    get = src.store.get
                raw = get(pc)
                if raw is None:
                    self.end_of_file(pc)
                    return
                if simple is not None:
                    m = simple(raw)
                    if m is not None and m.lastindex is not None and len(raw) <= LINUXCNC_MAX_LINE:
                        self.seen_content = True
                        yield pc, m
                        pc += 1
                        continue
                pl = parse(raw)
                if pl.error is not None:
                    self.parsed(pc, run=True)
                    pc += 1
                    continue
                kind = pl.kind
                if kind == "words":
                    if pl.block_delete and self.skip_block_delete:
                        pc += 1
                        continue
                    self.seen_content = True
                    block = self.make_block(pc, pl, raw)
                    if block is None:
                        pc += 1
                        continue
                    if self.fanuc:
                        new_pc = self.fanuc_flow(pc, block)
                        if new_pc is not None:
                            if self.yield_fanuc is not None:
                                yield self.yield_fanuc
                                if self.program_end(self.yield_fanuc, pc):
                                    return
                            if new_pc < 0:
                                return
                            pc = new_pc
                            continue
                    if block.words or block.messages:
                        yield block
                        if self.program_end(block, pc):
                            return
                    pc += 1
                elif kind == "blank" or kind == "error":
                    pc += 1
                elif kind == "oword":
                    self.seen_content = True
                    pc = self.oword(pc, pl)
                elif kind == "percent":
                    if self.src is not self.main_src:
                        self.end_of_program(pc, f"the '%' of {self.src.file}")
                        return
                    if not self.seen_content and not self.percent_open:
                        self.percent_open = True
                        pc += 1
                        continue
                    if not self.percent_open:
                        self.error("W_PERCENT", "'%' in the middle of a program that did not "
                                   "start with '%': ignored", pc, severity="warning")
                        pc += 1
                        continue
                    self.end_of_program(pc, "a closing '%'")
                    return
                else:
                    self.seen_content = True
                    pc = self.fanuc_statement(pc, pl)
                if pc is None:
                    return
        except _Stop:
            return

    # ------------------------------------------------------------------ blocks
    def make_block(self, pc: int, pl: ParsedLine, text: str) -> Block | None:
        file = self.src.file
        line = pc + 1
        frames = self.frames
        depth = len(frames)
        if depth:
            in_loop = bool(self.loops) or self.in_goto_loop(pc)
            program = frames[-1].program
        else:
            in_loop = bool(self.loops) or (bool(self.main_goto_regions) and self.in_goto_loop(pc))
            program = self.main_program
        if pl.const:
            line_span = new_span(file, line, 1, len(text) + 1)
            words = tuple([_tuple_new(Word, (letter, v, c, e, line_span))
                           for letter, v, c, e in pl.words])
            messages = tuple([(m[0], m[1], new_span(file, line, m[2], m[3]))
                              for m in pl.messages]) if pl.messages else ()
            return new_block(line_span, text, pl.line_number,
                             words, messages, pl.comments, pl.block_delete, self.dialect,
                             depth, in_loop, program)
        params = self.params
        words = []
        failed = False
        line_span = new_span(file, line, 1, len(text) + 1)
        if self.fanuc:
            # Fanuc macro statements run in order, left to right, before the words use them.
            for target, expr, col, end in pl.assigns:
                try:
                    v = expr if type(expr) is float else expr(params)
                    if not self.fanuc_assign(pc, target, v, col, end, pl):
                        return None
                except EvalError as exc:
                    self.error(exc.code, exc.message, pc, exc.column, exc.end_column)
                    failed = True
        created = self.named_targets(pl) if not self.fanuc and pl.assigns else None
        for letter, expr, col, end in pl.words:
            if type(expr) is float:
                v = expr
            else:
                if created:
                    self.create_named(created, col)
                try:
                    v = expr(params)
                except EvalError as exc:
                    self.error(exc.code, exc.message, pc, exc.column, exc.end_column)
                    failed = True
                    continue
                if v is None:
                    continue  # Fanuc: a vacant variable removes its word
            words.append(_tuple_new(Word, (letter, v, col, end, line_span)))
        if not self.fanuc and pl.assigns:
            # LinuxCNC: every value on the line is read first; assignments take effect after.
            pending = []
            for target, expr, col, end in pl.assigns:
                if created:
                    self.create_named(created, col + 1)
                try:
                    v = expr if type(expr) is float else expr(params)
                    if not isinstance(target, (str, float)):
                        target = target(params)
                    pending.append((target, v, col, end))
                except EvalError as exc:
                    self.error(exc.code, exc.message, pc, exc.column, exc.end_column)
                    failed = True
            for target, v, col, end in pending:
                try:
                    params.assign(target if isinstance(target, str) else target, v)
                except ParameterError as exc:
                    self.error(exc.code, exc.message, pc, col, end)
                    failed = True
        messages = []
        for kind, msg, col, end in pl.messages:
            if kind != "MSG":
                msg = self.substitute(msg, pc, col, end)
            messages.append((kind, msg, new_span(file, line, col, end)))
        if failed:
            return None
        block = new_block(line_span, text, pl.line_number,
                          tuple(words), tuple(messages), pl.comments, pl.block_delete,
                          self.dialect, depth, in_loop, program)
        for kind, msg, col, end in pl.messages:
            if kind == "ABORT":
                self.error("E_ABORT", f"Program aborted: {msg.strip()}", pc, col, end)
                self.pending_stop = True
        return block

    @staticmethod
    def named_targets(pl: ParsedLine) -> list | None:
        targets = [(col, t) for t, _, col, _ in pl.assigns if isinstance(t, str)]
        return targets or None

    def create_named(self, targets: list, column: int) -> None:
        """rs274ngc creates a named parameter (at 0) when it reads ``#<name> =``: values read
        further right on the line find it, with its value from before the line."""
        params = self.params
        for col, name in targets:
            if col < column and not params.exists(name):
                params[name] = 0.0

    def substitute(self, text: str, pc: int, col: int, end: int) -> str:
        params = self.params

        def repl(m):
            try:
                if m.group(1) is not None:
                    v = params.named(normalize_name(m.group(1)))
                else:
                    v = params.numbered(params.check_index(float(m.group(2))))
            except ParameterError as exc:
                self.error("W_MESSAGE_PARAM", f"{exc.message} (in a message)", pc, col, end,
                           severity="warning")
                return m.group(0)
            return "<vacant>" if v is None else f"{v:.6f}"
        return re.sub(_SUBST, repl, text)

    def program_end(self, block: Block, pc: int) -> bool:
        if self.pending_stop:
            return True
        for w in block.words:
            if w[0] == "M" and (w[1] == 2.0 or w[1] == 30.0):  # letter, value
                self.ended = True
                return True
        return False

    def in_goto_loop(self, pc: int) -> bool:
        regions = self.frames[-1].goto_regions if self.frames else self.main_goto_regions
        for lo, hi in regions:
            if lo <= pc <= hi:
                return True
        return False

    # ------------------------------------------------------------------ end of input
    def end_of_file(self, pc: int) -> None:
        last = max(0, pc - 1)
        if self.frames:
            f = self.frames[-1]
            what = f"o{_oname(f.name)} sub" if f.kind == "sub" else f"O{f.program:04d}"
            self.error("E_UNTERMINATED", f"File ended inside {what} called from line "
                       f"{f.call_pc + 1}: endsub/M99 missing", f.start_pc)
        for loop in self.loops:
            self.error("E_UNTERMINATED", "File ended inside a loop that started here: "
                       "its end is missing", loop.start_pc)
        if self.percent_open:
            self.error("W_NO_PERCENT", "File ended with no closing percent sign",
                       last, severity="warning")
        elif not self.ended:
            self.error("W_NO_PROGRAM_END", "File ended with no percent sign or program end "
                       "(M2/M30)", last, severity="warning")

    def end_of_program(self, pc: int, why: str) -> None:
        if self.frames:
            self.error("E_UNTERMINATED", f"Program ended by {why} inside a subprogram call",
                       pc)

    # ------------------------------------------------------------------ scanning
    def scan_definitions(self, want) -> int | None:
        """Scan forward (not executing) for a LinuxCNC sub or Fanuc O number ``want``."""
        pc = self.src.scanned_to
        while True:
            pl = self.parsed(pc)
            if pl is None:
                self.src.scanned_to = pc
                return None
            if pl.kind == "oword" and pl.o_kw == "sub":
                self.register_sub(pc, pl)
                if pl.o_name == want:
                    self.src.scanned_to = pc + 1
                    return pc
            elif pl.kind == "program":
                self.src.programs.setdefault(pl.program, pc)
                if pl.program == want:
                    self.src.scanned_to = pc + 1
                    return pc
            pc += 1

    def register_sub(self, pc: int, pl: ParsedLine) -> None:
        if pl.o_name not in self.src.subs:
            end = self.find_forward(pc, pl.o_name, ("endsub",), stop_kws=("sub",))
            self.src.subs[pl.o_name] = (pc, end if end is not None else -1)

    def find_forward(self, pc: int, name, kws: tuple, stop_kws: tuple = ()) -> int | None:
        """First line after ``pc`` with o-word ``name`` and a keyword in ``kws``."""
        key = (pc, name, kws)
        if key in self.src.jump_cache:
            return self.src.jump_cache[key]
        i = pc + 1
        result = None
        while True:
            pl = self.parsed(i)
            if pl is None:
                break
            if pl.kind == "oword" and pl.o_name == name:
                if pl.o_kw in kws:
                    result = i
                    break
                if pl.o_kw in stop_kws:
                    break
            i += 1
        self.src.jump_cache[key] = result
        return result

    # ------------------------------------------------------------------ LinuxCNC o-words
    def eval_arg(self, pc: int, pl: ParsedLine, i: int = 0) -> float | None:
        expr = pl.o_args[i]
        try:
            return expr if type(expr) is float else expr(self.params)
        except EvalError as exc:
            self.error(exc.code, exc.message, pc, exc.column, exc.end_column)
            return None

    def oword(self, pc: int, pl: ParsedLine) -> int:
        kw = pl.o_kw
        name = pl.o_name
        col, end = pl.o_cols
        if pl.block_delete and self.skip_block_delete:
            return pc + 1
        if kw == "sub":
            self.register_sub(pc, pl)
            start, stop = self.src.subs[name]
            if start != pc:
                self.error("E_DUPLICATE_SUB", f"Subroutine o{_oname(name)} already defined "
                           f"on line {start + 1}", pc, col, end)
                stop = self.find_forward(pc, name, ("endsub",), stop_kws=("sub",))
            if stop is None or stop < 0:
                self.error("E_UNTERMINATED", f"o{_oname(name)} sub has no matching "
                           f"o{_oname(name)} endsub", pc, col, end)
                raise _Stop
            self.read_own_values(pc, stop, name)
            return stop + 1
        if kw in ("endsub", "return"):
            # "return" may carry any o-number (typically that of the enclosing if); it leaves
            # the innermost subroutine, as in rs274ngc.
            f = self.frames[-1] if self.frames else None
            if f is None:
                self.error("E_OWORD_MISMATCH", f"o{_oname(name)} {kw} outside of a "
                           "subroutine", pc, col, end)
                return pc + 1
            if kw == "endsub" and f.name != name:
                self.error("E_OWORD_MISMATCH", f"o{_oname(name)} endsub while executing "
                           f"o{_oname(f.name)} sub", pc, col, end)
                return pc + 1
            if pl.o_args:
                v = self.eval_arg(pc, pl)
                if v is not None:
                    self.params["_value"] = v
                    self.params["_value_returned"] = 1.0
            return self.return_from(f)
        if kw == "call":
            return self.call_sub(pc, pl)
        if kw == "if":
            return self.if_chain(pc, pl)
        if kw in ("elseif", "else"):
            # Flowing into another branch: the branch before it was taken.  rs274ngc still
            # reads the elseif's condition, and reports what is wrong with it.
            if kw == "elseif" and pl.o_args:
                self.eval_arg(pc, pl)
            target = self.find_forward(pc, name, ("endif",))
            if target is None:
                self.error("E_UNTERMINATED", f"o{_oname(name)} {kw} without o{_oname(name)} "
                           "endif", pc, col, end)
                return pc + 1
            return target + 1
        if kw == "endif":
            return pc + 1
        if kw == "while":
            top = self.loops[-1] if self.loops else None
            if top is not None and top.kind == "do" and top.name == name:
                v = self.eval_arg(pc, pl)
                if v and not self.stale_break:
                    self.count_iteration(pc)
                    return top.start_pc + 1
                self.stale_break = False
                self.loops.pop()
                return pc + 1
            v = self.eval_arg(pc, pl)
            on_top = top is not None and top.kind == "while" and top.start_pc == pc
            if v:
                if not on_top:
                    self.loops.append(_Loop("while", name, pc, len(self.frames)))
                return pc + 1
            if on_top:
                self.loops.pop()
            target = self.find_forward(pc, name, ("endwhile",))
            if target is None:
                self.error("E_UNTERMINATED", f"o{_oname(name)} while without "
                           f"o{_oname(name)} endwhile", pc, col, end)
                raise _Stop
            if self.find_forward(pc, name, ("break",), stop_kws=("endwhile",)) is not None:
                # rs274ngc skips to the endwhile line by line and acts on the loop's own
                # o-words: a break on the way leaves its flag set (see break_continue).
                self.stale_break = True
            return target + 1
        if kw == "endwhile":
            top = self.loops[-1] if self.loops else None
            if top is None or top.kind != "while" or top.name != name:
                self.error("E_OWORD_MISMATCH", f"o{_oname(name)} endwhile without "
                           f"o{_oname(name)} while", pc, col, end)
                return pc + 1
            self.count_iteration(pc)
            return top.start_pc
        if kw == "do":
            self.loops.append(_Loop("do", name, pc, len(self.frames)))
            return pc + 1
        if kw == "repeat":
            v = self.eval_arg(pc, pl)
            count = int(round(v)) if v is not None else 0
            if count > 0:
                self.loops.append(_Loop("repeat", name, pc, len(self.frames), count))
                return pc + 1
            target = self.find_forward(pc, name, ("endrepeat",))
            if target is None:
                self.error("E_UNTERMINATED", f"o{_oname(name)} repeat without "
                           f"o{_oname(name)} endrepeat", pc, col, end)
                raise _Stop
            return target + 1
        if kw == "endrepeat":
            top = self.loops[-1] if self.loops else None
            if top is None or top.kind != "repeat" or top.name != name:
                self.error("E_OWORD_MISMATCH", f"o{_oname(name)} endrepeat without "
                           f"o{_oname(name)} repeat", pc, col, end)
                return pc + 1
            top.remaining -= 1
            if top.remaining > 0:
                self.count_iteration(pc)
                return top.start_pc + 1
            self.loops.pop()
            return pc + 1
        if kw in ("break", "continue"):
            return self.break_continue(pc, pl, kw)
        self.error("E_UNKNOWN_OWORD", f"Unknown control command in o word: {kw}", pc, col, end)
        return pc + 1

    def read_own_values(self, first: int, last: int, name) -> None:
        """rs274ngc skips a construct line by line, and reads the values of the o-word lines
        of the construct's own name on the way (a sub's ``return [..]`` and ``endsub [..]``
        when it is defined, a do-while's condition after a break): their errors are reported
        though nothing runs."""
        params = _SkippingParams(self.params)
        for i in range(first + 1, last + 1):
            pl = self.parsed(i)
            if pl is None or pl.kind != "oword" or pl.o_name != name:
                continue
            for expr in pl.o_args:
                try:
                    if type(expr) is not float:
                        expr(params)
                except EvalError as exc:
                    self.error(exc.code, exc.message, i, exc.column, exc.end_column)

    def if_chain(self, pc: int, pl: ParsedLine) -> int:
        name = pl.o_name
        at, cur = pc, pl
        while True:
            if cur.o_kw == "else":
                return at + 1
            v = self.eval_arg(at, cur)
            if v:
                return at + 1
            nxt = self.find_forward(at, name, ("elseif", "else", "endif"))
            if nxt is None:
                self.error("E_UNTERMINATED", f"o{_oname(name)} if without o{_oname(name)} "
                           "endif", pc, *pl.o_cols)
                return pc + 1
            at, cur = nxt, self.parsed(nxt)
            if cur.o_kw == "endif":
                return at + 1

    def break_continue(self, pc: int, pl: ParsedLine, kw: str) -> int:
        name = pl.o_name
        for i in range(len(self.loops) - 1, -1, -1):
            loop = self.loops[i]
            if loop.name == name and loop.frame_depth == len(self.frames):
                break
        else:
            self.error("E_OWORD_MISMATCH", f"o{_oname(name)} {kw} outside of an "
                       f"o{_oname(name)} loop", pc, *pl.o_cols)
            return pc + 1
        if loop.kind == "repeat":
            self.error("E_OWORD_MISMATCH", f"o{_oname(name)} {kw}: no matching while/do label "
                       "(a repeat loop has no break or continue in LinuxCNC)", pc, *pl.o_cols)
            return pc + 1
        del self.loops[i + 1:]
        closing = {"while": ("endwhile",), "do": ("while",)}[loop.kind]
        target = self.find_forward(pc, name, closing)
        if target is None:
            self.error("E_UNTERMINATED", f"o{_oname(name)} {loop.kind} has no end", pc,
                       *pl.o_cols)
            raise _Stop
        # rs274ngc 2.9 keeps two flags past their loop, and LinuxCNC runs programs so: a break
        # out of a while stops the next do-while from looping back once; a continue in a do
        # makes the next break out of a while a continue.
        if kw == "break" and loop.kind == "while" and self.stale_continue:
            self.stale_continue = False
            kw = "continue"
        if kw == "break":
            self.loops.pop()
            self.stale_break = loop.kind == "while"
            if loop.kind == "do":
                self.read_own_values(target - 1, target, name)   # the while's condition
            return target + 1
        if loop.kind == "while":
            self.count_iteration(pc)
            return loop.start_pc
        self.stale_continue = True
        return target  # do: evaluate its closing while

    def call_sub(self, pc: int, pl: ParsedLine) -> int:
        name = pl.o_name
        col, end = pl.o_cols
        entry = self.src.subs.get(name)
        if entry is None:
            start = self.scan_definitions(name)
            entry = self.src.subs.get(name) if start is not None else None
        callee = self.src
        if entry is None and isinstance(name, str):
            callee, entry = self.external_sub(pc, name, col, end)
            if callee is None:
                return pc + 1
        if entry is None:
            self.error("E_UNKNOWN_SUB", f"Subroutine o{name} is not defined in this file",
                       pc, col, end)
            return pc + 1
        start, stop = entry
        if stop < 0:
            self.error("E_UNTERMINATED", f"o{_oname(name)} sub has no matching endsub", pc,
                       col, end)
            return pc + 1
        if len(pl.o_args) > 30:
            self.error("E_TOO_MANY_ARGS", "At most 30 arguments can be passed to a subroutine",
                       pc, col, end)
            return pc + 1
        args = {}
        for i in range(len(pl.o_args)):
            v = self.eval_arg(pc, pl, i)
            if v is None:
                return pc + 1
            args[i + 1] = v
        if len(self.frames) >= MAX_CALL_DEPTH:
            self.error("E_CALL_DEPTH", f"Too many nested subroutine calls (more than "
                       f"{MAX_CALL_DEPTH}): runaway recursion?", pc, col, end)
            raise _Stop
        self.params["_value_returned"] = 0.0
        self.params.push_frame(args)
        self.frames.append(_Frame("sub", name, pc + 1, pc, start, len(self.loops),
                                  return_src=self.src))
        self.src = callee
        return start + 1

    def return_from(self, f: _Frame) -> int:
        self.frames.pop()
        del self.loops[f.loops_depth:]
        self.params.pop_frame()
        self.src = f.return_src
        return f.return_pc

    # ------------------------------------------------------------------ other files
    def external_sub(self, pc: int, name: str, col: int, end: int):
        """``(source, (start, stop))`` of ``o<name> sub`` in ``name.ngc``, or ``(None, None)``
        after reporting why not."""
        path = self.find_file([f"{name}.ngc"])
        if path is None:
            self.error("E_EXTERNAL_SUB", f"Unable to find o<{name}> sub: not in this file, and "
                       + self.not_found(f"{name}.ngc"), pc, col, end)
            return None, None
        src = self.load(pc, path, col, end)
        if src is None:
            return None, None
        entry = src.subs.get(name)
        if entry is None and self.scan_in(src, name) is not None:
            entry = src.subs.get(name)
        if entry is None:
            self.error("E_EXTERNAL_SUB", f"{path} holds no o<{name}> sub", pc, col, end)
            return None, None
        return src, entry

    def scan_in(self, src: "_Source", want) -> int | None:
        """:meth:`scan_definitions` in another file."""
        caller, self.src = self.src, src
        try:
            return self.scan_definitions(want)
        finally:
            self.src = caller

    def not_found(self, what: str) -> str:
        if not self.subprogram_dirs:
            return f"no subprogram folder was given to look for {what} in (--subprograms DIR)"
        return f"no {what} in {', '.join(self.subprogram_dirs)}"

    def find_file(self, names: list[str], prefix: str | None = None) -> str | None:
        """First file of ``names`` (case-insensitive), or starting with ``prefix``, in the
        subprogram folders."""
        wanted = [n.lower() for n in names]
        for d in self.subprogram_dirs:
            try:
                entries = sorted(os.listdir(d))
            except OSError:
                continue
            for want in wanted:
                for e in entries:
                    if e.lower() == want and os.path.isfile(os.path.join(d, e)):
                        return os.path.join(d, e)
            if prefix:
                for e in entries:
                    if e.lower().startswith(prefix.lower()) and os.path.isfile(os.path.join(d, e)):
                        return os.path.join(d, e)
        return None

    def load(self, pc: int, path: str, col: int, end: int) -> "_Source | None":
        if path not in self.loaded:
            try:
                with open(path, encoding="utf-8", errors="replace") as fh:
                    text = fh.read()
            except OSError as exc:
                self.error("E_SUBPROGRAM_FILE", f"cannot read {path}: {exc.strerror}", pc, col,
                           end)
                return None
            self.loaded[path] = _Source(LineStore(text), path)
        return self.loaded[path]

    # ------------------------------------------------------------------ Fanuc
    yield_fanuc: Block | None = None

    def fanuc_assign(self, pc, target, v, col, end, pl) -> bool:
        """Assign a Fanuc variable; False when the line must not go on (alarm)."""
        if not isinstance(target, (float, str)):
            target = target(self.params)
            if target is None:
                target = 0.0
        try:
            index = self.params.check_index(target)
        except ParameterError as exc:
            self.error(exc.code, exc.message, pc, col, end)
            return True
        if index == 3000:
            text = " ".join(pl.comments).strip() or "(no message)"
            num = int(v or 0)
            self.error("E_ALARM", f"Macro alarm {3000 + num}: {text} (#3000={num})", pc, col,
                       end)
            raise _Stop
        if index == 3006:
            text = " ".join(pl.comments).strip()
            self.error("N_MESSAGE_STOP", f"Message stop (#3006): {text}", pc, col, end,
                       severity="note")
            return True
        try:
            self.params.assign(index, v)
        except ParameterError as exc:
            self.error(exc.code, exc.message, pc, col, end)
        return True

    def fanuc_flow(self, pc: int, block: Block) -> int | None:
        """Handle M98/M99/G65 in a Fanuc block; return the next pc, or None if none of them."""
        self.yield_fanuc = None
        has98 = has99 = has65 = False
        for w in block.words:
            if w.letter == "M":
                if w.value == 98.0:
                    has98 = True
                elif w.value == 99.0:
                    has99 = True
                elif w.value == 97.0 and self.variant == "haas":
                    return self.haas_m97(pc, block, w)
            elif w.letter == "G" and w.value == 65.0:
                has65 = True
            elif w.letter == "G" and w.value in (66.0, 66.1, 67.0):
                self.error("E_UNSUPPORTED", "Modal macro calls (G66/G66.1/G67) are not "
                           "supported", pc, w.span.column, w.span.end_column)
        if not (has98 or has99 or has65):
            return None
        if has65:
            return self.fanuc_g65(pc, block)
        p_word = block.word("P")
        if has98:
            rest = tuple(w for w in block.words if not (w.letter == "M" and w.value == 98.0)
                         and w.letter not in "PL")
            self.yield_fanuc = _replace_words(block, rest) if rest else None
            if p_word is None:
                self.error("E_MISSING_WORD", "M98 needs P<program number>", pc)
                return pc + 1
            p = int(round(p_word.value))
            l_val = block.get("L")
            if p > 9999 and l_val is None:
                count, prog = divmod(p, 10000)
            else:
                count, prog = (int(round(l_val)) if l_val is not None else 1), p
            if count <= 0:
                return pc + 1
            return self.enter_program(pc, prog, "m98", count, {}, p_word.span)
        # M99
        rest = tuple(w for w in block.words if not (w.letter == "M" and w.value == 99.0)
                     and w.letter != "P")
        self.yield_fanuc = _replace_words(block, rest) if rest else None
        if not self.frames:
            if p_word is not None:
                return self.goto(pc, p_word.value, p_word.span.column, p_word.span.end_column)
            self.error("N_M99_MAIN", "M99 in the main program repeats it endlessly on the "
                       "control; it was checked once", pc, severity="note")
            self.ended = True
            if self.yield_fanuc is None:
                self.yield_fanuc = _replace_words(block, ())
            return -1
        f = self.frames[-1]
        if f.kind in ("m98", "m97") and f.repeats_left > 1:
            f.repeats_left -= 1
            self.count_iteration(pc)
            return f.start_pc + 1
        self.return_from(f)
        if p_word is not None:
            return self.goto(f.return_pc - 1, p_word.value, p_word.span.column,
                             p_word.span.end_column)
        return f.return_pc

    def haas_m97(self, pc: int, block: Block, m_word) -> int:
        """Haas ``M97 P<n> [L<count>]``: run from ``N<n>`` of this program to its M99, then
        come back (a local subprogram)."""
        rest = tuple(w for w in block.words if w is not m_word and w.letter not in "PL")
        self.yield_fanuc = _replace_words(block, rest) if rest else None
        p_word = block.word("P")
        if p_word is None:
            self.error("E_MISSING_WORD", "M97 needs P<sequence number>", pc)
            return pc + 1
        l_val = block.get("L")
        count = int(round(l_val)) if l_val is not None else 1
        if count <= 0:
            return pc + 1
        target = self.label_line(pc, round(p_word.value))
        if target is None:
            self.error("E_UNKNOWN_LABEL", f"Sequence number N{round(p_word.value)} not found in "
                       "this program (M97 target)", pc, p_word.span.column,
                       p_word.span.end_column)
            return pc + 1
        if len(self.frames) >= MAX_CALL_DEPTH:
            self.error("E_CALL_DEPTH", f"Too many nested subprogram calls (more than "
                       f"{MAX_CALL_DEPTH}): runaway recursion?", pc, p_word.span.column,
                       p_word.span.end_column)
            raise _Stop
        self.params.push_frame({}, share_locals=True)
        program = self.frames[-1].program if self.frames else self.main_program
        self.frames.append(_Frame("m97", round(p_word.value), pc + 1, pc, target - 1,
                                  len(self.loops), count, program, return_src=self.src))
        return target

    def fanuc_g65(self, pc: int, block: Block) -> int:
        p_word = block.word("P")
        if p_word is None:
            self.error("E_MISSING_WORD", "G65 needs P<program number>", pc)
            return pc + 1
        args = {}
        for w in block.words:
            if w.letter in ("G", "P", "L", "N", "O"):
                continue
            index = FANUC_ARGUMENT_PARAM.get(w.letter)
            if index is None:
                self.error("E_BAD_ARGUMENT", f"Letter {w.letter} cannot pass a G65 argument",
                           pc, w.span.column, w.span.end_column)
                continue
            args[index] = w.value
        l_val = block.get("L")
        count = int(round(l_val)) if l_val is not None else 1
        if count <= 0:
            return pc + 1
        return self.enter_program(pc, int(round(p_word.value)), "g65", count, args,
                                  p_word.span)

    def enter_program(self, pc, prog, kind, count, args, span) -> int:
        start = self.src.programs.get(prog)
        if start is None:
            start = self.scan_definitions(prog)
        callee = self.src
        if start is None:
            callee, start = self.external_program(pc, prog, span)
            if callee is None:
                return pc + 1
        if len(self.frames) >= MAX_CALL_DEPTH:
            self.error("E_CALL_DEPTH", f"Too many nested subprogram calls (more than "
                       f"{MAX_CALL_DEPTH}): runaway recursion?", pc, span.column,
                       span.end_column)
            raise _Stop
        self.params.push_frame(args, share_locals=(kind == "m98"))
        self.frames.append(_Frame(kind, prog, pc + 1, pc, start, len(self.loops), count, prog,
                                  return_src=self.src))
        self.src = callee
        return start + 1

    def external_program(self, pc: int, prog: int, span):
        """``(source, start)`` of program ``prog`` stored as a file (``O0002.nc``, ``0002.nc``,
        ``O0002...``), start the line before its first block; ``(None, None)`` if absent."""
        name = f"O{prog:04d}"
        path = self.find_file([f"{name}.nc", f"{prog:04d}.nc"], prefix=name)
        if path is None:
            self.error("E_UNKNOWN_PROGRAM", f"Program {name} not found: not in this file, and "
                       + self.not_found(f"{name}.nc, {prog:04d}.nc or {name}*"), pc,
                       span.column, span.end_column)
            return None, None
        src = self.load(pc, path, span.column, span.end_column)
        if src is None:
            return None, None
        start = src.programs.get(prog)
        if start is None:
            start = self.scan_in(src, prog)
        if start is None:
            start = -1  # a file of the program's blocks only, without its O line
            while True:
                raw = src.store.get(start + 1)
                if raw is None or raw.strip() not in ("%", ""):
                    break
                start += 1
        return src, start

    def fanuc_statement(self, pc: int, pl: ParsedLine) -> int | None:
        if pl.block_delete and self.skip_block_delete:
            return pc + 1
        kind = pl.kind
        col, end = pl.o_cols
        if kind == "program":
            self.src.programs.setdefault(pl.program, pc)
            if self.main_program is None and not self.frames:
                self.main_program = pl.program
                self.main_start = pc
                return pc + 1
            if self.frames:
                self.error("E_UNTERMINATED", f"O{self.frames[-1].program:04d} ran into "
                           f"O{pl.program:04d} without M99", pc, col, end)
                raise _Stop
            self.error("W_NO_PROGRAM_END", f"The main program ran into O{pl.program:04d} "
                       "without M30/M02", pc, col, end, severity="warning")
            self.ended = True
            return None
        if kind == "if_goto" or kind == "if_then":
            try:
                c = self.value(pl.cond)
            except EvalError as exc:
                self.error(exc.code, exc.message, pc, exc.column, exc.end_column)
                return pc + 1
            if not c:
                return pc + 1
            if kind == "if_then":
                target, expr, acol, aend = pl.assigns[0]
                try:
                    v = self.value(expr)
                except EvalError as exc:
                    self.error(exc.code, exc.message, pc, exc.column, exc.end_column)
                    return pc + 1
                self.fanuc_assign(pc, target, v, acol, aend, pl)
                return pc + 1
        if kind in ("if_goto", "goto"):
            try:
                label = self.value(pl.label)
            except EvalError as exc:
                self.error(exc.code, exc.message, pc, exc.column, exc.end_column)
                return pc + 1
            return self.goto(pc, label, col, end)
        if kind == "while":
            top = self.loops[-1] if self.loops else None
            on_top = top is not None and top.kind == "fwhile" and top.start_pc == pc
            try:
                c = self.value(pl.cond)
            except EvalError as exc:
                self.error(exc.code, exc.message, pc, exc.column, exc.end_column)
                c = 0.0
            if c:
                if not on_top:
                    self.loops.append(_Loop("fwhile", pl.loop_id, pc, len(self.frames)))
                return pc + 1
            if on_top:
                self.loops.pop()
            target = self.find_end(pc, pl.loop_id)
            if target is None:
                self.error("E_UNTERMINATED", f"WHILE ... DO{pl.loop_id} without "
                           f"END{pl.loop_id}", pc, col, end)
                raise _Stop
            return target + 1
        if kind == "do":
            top = self.loops[-1] if self.loops else None
            if not (top is not None and top.kind == "fdo" and top.start_pc == pc):
                self.loops.append(_Loop("fdo", pl.loop_id, pc, len(self.frames)))
            return pc + 1
        if kind == "end":
            top = self.loops[-1] if self.loops else None
            if top is None or top.name != pl.loop_id or top.frame_depth != len(self.frames):
                self.error("E_OWORD_MISMATCH", f"END{pl.loop_id} without a matching "
                           f"DO{pl.loop_id}", pc, col, end)
                return pc + 1
            self.count_iteration(pc)
            return top.start_pc
        return pc + 1

    def value(self, expr):
        v = expr if type(expr) is float else expr(self.params)
        return 0.0 if v is None else v

    def find_end(self, pc: int, loop_id: int) -> int | None:
        key = (pc, "END", loop_id)
        if key in self.src.jump_cache:
            return self.src.jump_cache[key]
        i, depth, result = pc + 1, 0, None
        while True:
            pl = self.parsed(i)
            if pl is None or pl.kind == "program":
                break
            if pl.kind in ("while", "do") and pl.loop_id == loop_id:
                depth += 1
            elif pl.kind == "end" and pl.loop_id == loop_id:
                if depth == 0:
                    result = i
                    break
                depth -= 1
            i += 1
        self.src.jump_cache[key] = result
        return result

    def program_bounds(self) -> int:
        for f in reversed(self.frames):
            if f.kind != "m97":   # a Haas local subprogram is part of its program
                return f.start_pc
        return self.main_start

    def label_line(self, pc: int, n: int) -> int | None:
        """Line of ``N<n>`` in the present program (the first after ``pc``, else the first)."""
        start = self.program_bounds()
        table = self.src.labels.get(start)
        if table is None:
            table = self.src.labels[start] = {}
            i = start
            while True:
                pl = self.parsed(i)
                if pl is None or (pl.kind == "program" and i != start) or pl.kind == "percent" \
                        and i != start:
                    break
                if pl.line_number is not None:
                    table.setdefault(int(pl.line_number), []).append(i)
                i += 1
        targets = table.get(n)
        if not targets:
            return None
        forward = [t for t in targets if t > pc]
        return forward[0] if forward else targets[0]

    def goto(self, pc: int, label: float, col: int, end: int) -> int:
        n = int(round(label))
        target = self.label_line(pc, n)
        if target is None:
            self.error("E_UNKNOWN_LABEL", f"Sequence number N{n} not found in this program "
                       "(GOTO target)", pc, col, end)
            return pc + 1
        if target <= pc:
            self.count_iteration(pc)
            regions = self.frames[-1].goto_regions if self.frames else self.main_goto_regions
            if (target, pc) not in regions:
                regions.append((target, pc))
        return target


_tuple_new = tuple.__new__


def _oname(name) -> str:
    return f"<{name}>" if isinstance(name, str) else str(name)


def _replace_words(block: Block, words: tuple) -> Block:
    return new_block(block.span, block.text, block.line_number, words, block.messages,
                     block.comments, block.block_delete, block.dialect, block.call_depth,
                     block.in_loop, block.program_number)
