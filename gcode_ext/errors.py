"""Errors and diagnostics of the extended G-code language.

:class:`GcodeError` is the single exception root of :mod:`gcode_ext`; :class:`Diagnostics`
collects errors, warnings and notes so that one run reports every problem of a program.

Examples
--------
>>> from gcode_ext.source import Span
>>> d = Diagnostics()
>>> d.error("E_SYNTAX", "unexpected character '?'", Span("p.ngc", 3, 4, 5), "G1 ?X1")
>>> d.has_errors
True
>>> print(d.items[0].format())
p.ngc:3:4: error: unexpected character '?' [E_SYNTAX]
  G1 ?X1
     ^
"""

from __future__ import annotations

from dataclasses import dataclass

from gcode_ext.source import Span

__all__ = ["GcodeError", "WordError", "Diagnostic", "Diagnostics", "SEVERITIES", "caret_line"]

SEVERITIES = ("error", "warning", "note")


def caret_line(source_line: str, span: Span) -> str:
    """Return ``"  <source line>\\n  <spaces>^~~~"`` pointing at ``span`` within the line.

    Tabs before the span are kept as tabs so that the caret lines up in a terminal.

    Parameters
    ----------
    source_line : str
        The text of the line the span refers to (without newline).
    span : Span
        Columns to underline (1-based, end exclusive).

    Returns
    -------
    str
        Two lines, indented by two spaces.

    Examples
    --------
    >>> print(caret_line("G1 X[1/0]", Span("f", 1, 5, 10)))
      G1 X[1/0]
          ^~~~~
    """
    text = source_line.rstrip("\r\n")
    start = max(0, min(span.column - 1, len(text)))
    width = span.width
    pad = "".join("\t" if ch == "\t" else " " for ch in text[:start])
    return f"  {text}\n  {pad}^{'~' * (width - 1)}"


class GcodeError(Exception):
    """An error located in a G-code program.

    Parameters
    ----------
    code : str
        Stable identifier, e.g. ``'E_SYNTAX'``, ``'E_DIV_ZERO'``.
    message : str
        Human-readable text naming the rule that was broken.
    span : Span
        Where in the program.

    Examples
    --------
    >>> e = GcodeError("E_DIV_ZERO", "division by zero", Span("f", 1, 4, 7))
    >>> print(e.show("#1=[1/0]"))
    f:1:4: error: division by zero [E_DIV_ZERO]
      #1=[1/0]
         ^~~
    """

    def __init__(self, code: str, message: str, span: Span) -> None:
        super().__init__(f"{span}: {message} [{code}]")
        self.code = code
        self.message = message
        self.span = span

    def show(self, source_line: str) -> str:
        """Format as a diagnostic with the source line and a caret under the span."""
        return Diagnostic("error", self.code, self.message, self.span, source_line).format()


class WordError(ValueError):
    """A block's words that the control refuses (a cycle's, typically), before the block has
    a place: the interpreter reports it at the span of ``letter``'s word (or the block's).

    Parameters
    ----------
    code : str
        Diagnostic code, e.g. ``'E_CYCLE_DEPTH'``.
    message : str
        The rule that was broken.
    letter : str or None
        The word at fault.

    Examples
    --------
    >>> e = WordError("E_CYCLE_Q", "Negative or zero q value used", "Q")
    >>> e.code, e.letter, str(e)
    ('E_CYCLE_Q', 'Q', 'Negative or zero q value used')
    """

    def __init__(self, code: str, message: str, letter: str | None = None) -> None:
        super().__init__(message)
        self.code = code
        self.letter = letter


@dataclass(frozen=True)
class Diagnostic:
    """One message about a program.

    Parameters
    ----------
    severity : str
        ``'error'``, ``'warning'`` or ``'note'``.
    code : str
        Stable identifier such as ``'E_MODAL_CONFLICT'``.
    message : str
        Human-readable text.
    span : Span
        Where in the program.
    source_line : str
        The text of the line (without newline), for the caret display.
    """

    severity: str
    code: str
    message: str
    span: Span
    source_line: str = ""

    def format(self) -> str:
        """Return ``file:line:col: severity: message [code]`` plus the line and a caret."""
        head = f"{self.span}: {self.severity}: {self.message} [{self.code}]"
        if not self.source_line:
            return head
        return f"{head}\n{caret_line(self.source_line, self.span)}"

    def as_dict(self) -> dict:
        """Return a JSON-ready dictionary."""
        s = self.span
        return {"severity": self.severity, "code": self.code, "message": self.message,
                "file": s.file, "line": s.line, "column": s.column,
                "end_column": s.end_column, "source_line": self.source_line}


class Diagnostics:
    """Collector of :class:`Diagnostic` items, in the order they were reported.

    Parameters
    ----------
    max_items : int
        Items kept at most; further ones are counted in :attr:`dropped` but not stored, so that
        a million-line program full of one mistake cannot exhaust memory.

    Examples
    --------
    >>> from gcode_ext.source import Span
    >>> d = Diagnostics()
    >>> d.warning("W_X", "odd", Span("f", 2, 1, 2))
    >>> d.has_errors, len(d.items), d.count("warning")
    (False, 1, 1)
    """

    def __init__(self, *, max_items: int = 10_000) -> None:
        self.items: list[Diagnostic] = []
        self.max_items = max_items
        self.dropped = 0
        self.repeats = 0
        self._counts = {sev: 0 for sev in SEVERITIES}
        self._seen: set[tuple] = set()

    def add(self, severity: str, code: str, message: str, span: Span,
            source_line: str = "", *, first: bool = False) -> None:
        """Record a diagnostic of the given severity (``'error'|'warning'|'note'``).

        The same code at the same place (a block in a loop, a subroutine called again) is
        recorded once; :attr:`repeats` counts the errors so left out.  ``first`` puts it before the
        others (a note about the whole program).
        """
        if severity not in self._counts:
            raise ValueError(f"severity must be one of {SEVERITIES}, not {severity!r}")
        key = (severity, code, span.file, span.line, span.column)
        if key in self._seen:
            if severity == "error":
                self.repeats += 1
            return
        self._counts[severity] += 1
        if len(self.items) >= self.max_items:
            self.dropped += 1
            return
        self._seen.add(key)
        d = Diagnostic(severity, code, message, span, source_line)
        if first:
            self.items.insert(0, d)
        else:
            self.items.append(d)

    @property
    def storing(self) -> bool:
        """False once :attr:`max_items` are stored: a caller may then skip building a message
        and call :meth:`count_dropped` instead of :meth:`add`."""
        return len(self.items) < self.max_items

    def count_dropped(self, severity: str) -> None:
        """Count a diagnostic that is not stored (see :attr:`storing`)."""
        if severity not in self._counts:
            raise ValueError(f"severity must be one of {SEVERITIES}, not {severity!r}")
        self._counts[severity] += 1
        self.dropped += 1

    def error(self, code: str, message: str, span: Span, source_line: str = "") -> None:
        """Record an error."""
        self.add("error", code, message, span, source_line)

    def warning(self, code: str, message: str, span: Span, source_line: str = "") -> None:
        """Record a warning."""
        self.add("warning", code, message, span, source_line)

    def note(self, code: str, message: str, span: Span, source_line: str = "") -> None:
        """Record a note."""
        self.add("note", code, message, span, source_line)

    def add_exception(self, exc: GcodeError, source_line: str = "") -> None:
        """Record a :class:`GcodeError` as an error diagnostic."""
        self.add("error", exc.code, exc.message, exc.span, source_line)

    @property
    def has_errors(self) -> bool:
        """True when at least one error was reported (stored or dropped)."""
        return self._counts["error"] > 0

    def count(self, severity: str) -> int:
        """Number of diagnostics of ``severity`` reported, including dropped ones."""
        return self._counts[severity]

    def codes(self) -> list[str]:
        """Codes of the stored items, in order (handy in tests)."""
        return [d.code for d in self.items]

    def to_json(self) -> str:
        """Return the stored items as a JSON array text (see :meth:`Diagnostic.as_dict`)."""
        import json  # only here: `check` without --json does not load it
        return json.dumps([d.as_dict() for d in self.items], indent=1)

    def format(self) -> str:
        """Return every stored item formatted, one after the other."""
        return "\n".join(d.format() for d in self.items)

    def __len__(self) -> int:
        return len(self.items)

    def __iter__(self):
        return iter(self.items)
