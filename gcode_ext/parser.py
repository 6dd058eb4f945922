"""Line parser: one source line -> :class:`ParsedLine` (position-independent, cacheable).

Each line is read like LinuxCNC reads it: blanks outside comments are dropped and letters
outside comments are folded to lower case (``G 0 1 X 1 0.5`` is ``G01 X10.5``), keeping a map to
the original columns for diagnostics.  The result is parsed by the Lark grammar
``grammar/rs274.lark`` (LALR, contextual lexer; :mod:`gcode_ext.line_grammar`, loaded only when
a line needs it) and turned into a :class:`ParsedLine` whose expressions are compiled closures
(:mod:`gcode_ext.expressions`).

Two accelerations keep the per-line cost low, both provably equal to the grammar's result:

* a *fast path*: a line made only of plain words (``[/] [N..] (letter signed-number)*``, no
  comment, parameter, bracket or o-word) is recognised by one regular expression, which accepts
  exactly the subset of the grammar's language for which the grammar yields a list of constant
  words (tested against the grammar on many generated lines);
* a *cache* of parsed lines keyed by the raw text (programs repeat lines), bounded in size.

Examples
--------
>>> p = LineParser("linuxcnc")
>>> pl = p.parse("N10 G 0 1 X 1 0.5 (rough)")
>>> pl.kind, pl.line_number, [(w[0], w[1]) for w in pl.words], pl.comments
('words', 10.0, [('G', 1.0), ('X', 10.5)], ('rough',))
>>> p.parse("o100 if [#1 GT 2]").o_kw
'if'
>>> err = p.parse("G1 X[1 + ]").error
>>> err[0], err[2]
('E_MISSING_VALUE', 10)
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass

from gcode_ext.dialect import get_dialect

__all__ = ["ParsedLine", "LineParser", "compact", "get_parser", "GRAMMAR_PATH", "fast_parse",
           "mask_numbers", "LINUXCNC_MAX_LINE", "READ_ERRORS"]

# Longest line LinuxCNC 2.9's rs274 reads (measured: 253 characters are "Command too long").
LINUXCNC_MAX_LINE = 252
# Errors rs274ngc finds when it reads a line, before it knows whether the line runs (a line
# of a subroutine nobody calls, of a branch not taken): reported as errors wherever they are.
READ_ERRORS = frozenset({"E_LINE_TOO_LONG", "E_UNCLOSED_COMMENT", "E_NESTED_COMMENT"})

GRAMMAR_PATH = os.path.join(os.path.dirname(__file__), "grammar", "rs274.lark")

# ---------------------------------------------------------------------------------- fast path
_NUM = r"(?:[0-9]+\.?[0-9]*|\.[0-9]+)"
_FAST_LINE = re.compile(
    r"[ \t]*(/)?[ \t]*(?:[nN][ \t]*(" + _NUM + r")[ \t]*)?"
    r"((?:(?:[a-mp-zA-MP-Z][ \t]*[-+]?" + _NUM + r"|\([^()]*\))[ \t]*)*(?:;.*)?)\r?\n?")
_FAST_WORD = re.compile(r"([a-mp-zA-MP-Z])[ \t]*([-+]?" + _NUM + r")|\(([^()]*)\)|;(.*)")
_FAST_TOKENS = re.compile(r"([a-mp-zA-MP-Z])([ \t]*)([-+]?" + _NUM + r")([ \t]*)")
_MESSAGE = re.compile(r"[ \t]*(msg|debug|print|abort),", re.IGNORECASE)
_UPPER = {c: c.upper() for c in "abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ"}
# Digits outside comments and <names> are always part of a NUMBER token, so replacing each
# number by "0" gives a template with the same parse tree shape: parse it once, reuse it.
_MASK = re.compile(r"\([^)]*\)|;.*|<[^>]*>|([0-9]+\.?[0-9]*|\.[0-9]+)")
_LOWER = str.maketrans("ABCDEFGHIJKLMNOPQRSTUVWXYZ", "abcdefghijklmnopqrstuvwxyz")



@dataclass(slots=True)
class ParsedLine:
    """One parsed line; columns are 1-based in the original text, end exclusive.

    Attributes
    ----------
    kind : str
        ``blank words oword percent program if_goto if_then goto while do end error``.
    words : tuple
        ``(LETTER, expr, column, end_column)``; ``expr`` a float or a closure.
    assigns : tuple
        ``(target, expr, column, end_column)``; target an ``int`` (``#n``), a ``str`` (named,
        normalized) or a closure returning the parameter number (``#[...]``).
    messages : tuple
        ``(KIND, text, column, end_column)``, KIND in ``MSG DEBUG PRINT ABORT``.
    const : bool
        Only constant words: the block can be built without evaluating anything.
    o_name, o_kw, o_args :
        LinuxCNC o-word: name (int or normalized str), keyword, bracketed arguments.
    cond, label, loop_id, program :
        Fanuc ``IF[cond]``/``WHILE[cond]``, ``GOTO label``, ``DOn``/``ENDn`` id, ``O`` number.
    error : tuple or None
        ``(code, message, column, end_column)`` of a syntax error.
    """

    kind: str
    block_delete: bool = False
    line_number: float | None = None
    words: tuple = ()
    assigns: tuple = ()
    comments: tuple = ()
    messages: tuple = ()
    const: bool = True
    o_name: int | str | None = None
    o_kw: str | None = None
    o_args: tuple = ()
    o_cols: tuple = (1, 1)
    cond: object = None
    label: object = None
    loop_id: int = 0
    program: int | None = None
    error: tuple | None = None


def fast_parse(line: str, dialect: str = "linuxcnc") -> ParsedLine | None:
    """Parse a plain-word line with one regular expression, or return None (use the grammar).

    Examples
    --------
    >>> [(w[0], w[1], w[2], w[3]) for w in fast_parse("G1 X-1.5").words]
    [('G', 1.0, 1, 3), ('X', -1.5, 4, 9)]
    >>> fast_parse("G1 X#1") is None
    True
    >>> fast_parse("G1 X1 (MSG, hi) (note)").messages[0][:2], fast_parse("G1 (note)").comments
    (('MSG', ' hi'), ('note',))
    """
    m = _FAST_LINE.fullmatch(line)
    if m is None:
        return None
    n = m.group(2)
    base = m.start(3) + 1
    body = m.group(3)
    if "(" not in body and ";" not in body:
        # The body is words and blanks only (the line matched): their columns follow from
        # the lengths of the pieces, without a match object per word.
        words = []
        pos = base
        for letter, blanks, number, tail in _FAST_TOKENS.findall(body):
            end = pos + 1 + len(blanks) + len(number)
            words.append((_UPPER[letter], float(number), pos, end))
            pos = end + len(tail)
        words = tuple(words)
        if not words and n is None:
            return ParsedLine("blank", m.group(1) is not None)
        return ParsedLine("words", m.group(1) is not None, None if n is None else float(n),
                          words)
    words, comments, messages = [], [], []
    for w in _FAST_WORD.finditer(body):
        if w[1] is not None:
            words.append((_UPPER[w[1]], float(w[2]), base + w.start(), base + w.end()))
        elif w[3] is not None:
            text = w[3]
            msg = _MESSAGE.match(text) if dialect == "linuxcnc" else None
            if msg:
                messages.append((msg.group(1).upper(), text[msg.end():], base + w.start(),
                                 base + w.end()))
            else:
                comments.append(text)
        else:
            comments.append(w[4])
    if not words and n is None and not messages:
        return ParsedLine("blank", m.group(1) is not None, comments=tuple(comments))
    return ParsedLine("words", m.group(1) is not None, None if n is None else float(n),
                      tuple(words), (), tuple(comments), tuple(messages),
                      all(k == "MSG" for k, *_ in messages))


def compact(line: str) -> tuple[str, list[int], tuple | None]:
    """Drop blanks outside comments and lower-case outside comments, as rs274ngc does.

    Returns
    -------
    code : str
        The compacted text (comments verbatim, including their parentheses).
    colmap : list of int
        0-based column in ``line`` of each character of ``code``.
    error : tuple or None
        ``(code, message, column, end_column)`` for an unclosed or nested comment.

    Examples
    --------
    >>> code, colmap, err = compact("G 1 ( Keep Me ) X1")
    >>> code, colmap[:3], err
    ('g1( Keep Me )x1', [0, 2, 4], None)
    >>> compact("G1 (a (b)")[2][:2]
    ('E_NESTED_COMMENT', 'Nested comment found')
    """
    line = line.rstrip("\r\n")
    if "(" not in line and ";" not in line and ")" not in line:
        colmap = [i for i, ch in enumerate(line) if ch != " " and ch != "\t"]
        return "".join(line[i] for i in colmap).translate(_LOWER), colmap, None
    out: list[str] = []
    colmap = []
    i, n = 0, len(line)
    while i < n:
        ch = line[i]
        if ch == "(":
            close = line.find(")", i + 1)
            nested = line.find("(", i + 1)
            if close < 0:
                if nested >= 0:
                    return "", [], ("E_NESTED_COMMENT", "Nested comment found", nested + 1,
                                    nested + 2)
                return "", [], ("E_UNCLOSED_COMMENT", "Unclosed comment found", i + 1, n + 1)
            if 0 <= nested < close:
                return "", [], ("E_NESTED_COMMENT", "Nested comment found", nested + 1,
                                nested + 2)
            out.append(line[i:close + 1])
            colmap.extend(range(i, close + 1))
            i = close + 1
        elif ch == ";":
            out.append(line[i:])
            colmap.extend(range(i, n))
            break
        elif ch == " " or ch == "\t":
            i += 1
        else:
            out.append(ch.translate(_LOWER))
            colmap.append(i)
            i += 1
    return "".join(out), colmap, None


class LineParser:
    """Parser of single lines for one dialect, with a bounded cache.

    Parameters
    ----------
    dialect : str
        ``'linuxcnc'`` or ``'fanuc'``.
    cache_size : int
        Distinct lines remembered; the cache is emptied when full (bounded memory).
    """

    def __init__(self, dialect: str = "linuxcnc", *, cache_size: int = 20_000) -> None:
        self.dialect = get_dialect(dialect).name
        self._start = "lcnc_line" if self.dialect == "linuxcnc" else "fanuc_line"
        # rs274ngc reads a line into a fixed buffer: longer ones are "Command too long".
        self.max_length = LINUXCNC_MAX_LINE if self.dialect == "linuxcnc" else 1 << 30
        self._grammar = None  # gcode_ext.line_grammar, imported by the first line needing it
        self._cache: dict[str, ParsedLine] = {}
        self._seen: set[str] = set()
        self._templates: dict = {}
        self.cache_size = cache_size

    def parse(self, line: str) -> ParsedLine:
        """Parse one line (with or without its newline)."""
        pl = self._cache.get(line)
        if pl is not None:
            return pl
        if len(line) > self.max_length:
            n = len(line.rstrip("\r\n"))
            if n > self.max_length:
                return ParsedLine("error", error=(
                    "E_LINE_TOO_LONG", f"Command too long: {n} characters, LinuxCNC reads at "
                    f"most {self.max_length} on a line", self.max_length + 1, n + 1))
        pl = fast_parse(line, self.dialect)
        if pl is None:
            pl = self.parse_with_grammar(line)
        elif line not in self._seen:
            # A plain-word line is cached when it comes again (loops, subroutines): most
            # lines of a long program are unique, and caching them all would only keep
            # objects alive for the garbage collector to scan.
            if len(self._seen) >= self.cache_size:
                self._seen.clear()
            self._seen.add(line)
            return pl
        if len(self._cache) >= self.cache_size:
            self._cache.clear()
        self._cache[line] = pl
        return pl

    def parse_with_grammar(self, line: str) -> ParsedLine:
        """Parse one line with the Lark grammar only (no fast path, no cache)."""
        code, colmap, err = compact(line)
        if err is not None:
            return ParsedLine("error", error=err)
        if not code:
            return ParsedLine("blank")
        if code[0] == "%":
            return ParsedLine("percent")
        g = self._grammar
        if g is None:
            from gcode_ext import line_grammar as g
            self._grammar = g
        lark = g.grammar()
        template, starts, ends, numbers = mask_numbers(code)
        tree = self._templates.get(template)
        if tree is None:
            try:
                tree = lark.parse(template, start=self._start)
            except g.UnexpectedInput:
                tree = None
            if tree is None:
                # Report on the real text, so that the message quotes what was written.
                try:
                    tree = lark.parse(code, start=self._start)
                except g.UnexpectedInput as exc:
                    return ParsedLine("error", error=g.syntax_error(exc, code, colmap, line,
                                                                     self.dialect))
                template, starts, ends = code, None, None
                numbers = {}
            else:
                if len(self._templates) >= self.cache_size:
                    self._templates.clear()
                self._templates[template] = tree
        try:
            return g.TreeBuilder(self.dialect, colmap, starts, ends, numbers).line(tree)
        except g.BuildError as exc:
            return ParsedLine("error", error=exc.args[0])


def mask_numbers(code: str) -> tuple[str, list[int] | None, list[int] | None, dict[int, str]]:
    """Replace every number of a compacted line by ``0`` (outside comments and ``<names>``).

    Returns
    -------
    template : str
    starts, ends : list of int or None
        For each template character, the first and one-past-last index in ``code`` (None when
        nothing was replaced).
    numbers : dict
        Template index of each ``0`` -> the number text it stands for.

    Examples
    --------
    >>> t, s, e, n = mask_numbers("g1x12.5(n1)")
    >>> t, n, s[3], e[3]
    ('g0x0(n1)', {1: '1', 3: '12.5'}, 3, 7)
    """
    parts: list[str] = []
    numbers: dict[int, str] = {}
    starts: list[int] = []
    ends: list[int] = []
    pos = 0
    tlen = 0
    changed = False
    for m in _MASK.finditer(code):
        if m.group(1) is None:
            continue
        a, b = m.span()
        if a == pos and a > 0 and code[a - 1] in "0123456789.":
            # Two numbers touching ("1.2.3"): one "0" for each would read as one number.
            return code, None, None, {}
        if a > pos:
            parts.append(code[pos:a])
            starts.extend(range(pos, a))
            ends.extend(range(pos + 1, a + 1))
            tlen += a - pos
        parts.append("0")
        numbers[tlen] = m.group(1)
        starts.append(a)
        ends.append(b)
        tlen += 1
        changed = changed or b - a != 1 or code[a] != "0"
        pos = b
    if not changed:
        return code, None, None, numbers
    if pos < len(code):
        parts.append(code[pos:])
        starts.extend(range(pos, len(code)))
        ends.extend(range(pos + 1, len(code) + 1))
    return "".join(parts), starts, ends, numbers


_PARSERS: dict[str, "LineParser"] = {}


def get_parser(dialect: str) -> LineParser:
    """Shared :class:`LineParser` of ``dialect`` (built once per process).

    Parameters
    ----------
    dialect : str
        Dialect name, as :func:`gcode_ext.dialect.get_dialect` takes it.

    Returns
    -------
    LineParser
    """
    p = _PARSERS.get(dialect)
    if p is None:
        p = _PARSERS[dialect] = LineParser(dialect)
    return p
