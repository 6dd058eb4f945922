"""The Lark side of the line parser: the grammar, syntax errors, and tree -> :class:`ParsedLine`.

:mod:`gcode_ext.parser` reads most lines without the grammar (its fast path); this module is
imported only when a line needs the grammar, so that checking a program of plain words never
loads Lark.  The grammar is ``grammar/rs274.lark`` (one source of truth).  Building its LALR
tables takes longer than checking a short program, so they are shipped precomputed in
``grammar/rs274.tables.pickle``, tagged with the grammar's SHA-256 and the Lark version: when
either differs (the grammar was edited, another Lark is installed) the tables are built from
the ``.lark`` file instead (once per user: :mod:`gcode_ext.grammar_cache` keeps them), and
``python -m gcode_ext.line_grammar`` writes them again
(``tests/gcode_ext/test_line_grammar.py`` fails until it is done).

Examples
--------
>>> lark = grammar()
>>> lark.parse("g1x0", start="lcnc_line").data
'lcnc_line'
>>> tables_current()
True
"""

from __future__ import annotations

import hashlib
import os
import pickle
import re
import sys

import lark as _lark_module
from lark import Lark, Token, Tree
from lark.exceptions import UnexpectedCharacters, UnexpectedInput, UnexpectedToken
from lark.grammar import Rule
from lark.lexer import TerminalDef

from gcode_ext import expressions as ex
from gcode_ext.parameters import normalize_name
from gcode_ext.parser import _MESSAGE, GRAMMAR_PATH, ParsedLine

__all__ = ["grammar", "tables_current", "write_tables", "syntax_error", "TreeBuilder",
           "BuildError", "TABLES_PATH", "UnexpectedInput"]

TABLES_PATH = os.path.join(os.path.dirname(GRAMMAR_PATH), "rs274.tables.pickle")
_OPTIONS = dict(parser="lalr", lexer="contextual", start=["lcnc_line", "fanuc_line"],
                propagate_positions=True, maybe_placeholders=False)
_LARK: Lark | None = None

_TERMINAL_TEXT = {
    "NUMBER": "a number", "LSQB": "'['", "RSQB": "']'", "HASH": "'#'", "LETTER": "a word letter",
    "FUNC": "a function name", "ADDOP": "'+' or '-'", "MULOP": "'*', '/' or MOD",
    "POWOP": "'**'", "CMPOP": "a comparison (EQ NE GT GE LT LE)", "AND": "AND", "OR": "OR",
    "XOR": "XOR", "EQUAL": "'='", "COMMENT": "a comment", "NAMED": "a <name>",
    "SEMI_COMMENT": "';'", "$END": "the end of the line", "COMMA": "','", "SLASH": "'/'",
    "BLOCK_DELETE": "'/'",
}


def _grammar_sha256() -> str:
    with open(GRAMMAR_PATH, "rb") as fh:
        return hashlib.sha256(fh.read()).hexdigest()


def _read_tables() -> dict | None:
    try:
        with open(TABLES_PATH, "rb") as fh:
            tables = pickle.load(fh)
    except (OSError, pickle.UnpicklingError, EOFError, AttributeError, ImportError):
        return None
    if not isinstance(tables, dict):
        return None
    return tables


def tables_current() -> bool:
    """True when the shipped tables were made from this grammar with this Lark version."""
    t = _read_tables()
    return (t is not None and t.get("grammar_sha256") == _grammar_sha256()
            and t.get("lark_version") == _lark_module.__version__)


def grammar() -> Lark:
    """The LALR parser of ``rs274.lark`` (both dialects' start rules), built once per process.

    Returns
    -------
    lark.Lark
    """
    global _LARK
    if _LARK is None:
        t = _read_tables()
        if (t is not None and t.get("grammar_sha256") == _grammar_sha256()
                and t.get("lark_version") == _lark_module.__version__):
            _LARK = Lark.load({"data": t["data"], "memo": t["memo"]})
        else:
            # another Lark than the one the tables were made with: built once per user
            from gcode_ext.grammar_cache import load_parser
            _LARK = load_parser(GRAMMAR_PATH, **_OPTIONS)
    return _LARK


def write_tables(path: str = TABLES_PATH) -> str:
    """Build the parser from the grammar and write its tables (atomically) to ``path``.

    Returns
    -------
    str
        The path written.
    """
    parser = Lark.open(GRAMMAR_PATH, **_OPTIONS)
    data, memo = parser.memo_serialize([TerminalDef, Rule])
    blob = pickle.dumps({"grammar_sha256": _grammar_sha256(),
                         "lark_version": _lark_module.__version__, "data": data, "memo": memo},
                        protocol=4)
    tmp = path + ".tmp"
    with open(tmp, "wb") as fh:
        fh.write(blob)
    os.replace(tmp, path)
    return path


def syntax_error(exc: UnexpectedInput, code: str, colmap: list[int], line: str,
                 dialect: str) -> tuple:
    """``(code, message, column, end_column)`` of a Lark parse error, in rs274ngc's words."""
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
            other = ex.FANUC_FUNCTIONS if dialect == "linuxcnc" else ex.FUNCTIONS
            if word in other:
                return ("E_UNKNOWN_FUNCTION", f"Function {word.upper()} is not available "
                        f"in the {dialect} dialect", *span_of(len(word)))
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
        if ch == "o" and dialect == "linuxcnc":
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
    if ch == "." and pos > 0 and code[pos - 1] in "0123456789.":
        return ("E_BAD_NUMBER", "Bad number format: a number has one decimal point at most",
                *span_of(1))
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



class BuildError(Exception):
    pass


class TreeBuilder:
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
        raise BuildError((code, message, *self.cols(node)))

    # ------------------------------------------------------------------ expressions
    def expr(self, node) -> ex.Expr:
        """Compile an expression tree; iterative, so that any depth of nesting is fine."""
        items: list[tuple] = []
        todo = [node]
        while todo:
            n = todo.pop()
            if type(n) is tuple:  # an operation whose operands are already out
                items.append(n)
                continue
            if isinstance(n, Token):
                if n.type != "NUMBER":
                    self.fail("E_SYNTAX", f"unexpected {n!s}", n)
                items.append(("num", ex.number(self.num(n))))
                continue
            k = n.data
            c = n.children
            if k == "number":
                items.append(("num", ex.number(self.num(c[0]))))
            elif k == "unary":
                if str(c[0]) == "-":
                    todo.append(("neg",))
                todo.append(c[1])
            elif k == "binop":
                todo += [("bin", str(c[1]), self.cols(n)), c[2], c[0]]
            elif k == "func":
                todo += [("func", str(c[0]), self.cols(n)), c[1]]
            elif k == "atan":
                todo += [("atan", self.cols(n)), c[2], c[1]]
            elif k == "pow":
                todo += [("pow", self.cols(n)), c[2], c[1]]
            elif k == "exists":
                target = c[1]
                if target.data != "named_param":
                    self.fail("E_SYNTAX", "EXISTS needs a named parameter: EXISTS[#<name>]",
                              target)
                items.append(("exists", normalize_name(str(target.children[0]))))
            elif k == "named_param":
                items.append(("named", normalize_name(str(c[0])), self.cols(n)))
            elif k == "numbered_param":
                todo += [("numbered", self.cols(n)), c[0]]
            elif k == "l_bracket":
                todo.append(c[0])
            else:
                self.fail("E_SYNTAX", f"unexpected {k}", n)
        return ex.compile_postfix(items, self.dialect)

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



if __name__ == "__main__":
    print(write_tables())
    sys.exit(0)
