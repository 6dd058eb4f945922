"""Line parser: one source line -> :class:`ParsedLine` (position-independent, cacheable).

Each line is read like LinuxCNC reads it: blanks outside comments are dropped and letters
outside comments are folded to lower case (``G 0 1 X 1 0.5`` is ``G01 X10.5``), keeping a map to
the original columns for diagnostics.  The result is parsed by the Lark grammar
``grammar/rs274.lark`` (LALR, contextual lexer) and turned into a :class:`ParsedLine` whose
expressions are compiled closures (:mod:`gcode_ext.expressions`).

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

from lark import Lark, Token, Tree
from lark.exceptions import UnexpectedCharacters, UnexpectedInput, UnexpectedToken

from gcode_ext import expressions as ex
from gcode_ext.dialect import get_dialect
from gcode_ext.parameters import normalize_name

__all__ = ["ParsedLine", "LineParser", "compact", "get_parser", "GRAMMAR_PATH", "fast_parse",
           "mask_numbers"]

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

_TERMINAL_TEXT = {
    "NUMBER": "a number", "LSQB": "'['", "RSQB": "']'", "HASH": "'#'", "LETTER": "a word letter",
    "FUNC": "a function name", "ADDOP": "'+' or '-'", "MULOP": "'*', '/' or MOD",
    "POWOP": "'**'", "CMPOP": "a comparison (EQ NE GT GE LT LE)", "AND": "AND", "OR": "OR",
    "XOR": "XOR", "EQUAL": "'='", "COMMENT": "a comment", "NAMED": "a <name>",
    "SEMI_COMMENT": "';'", "$END": "the end of the line", "COMMA": "','", "SLASH": "'/'",
    "BLOCK_DELETE": "'/'",
}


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
        self._lark = _lark()
        self._cache: dict[str, ParsedLine] = {}
        self._seen: set[str] = set()
        self._templates: dict[str, Tree] = {}
        self.cache_size = cache_size

    def parse(self, line: str) -> ParsedLine:
        """Parse one line (with or without its newline)."""
        pl = self._cache.get(line)
        if pl is not None:
            return pl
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
        template, starts, ends, numbers = mask_numbers(code)
        tree = self._templates.get(template)
        if tree is None:
            try:
                tree = self._lark.parse(template, start=self._start)
            except UnexpectedInput:
                tree = None
            if tree is None:
                # Report on the real text, so that the message quotes what was written.
                try:
                    tree = self._lark.parse(code, start=self._start)
                except UnexpectedInput as exc:
                    return ParsedLine("error", error=self._syntax_error(exc, code, colmap, line))
                template, starts, ends = code, None, None
                numbers = {}
            else:
                if len(self._templates) >= self.cache_size:
                    self._templates.clear()
                self._templates[template] = tree
        try:
            return _Builder(self.dialect, colmap, starts, ends, numbers).line(tree)
        except _BuildError as exc:
            return ParsedLine("error", error=exc.args[0])

    # ------------------------------------------------------------------ error messages
    def _syntax_error(self, exc: UnexpectedInput, code: str, colmap: list[int],
                      line: str) -> tuple:
        width = len(line.rstrip("\r\n"))
        if isinstance(exc, UnexpectedCharacters):
            pos = exc.pos_in_stream
            expected = set(exc.allowed or ())
            found = code[pos]
            prev = getattr(exc, "token_history", None)
        elif isinstance(exc, UnexpectedToken):
            tok = exc.token
            expected = set(exc.expected or ())
            if tok.type == "$END":
                pos, found = len(code), ""
            else:
                pos, found = tok.start_pos, str(tok)
            prev = None
        else:  # UnexpectedEOF
            pos, found, expected, prev = len(code), "", set(getattr(exc, "expected", ()) or ()), None
        col = colmap[pos] + 1 if pos < len(colmap) else width + 1
        del prev

        def span_of(n_chars: int) -> tuple[int, int]:
            end = pos + max(1, n_chars)
            end_col = colmap[end - 1] + 2 if end - 1 < len(colmap) else width + 2
            return col, end_col
        if found == "":
            if "RSQB" in expected:
                return ("E_UNCLOSED_EXPR", "Unclosed expression: ']' missing", col, col + 1)
            if "NUMBER" in expected and ("LETTER" not in expected):
                return ("E_MISSING_VALUE", "No characters found in reading real value: "
                        "a value is missing at the end of the line", col, col + 1)
            return ("E_SYNTAX", "Line ended too early: expected " + _describe(expected),
                    col, col + 1)
        ch = found[0]
        if ch.isalpha() and ch.isascii():
            m = re.match(r"[a-z]+", code[pos:])
            word = m.group(0) if m else ch
            if "FUNC" in expected or "ATAN" in expected:
                other = ex.FANUC_FUNCTIONS if self.dialect == "linuxcnc" else ex.FUNCTIONS
                if word in other:
                    return ("E_UNKNOWN_FUNCTION", f"Function {word.upper()} is not available "
                            f"in the {self.dialect} dialect", *span_of(len(word)))
                return ("E_UNKNOWN_FUNCTION", f"Unknown word starting with {ch}: "
                        f"'{word.upper()}' is not a function (expected one of "
                        f"{', '.join(f.upper() for f in ex.FUNCTIONS if f != 'exists')}, "
                        "EXISTS)", *span_of(len(word)))
            if "SUB" in expected or "CALL" in expected:
                return ("E_UNKNOWN_OWORD", f"Unknown control command in o word: "
                        f"'{word}'", *span_of(len(word)))
            if ch == "n" and "LETTER" in expected:
                return ("E_N_OUT_OF_PLACE", "Bad character 'n' used: the line number N must "
                        "be the first word of the line", *span_of(1))
            if ch == "o" and self.dialect == "linuxcnc":
                return ("E_SYNTAX", "Bad character 'o' used: an o-word must begin its line "
                        "(after an optional N number)", *span_of(1))
            if "NUMBER" in expected and "LETTER" not in expected:
                return ("E_MISSING_VALUE", "No characters found in reading real value: "
                        f"expected a value before '{ch.upper()}'", *span_of(1))
            if "CMPOP" in expected or "MULOP" in expected or "ADDOP" in expected:
                return ("E_UNKNOWN_OPERATOR", f"Unknown operator '{word.upper()}'",
                        *span_of(len(word)))
            return ("E_SYNTAX", f"Unexpected '{word.upper()}': expected " + _describe(expected),
                    *span_of(len(word)))
        if ch == ")":
            return ("E_BAD_CHAR", "Bad character ')' used: no comment is open", *span_of(1))
        if "NUMBER" in expected and "LETTER" not in expected and ch not in "[#+-":
            return ("E_MISSING_VALUE", f"No characters found in reading real value before "
                    f"'{ch}'", *span_of(1))
        if ch.isprintable() and ch not in "[]#=+-*/<>.,":
            return ("E_BAD_CHAR", f"Bad character '{ch}' used", *span_of(1))
        return ("E_SYNTAX", f"Unexpected '{ch}': expected " + _describe(expected), *span_of(1))


def _describe(expected: set[str]) -> str:
    names = sorted({_TERMINAL_TEXT.get(t, t.lower()) for t in expected if not t.startswith("__")})
    if len(names) > 6:
        names = names[:6] + ["..."]
    return ", ".join(names) if names else "nothing more"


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


class _BuildError(Exception):
    pass


class _Builder:
    """Turns one Lark tree into a :class:`ParsedLine` with compiled expressions."""

    def __init__(self, dialect: str, colmap: list[int], starts: list[int] | None,
                 ends: list[int] | None, numbers: dict[int, str]) -> None:
        self.dialect = dialect
        self.colmap = colmap
        self.starts = starts
        self.ends = ends
        self.numbers = numbers

    def cols(self, node) -> tuple[int, int]:
        if isinstance(node, Token):
            s, e = node.start_pos, node.end_pos
        else:
            s, e = node.meta.start_pos, node.meta.end_pos
        if self.starts is not None:
            s, e = self.starts[s], self.ends[e - 1]
        return self.colmap[s] + 1, self.colmap[e - 1] + 2

    def num(self, tok: Token) -> str:
        """Text of a NUMBER token in the real line (the tree may come from a template)."""
        return self.numbers.get(tok.start_pos, str(tok)) if self.starts is not None else str(tok)

    def fail(self, code: str, message: str, node) -> None:
        raise _BuildError((code, message, *self.cols(node)))

    # ------------------------------------------------------------------ expressions
    def expr(self, node) -> ex.Expr:
        if isinstance(node, Token):
            if node.type == "NUMBER":
                return ex.number(self.num(node))
            self.fail("E_SYNTAX", f"unexpected {node!s}", node)
        k = node.data
        c = node.children
        if k == "number":
            return ex.number(self.num(c[0]))
        if k == "unary":
            return ex.unary(str(c[0]), self.expr(c[1]), self.cols(node))
        if k == "binop":
            return ex.binop(str(c[1]), self.expr(c[0]), self.expr(c[2]), self.cols(node),
                            self.dialect)
        if k == "func":
            return ex.func(str(c[0]), self.expr(c[1]), self.cols(node), self.dialect)
        if k == "atan":
            return ex.atan(self.expr(c[1]), self.expr(c[2]), self.cols(node))
        if k == "pow":
            return ex.power(self.expr(c[1]), self.expr(c[2]), self.cols(node))
        if k == "exists":
            target = c[1]
            if target.data != "named_param":
                self.fail("E_SYNTAX", "EXISTS needs a named parameter: EXISTS[#<name>]", target)
            return ex.exists(normalize_name(str(target.children[0])))
        if k == "named_param":
            return ex.named_param(normalize_name(str(c[0])), self.cols(node))
        if k == "numbered_param":
            return ex.numbered_param(self.expr(c[0]), self.cols(node), self.dialect)
        if k in ("l_bracket",):
            return self.expr(c[0])
        self.fail("E_SYNTAX", f"unexpected {k}", node)

    def target(self, node):
        if node.data == "named_param":
            return normalize_name(str(node.children[0]))
        index = self.expr(node.children[0])
        if type(index) is float:
            return index  # range checked on assignment, with the parameter's span
        return index

    # ------------------------------------------------------------------ lines
    def line(self, tree: Tree) -> ParsedLine:
        pl = ParsedLine("words")
        items = []
        for child in tree.children:
            if isinstance(child, Token):
                if child.type == "BLOCK_DELETE":
                    pl.block_delete = True
                elif child.type == "SEMI_COMMENT":
                    items.append(("comment", child))
                continue
            if child.data == "lineno":
                pl.line_number = float(self.num(child.children[0]))
            elif child.data == "l_oword":
                self.oword(pl, child)
            elif child.data == "f_words":
                items.extend((c.data, c) for c in child.children)
            elif child.data in ("f_if_goto", "f_if_then", "f_goto", "f_while", "f_do", "f_end",
                                "f_program"):
                self.fanuc_statement(pl, child)
            else:
                items.append((child.data, child))
        words, assigns, comments, messages = [], [], [], []
        for kind, node in items:
            if kind in ("l_word", "f_word"):
                letter, val = node.children
                words.append((str(letter).upper(), self.expr(val), *self.cols(node)))
            elif kind in ("l_assign", "f_assign"):
                tgt, val = node.children
                assigns.append((self.target(tgt), self.expr(val), *self.cols(node)))
            elif kind == "comment":
                tok = node if isinstance(node, Token) else node.children[0]
                self.comment(tok, comments, messages)
        self.comments_of(pl, comments, messages)
        if words or assigns:
            pl.words = tuple(words)
            pl.assigns = tuple(assigns)
        if pl.kind == "words" and not words and not assigns and pl.line_number is None:
            pl.kind = "blank" if not messages else "words"
        pl.const = (not assigns and all(type(w[1]) is float for w in words)
                    and all(m[0] == "MSG" for m in messages))
        return pl

    def comments_of(self, pl: ParsedLine, comments: list, messages: list) -> None:
        pl.comments = pl.comments + tuple(comments)
        pl.messages = pl.messages + tuple(messages)

    def comment(self, tok: Token, comments: list, messages: list) -> None:
        text = str(tok)
        text = text[1:-1] if text.startswith("(") else text[1:]
        m = _MESSAGE.match(text) if self.dialect == "linuxcnc" and str(tok)[0] == "(" else None
        if m:
            messages.append((m.group(1).upper(), text[m.end():], *self.cols(tok)))
        else:
            comments.append(text)

    def trailing_comments(self, pl: ParsedLine, nodes) -> None:
        comments, messages = [], []
        for n in nodes:
            if isinstance(n, Token) and n.type == "COMMENT":
                self.comment(n, comments, messages)
        self.comments_of(pl, comments, messages)

    def oword(self, pl: ParsedLine, node: Tree) -> None:
        name_tok, stmt, *rest = node.children
        pl.kind = "oword"
        name = self.num(name_tok)
        if name_tok.type == "NAMED":
            pl.o_name = normalize_name(name)
        else:
            v = float(name)
            if v != int(v):
                self.fail("E_SYNTAX", "o-word number must be an integer", name_tok)
            pl.o_name = int(v)
        pl.o_kw = stmt.data[2:]
        pl.o_args = tuple(self.expr(c) for c in stmt.children[1:])
        pl.o_cols = self.cols(node)
        self.trailing_comments(pl, rest)

    def fanuc_statement(self, pl: ParsedLine, node: Tree) -> None:
        k = node.data
        c = node.children
        pl.o_cols = self.cols(node)
        if k == "f_program":
            pl.kind = "program"
            pl.program = int(float(self.num(c[0])))
            self.trailing_comments(pl, c[1:])
            return
        if k == "f_if_goto":
            pl.kind = "if_goto"
            pl.cond = self.expr(c[1])
            pl.label = self.expr(c[3])
            self.trailing_comments(pl, c[4:])
        elif k == "f_if_then":
            pl.kind = "if_then"
            pl.cond = self.expr(c[1])
            pl.assigns = ((self.target(c[3]), self.expr(c[4]), *self.cols(node)),)
            self.trailing_comments(pl, c[5:])
        elif k == "f_goto":
            pl.kind = "goto"
            pl.label = self.expr(c[1])
            self.trailing_comments(pl, c[2:])
        elif k == "f_while":
            pl.kind = "while"
            pl.cond = self.expr(c[1])
            pl.loop_id = self.loop_id(c[3])
            self.trailing_comments(pl, c[4:])
        elif k in ("f_do", "f_end"):
            pl.kind = k[2:]
            pl.loop_id = self.loop_id(c[1])
            self.trailing_comments(pl, c[2:])
        pl.const = False

    def loop_id(self, tok: Token) -> int:
        v = float(self.num(tok))
        if v != int(v) or not 1 <= v <= 99:
            self.fail("E_LOOP_ID", "DO/END loop number must be an integer 1..99 "
                      "(Fanuc allows 1..3 nested)", tok)
        return int(v)


_LARK: Lark | None = None
_PARSERS: dict[str, LineParser] = {}


def _lark() -> Lark:
    global _LARK
    if _LARK is None:
        from gcode_ext.grammar_cache import load_parser
        _LARK = load_parser(GRAMMAR_PATH, parser="lalr", lexer="contextual",
                            start=["lcnc_line", "fanuc_line"], propagate_positions=True,
                            maybe_placeholders=False)
    return _LARK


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
