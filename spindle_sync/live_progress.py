"""What a machinist reads while a program runs live: the source line, how far the program is
and how long it still takes.

:class:`ProgramClock` follows the CNC through the program: each status report names a line of
the *expanded* CNC program, which the expansion's line map (``Expansion.line_map``) turns back
into the line of the extended source the machinist wrote; the check's move list (in execution
order, with its time estimates) says how much of the program lies behind that line.  The
percentage is the share of the estimated machining time done; the ETA scales the estimate still
ahead by how long the CNC actually took for the part behind it (dwells, spindle ramps and the
actuator's handshakes are not in the move estimates).

:class:`LiveProgress` draws it on stderr: in place on a terminal (five times a second), a line
every ``every_s`` seconds otherwise (a CI log), nothing when disabled (``--json``).

Examples
--------
>>> clock = ProgramClock(line_map=(1, 2, 2, 3), source=["G0 X1", "M150 P-5", "G1 Z-10"],
...                      move_lines=[1, 3], move_times_s=[1.0, 9.0])
>>> clock.update(cnc_line=4, cnc_time_s=1.2)       # expanded line 4 is source line 3
>>> clock.source_line, clock.source_text, round(clock.fraction, 2)
(3, 'G1 Z-10', 0.1)
>>> clock.update(cnc_line=4, cnc_time_s=4.2)       # 3 s into its 9 s move
>>> round(clock.fraction, 2), format_eta(clock.eta_s)
(0.4, '0:06')
"""

from __future__ import annotations

import sys
import time

import numpy as np

__all__ = ["ProgramClock", "LiveProgress", "format_eta"]


def format_eta(seconds: float | None) -> str:
    """``m:ss`` (``h:mm:ss`` from an hour), ``--:--`` when unknown.

    Examples
    --------
    >>> format_eta(75.4), format_eta(3725), format_eta(None)
    ('1:15', '1:02:05', '--:--')
    """
    if seconds is None or not np.isfinite(seconds):
        return "--:--"
    s = int(round(max(0.0, seconds)))
    h, rest = divmod(s, 3600)
    return f"{h}:{rest // 60:02d}:{rest % 60:02d}" if h else f"{rest // 60}:{rest % 60:02d}"


class ProgramClock:
    """Where the CNC is in the program, in the machinist's terms.

    Parameters
    ----------
    line_map : sequence of int
        Source line of each expanded line (``Expansion.line_map``).
    source : sequence of str
        The extended source's lines (for the text of the current line).
    move_lines : sequence of int
        Source line of each move, in execution order (``check.moves``).
    move_times_s : sequence of float
        Estimated duration of each move, s.
    lookahead : int
        How many moves ahead a line is looked for (loops run the same lines again).
    """

    def __init__(self, *, line_map, source, move_lines, move_times_s, lookahead: int = 2000):
        self.line_map = tuple(line_map)
        self.source = list(source)
        self._lines = np.asarray(move_lines, dtype=np.int64)
        t = np.asarray(move_times_s, dtype=float)
        self._ends = np.cumsum(t)
        self._starts = self._ends - t
        self.total_s = float(self._ends[-1]) if t.size else 0.0
        self.lookahead = int(lookahead)
        self._cursor = -1
        self._cursor_since_s = 0.0
        self.source_line = 0
        self.cnc_time_s = 0.0
        self._done_s = 0.0

    @classmethod
    def for_expansion(cls, expansion, source_text: str) -> "ProgramClock":
        """The clock of an expanded program (its check's moves and line map)."""
        moves = expansion.check.moves
        return cls(line_map=expansion.line_map, source=source_text.splitlines(),
                   move_lines=[m.line for m in moves], move_times_s=[m.time_s for m in moves])

    @property
    def source_text(self) -> str:
        """The current source line's text (stripped), '' before the first."""
        if 0 < self.source_line <= len(self.source):
            return self.source[self.source_line - 1].strip()
        return ""

    def update(self, *, cnc_line: int, cnc_time_s: float) -> None:
        """A status report of the CNC: the expanded line it is on, its (virtual) time, s."""
        self.cnc_time_s = float(cnc_time_s)
        if 0 < cnc_line <= len(self.line_map):
            self.source_line = self.line_map[cnc_line - 1]
        lo = max(self._cursor, 0)
        ahead = np.flatnonzero(self._lines[lo:lo + self.lookahead] == self.source_line)
        if ahead.size and lo + int(ahead[0]) != self._cursor:
            nxt = lo + int(ahead[0])
            if nxt > self._cursor:
                self._cursor, self._cursor_since_s = nxt, self.cnc_time_s
        if self._cursor >= 0:
            k = self._cursor
            within = min(self._ends[k] - self._starts[k], self.cnc_time_s - self._cursor_since_s)
            self._done_s = max(self._done_s, float(self._starts[k] + max(within, 0.0)))

    @property
    def fraction(self) -> float:
        """Share of the estimated machining time behind the CNC, 0..1."""
        return min(1.0, self._done_s / self.total_s) if self.total_s > 0 else 0.0

    @property
    def eta_s(self) -> float | None:
        """Estimated time still to run, s (None before any move)."""
        if self._done_s <= 0.0 or self.total_s <= 0.0:
            return None
        pace = min(max(self.cnc_time_s / self._done_s, 0.5), 10.0)
        return (self.total_s - self._done_s) * pace


class LiveProgress:
    """The progress line of a live run.

    Parameters
    ----------
    clock : ProgramClock
    stream : file, optional
        Default stderr.
    enabled : bool
        False: draws nothing (``--json``).
    every_s : float
        Not a terminal: one line this often.
    """

    def __init__(self, clock: ProgramClock, stream=None, *, enabled: bool = True,
                 every_s: float = 5.0):
        self.clock = clock
        self.stream = stream if stream is not None else sys.stderr
        self.enabled = enabled
        self.tty = enabled and bool(getattr(self.stream, "isatty", lambda: False)())
        self.every_s = float(every_s)
        self._last = -1e9
        self._shown = False

    def text(self, *, sync: int, rpm: float, tracking_um: float | None) -> str:
        """The line shown (without the terminal's carriage return)."""
        c = self.clock
        err = "-" if tracking_um is None else f"{tracking_um:+.3f} um"
        src = c.source_text
        src = f" {src[:28]}" if src else ""
        return (f"line {c.source_line}{src} | {100.0 * c.fraction:3.0f} % | ETA "
                f"{format_eta(c.eta_s)} | sync {sync} | {rpm:.0f} rpm | tracking {err}")

    def show(self, *, sync: int, rpm: float, tracking_um: float | None,
             force: bool = False) -> None:
        """Draw (rate-limited)."""
        if not self.enabled:
            return
        now = time.monotonic()
        if not force and now - self._last < (0.2 if self.tty else self.every_s):
            return
        self._last = now
        line = self.text(sync=sync, rpm=rpm, tracking_um=tracking_um)
        if self.tty:
            self.stream.write("\r" + line[:118].ljust(118))
        else:
            self.stream.write(line + "\n")
        self.stream.flush()
        self._shown = True

    def close(self) -> None:
        """End the line on a terminal."""
        if self.tty and self._shown:
            self.stream.write("\n")
            self.stream.flush()
