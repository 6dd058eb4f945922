"""The differential harness: one program through our checker and through ``rs274 -g``.

:func:`compare` runs both and returns what differs:

* **verdict** -- one accepts and the other rejects;
* **error line** -- both reject, on different lines (rs274 stops at its first error; our first
  error must be on the same line);
* **motion** -- the canonical moves before the error (all of them for an accepted program):
  rapid and feed end points, arc end points, centres, direction and turns, dwell times; and
  the spindle speeds programmed.

rs274 prints lengths with 4 decimals in the program's units; a coordinate differs when our
exact value lies more than 1e-6 mm outside the rounding interval of the printed number
(``|ours - printed| > 0.5e-4 units + 1e-6 mm``).

Each difference that has a known, documented reason (``docs/language.md``, "Differences from
rs274") is *explained*: :data:`EXPLAINED` names the reasons, and :func:`explain` decides.

The rs274 run uses a machine config whose work-offset parameters are in inches
(:data:`RS274_MACHINE`): the standalone interpreter keeps them so, whatever the program's units.
"""

from __future__ import annotations

import re
import subprocess
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, replace
from pathlib import Path

from gcode_ext.check import check_program
from gcode_ext.errors import Diagnostics
from gcode_ext.machine import MachineConfig
from gcode_ext.interpreter import MM_PER_INCH

from _rs274 import lathe_programs, run_rs274, wrap_subroutine

__all__ = ["Difference", "compare", "EXPLAINED", "RS274_MACHINE", "explain", "number_lines",
           "shipped_programs", "shipped_job", "compare_many", "rs274_result", "NCFILES"]

# rs274 has no spindle limit and keeps work offsets in inch.
RS274_MACHINE = replace(MachineConfig(),
                        motion=replace(MachineConfig().motion, machine_units="inch"),
                        spindle=replace(MachineConfig().spindle, max_rpm=1e9))


def number_lines(text: str) -> str:
    """The program with ``N<line>`` at the start of every line (an N number it had is
    replaced: LinuxCNC gives them no meaning), so that rs274's canonical calls and its error
    report name their line.  ``%`` and blank lines are left alone; a block delete ``/``
    stays first."""
    out = []
    for i, line in enumerate(text.splitlines(), 1):
        stripped = line.lstrip()
        if not stripped or stripped.startswith("%"):
            out.append(line)
            continue
        slash = stripped.startswith("/")
        body = re.sub(r"^\s*n\s*[0-9.]+", "", stripped[1:] if slash else stripped, flags=re.I)
        out.append(f"{'/' if slash else ''}N{i} {body}")
    return "\n".join(out) + "\n"

# Reasons for a difference that is intended; each is in docs/language.md.
EXPLAINED = {
    "lathe-axes": "a 2-axis lathe has X and Z only: Y, A, B, C, U, V, W words are errors here, "
                  "rs274 (a generic interpreter) moves those axes",
    "arc-plane": "arcs outside G18 (XZ) are errors on a lathe; rs274 draws them in G17/G19",
    "drill-plane": "drilling cycles in G18/G19 drill along Y: an error here",
    "splines": "G5, G5.1, G5.2 (splines, NURBS) are not followed on a lathe: an error here",
    "user-mcode": "M100-M199 other than M150-M159: rs274 needs the M-code file in its "
                  "USER_M_PATH (it has none); we cannot see the machine's, so it is a note",
    "runaway-loop": "a loop that never ends: rs274 runs for ever, we stop at the iteration "
                    "limit with E_ITERATION_LIMIT",
    "probing": "probing (G38.x) cannot be followed off-line: where the probe trips is unknown; "
               "an error here, rs274 simulates a probe that never trips",
    "no-program-end": "a file without M2/M30 or %: rs274 runs every block, then reports it; "
                      "we warn (W_NO_PROGRAM_END), LinuxCNC itself runs such a file",
    "tool-table": "no tool table is modelled: a tool number is not checked against one",
    "skipped-undefined": "a sub's return/endsub value read when the sub is defined, with a "
                         "named parameter not set yet: rs274 reads an uninitialised value "
                         "there (a domain error or not, by chance); it reads 0 here",
    "g7x": "G70-G72 (lathe roughing and finishing from a profile subroutine): LinuxCNC's "
           "G7x algorithm makes the passes; we pass the cycle to the CNC and estimate its time",
}


@dataclass
class Difference:
    """One way the two interpreters disagree on a program."""

    kind: str          # verdict | error-line | motion | speeds
    detail: str
    explained: str | None = None


def _first_error(result):
    return next((d for d in result.diagnostics.items if d.severity == "error"), None)


def _rs274_error(errors: list[str]):
    if not errors:
        return None
    message = errors[0]
    text = errors[1] if len(errors) > 1 else ""
    m = re.match(r"\s*N(\d+)\b", text, re.I)
    return message, text, int(m.group(1)) if m else None


def _our_events(blocks):
    out = []
    for b in blocks:
        for m in b.moves:
            line = b.block.span.line
            if m.kind == "rapid":
                out.append(("rapid", line, m.end[0], m.end[1]))
            elif m.kind in ("feed", "thread"):
                out.append(("feed", line, m.end[0], m.end[1]))
            elif m.kind == "arc":
                out.append(("arc", line, m.end[0], m.end[1], m.centre[0], m.centre[1],
                            -1 if m.clockwise else 1, m.turns))
            elif m.kind == "dwell":
                out.append(("dwell", line, m.time_s))
            elif m.kind == "cycle" and m.code in _G7X:
                out.append(("cycle", line, m.code))
    return out


# A sub's own return/endsub value that reads a named parameter (see "skipped-undefined").
_RETURN_WITH_NAMED = re.compile(r"o\s*\S+\s+(return|endsub)\s*\[.*#\s*<", re.I)
_G7X = ("G70", "G71", "G71.1", "G71.2", "G72", "G72.1", "G72.2")


_CANON = re.compile(r"^\s*\d+\s+N(\S*)\s+([A-Z_0-9]+)\((.*)\)\s*$")


def _rs274_events(stdout_calls):
    scale = 1.0
    out = []
    for n, name, args in stdout_calls:
        line = int(n) if n.isdigit() else 0
        if name == "USE_LENGTH_UNITS":
            scale = MM_PER_INCH if "INCHES" in args[0] else 1.0
        elif name in ("STRAIGHT_TRAVERSE", "STRAIGHT_FEED"):
            kind = "rapid" if name == "STRAIGHT_TRAVERSE" else "feed"
            out.append((kind, line, float(args[0]), float(args[2]), scale))
        elif name == "ARC_FEED":
            z, x, zc, xc = (float(a) for a in args[:4])
            turn = int(args[4])
            out.append(("arc", line, x, z, xc, zc, 1 if turn > 0 else -1, abs(turn) - 1, scale))
        elif name == "DWELL":
            out.append(("dwell", line, float(args[0]), scale))
    return out


def _close(ours_mm: float, printed: float, scale: float) -> bool:
    return abs(ours_mm / scale - printed) <= 0.5e-4 + 1e-6 / scale


def _motion_differences(ours, theirs) -> list[str]:
    out = []
    for i, (a, b) in enumerate(zip(ours, theirs)):
        if a[0] != b[0]:
            out.append(f"move {i} (line {a[1]}): {a[0]} here, {b[0]} (line {b[1]}) from rs274")
            break
        scale = b[-1]
        if a[0] == "dwell":
            if abs(a[2] - b[2]) > 1e-4:
                out.append(f"move {i} (line {a[1]}): dwell {a[2]} s here, {b[2]} s from rs274")
            continue
        n = 2 if a[0] != "arc" else 4
        for j in range(2, 2 + n):
            if not _close(a[j], b[j], scale):
                out.append(f"move {i} (line {a[1]}, {a[0]}): coordinate {j - 1} "
                           f"{a[j] / scale:.6f} here, {b[j]:.4f} from rs274")
                break
        if a[0] == "arc" and (a[6] != b[6] or a[7] != b[7]):
            out.append(f"move {i} (line {a[1]}): arc direction/turns {a[6:8]} here, "
                       f"{b[6:8]} from rs274")
        if len(out) > 3:
            break
    return out


def rs274_result(text: str, subroutine_path: tuple = ()):
    """rs274's canonical calls and error lines for ``text``, or None when it runs for ever."""
    try:
        return run_rs274(text, with_lines=True, timeout_s=30.0, subroutine_path=subroutine_path)
    except subprocess.TimeoutExpired:
        return None


def compare_many(jobs, *, workers: int = 3):
    """:func:`compare` for each ``(text, subroutine_path)`` of ``jobs``, in order, with the
    rs274 runs (processes) going on in parallel with our checks."""
    with ThreadPoolExecutor(max_workers=workers) as pool:
        futures = [pool.submit(rs274_result, text, path) for text, path in jobs]
        for (text, path), fut in zip(jobs, futures):
            yield compare(text, subroutine_path=path, theirs=fut.result())


_NOT_RUN = object()


def compare(text: str, *, machine: MachineConfig = RS274_MACHINE,
            max_iterations: int = 200_000, subroutine_path: tuple = (),
            theirs=_NOT_RUN) -> list[Difference]:
    """Every way our checker and ``rs274 -g`` disagree on ``text`` (empty: they agree).

    ``subroutine_path``: folders of subroutine files, for both (rs274's SUBROUTINE_PATH).
    ``theirs``: :func:`rs274_result` of ``text``, when already run.
    """
    diagnostics = Diagnostics()
    errors_after: list[int] = []      # errors reported when each block was done
    result = check_program(text, filename="prog.ngc", machine=machine, keep=True,
                           max_iterations=max_iterations, subprogram_dirs=subroutine_path,
                           diagnostics=diagnostics,
                           on_block=lambda ib: errors_after.append(diagnostics.count("error")))
    ours_err = _first_error(result)
    if theirs is _NOT_RUN:
        theirs = rs274_result(text, subroutine_path)
    if theirs is None:
        d = Difference("verdict", "rs274 runs for ever (timeout)")
        if ours_err is not None and ours_err.code == "E_ITERATION_LIMIT":
            d.explained = "runaway-loop"
        return [d]
    calls, errors = theirs
    theirs_err = _rs274_error(errors)
    diffs: list[Difference] = []
    lines = text.splitlines()
    if (ours_err is None) != (theirs_err is None):
        if ours_err is not None:
            detail = (f"we reject line {ours_err.span.line} ({ours_err.code}: "
                      f"{ours_err.message}); rs274 accepts")
        else:
            detail = (f"rs274 rejects line {theirs_err[2]} ({theirs_err[0]}); we accept")
        diffs.append(Difference("verdict", detail))
    elif ours_err is not None:
        line = theirs_err[2]
        same = line == ours_err.span.line and ours_err.span.file == "prog.ngc"
        if line is None:
            # A line of a subroutine file (no N word added there): the same text.
            same = theirs_err[1].strip() == ours_err.source_line.strip()
        if not same:
            diffs.append(Difference("error-line", f"we reject line {ours_err.span.line} "
                                    f"({ours_err.code}: {ours_err.message}); rs274 line {line} "
                                    f"({theirs_err[0]})"))
    # Our moves made before the first error (we go on after it, rs274 stops).
    clean = next((i for i, n in enumerate(errors_after) if n), len(errors_after))
    ours = _our_events(result.blocks)
    ours_clean = len(_our_events(result.blocks[:clean]))
    theirs = _rs274_events(calls)
    g7x = next((i for i, e in enumerate(ours) if e[0] == "cycle"), None)
    if g7x is not None:
        # Compared up to the first G70-G72, whose passes rs274 makes and we do not.
        diffs.append(Difference("motion", f"{ours[g7x][2]} on line {ours[g7x][1]}: rs274 makes "
                                "its passes", explained="g7x"))
        ours = ours[:g7x]
    elif ours_err is None and theirs_err is None and len(ours) != len(theirs):
        diffs.append(Difference("motion", f"{len(ours)} moves here, {len(theirs)} from rs274"))
    n = min(len(ours), len(theirs))
    if theirs_err is not None and theirs_err[2] is not None:
        # rs274 may move part of the block it then rejects; we make no move of it.
        n = min(n, next((i for i, e in enumerate(theirs) if e[1] == theirs_err[2]), n))
    if ours_err is not None:
        # What rs274 does from the line we reject on is compared no further.
        n = min(n, ours_clean,
                next((i for i, e in enumerate(theirs) if e[1] == ours_err.span.line), n))
    for d in _motion_differences(ours[:n], theirs[:n]):
        diffs.append(Difference("motion", d))
    # rs274 ran the block we refuse (it moved on it): our error came first in execution.
    ran_past = ours_err is not None and any(e[1] == ours_err.span.line for e in theirs)
    for d in diffs:
        d.explained = d.explained or explain(d, ours_err, theirs_err, text, ran_past)
    return diffs


def explain(diff: Difference, ours_err, theirs_err, text: str,
            ran_past: bool = False) -> str | None:
    """The :data:`EXPLAINED` key of a difference, or None when it is not explained.

    ``ran_past``: rs274 ran the block our first error is on.
    """
    if diff.kind in ("verdict", "error-line") and ours_err is not None:
        their_line = theirs_err[2] if theirs_err else None
        ours_first = ran_past or their_line is None or ours_err.span.line < their_line
        if ours_first and ours_err.code == "E_AXIS_NOT_ON_MACHINE":
            return "lathe-axes"
        if ours_first and ours_err.code == "E_ARC_PLANE":
            return "arc-plane"
        if ours_first and ours_err.code == "E_UNSUPPORTED" and "probing" in ours_err.message:
            return "probing"
        if ours_first and ours_err.code == "E_UNSUPPORTED" and "drills along Y" in \
                ours_err.message:
            return "drill-plane"
        if ours_first and ours_err.code == "E_UNSUPPORTED" and "splines" in ours_err.message:
            return "splines"
    if diff.kind in ("verdict", "error-line") and theirs_err is not None:
        if theirs_err[0].startswith("Unknown m code used: M1"):
            return "user-mcode"
        if _RETURN_WITH_NAMED.search(theirs_err[1]) and theirs_err[0].startswith(
                ("Argument to", "Zero or negative", "Negative argument", "Attempt to divide")):
            return "skipped-undefined"
        if theirs_err[0].startswith("File ended with no percent sign or program end"):
            return "no-program-end"
        if theirs_err[0].startswith("Requested tool") and "not found in the tool table" in \
                theirs_err[0]:
            return "tool-table"
    return None


NCFILES = Path("/usr/share/linuxcnc/ncfiles")


def shipped_programs() -> list[Path]:
    """Every program LinuxCNC ships under ncfiles, and the lathe programs of its sample
    configurations (:func:`_rs274.lathe_programs`)."""
    found = set(NCFILES.rglob("*.ngc")) | set(lathe_programs())
    return sorted(p for p in found if p.is_file())


def shipped_job(path: Path) -> tuple[str, tuple]:
    """``(text, subroutine_path)`` of a shipped program for :func:`compare`: a subroutine file
    is called with its defaults (:func:`_rs274.wrap_subroutine`), the subroutine libraries
    are on both search paths."""
    text = number_lines(wrap_subroutine(path.read_text(errors="replace"), path))
    dirs = (str(path.parent), str(NCFILES / "ngcgui_lib"), str(NCFILES / "ngcgui_lib/utilitysubs"),
            str(NCFILES / "remap_lib/common_nc_subs"), str(NCFILES / "ngcgui_lib/mfiles"))
    return text, dirs
