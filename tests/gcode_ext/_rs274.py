"""Test helpers: run LinuxCNC's standalone interpreter ``rs274`` and compare canonical motion.

``rs274 -g -t TOOLS -i INI FILE`` (Debian package ``linuxcnc-uspace``) prints one canonical
call per line, e.g. ``STRAIGHT_FEED(5.0000, 0.0000, -10.0000, ...)`` in the program's units
with 4 decimals; in the XZ plane ``ARC_FEED(z_end, x_end, z_centre, x_centre, turn, y, ...)``.
It exits 0 even after an error; an error is a line that is not a canonical call.  The tool
table has every tool with zero offsets, so that program coordinates do not depend on it.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import tempfile
from pathlib import Path

from gcode_ext.interpreter import MM_PER_INCH

RS274 = shutil.which("rs274")
LINUXCNC_DIRS = ("/usr/share/linuxcnc/ncfiles", "/usr/share/doc/linuxcnc/examples/sample-configs/sim/gmoccapy/lathe_configs",
                 "/usr/share/axis/images")
_CANON = re.compile(r"^\s*\d+\s+N(\S*)\s+([A-Z_0-9]+)\((.*)\)\s*$")


def lathe_programs() -> list[Path]:
    """The lathe programs the package ships (ncfiles lathe*, macros/lathe, ngcgui_lib/lathe,
    gmoccapy lathe_configs, axis-lathe.ngc)."""
    nc = Path("/usr/share/linuxcnc/ncfiles")
    found = sorted(nc.glob("lathe*.ngc")) + sorted((nc / "macros" / "lathe").glob("*.ngc")) \
        + sorted((nc / "ngcgui_lib" / "lathe").glob("*.ngc")) \
        + sorted(Path(LINUXCNC_DIRS[1]).glob("*.ngc")) + [Path("/usr/share/axis/images/axis-lathe.ngc")]
    return [p for p in found if p.is_file()]


def run_rs274(text: str, *, workdir: str | None = None, with_lines: bool = False,
              timeout_s: float = 120.0,
              subroutine_path: tuple = ()) -> tuple[list[tuple], list[str]]:
    """Run ``rs274`` on a program text; return (canonical calls, error lines).

    A call is ``(NAME, args)``, or ``(N, NAME, args)`` with ``with_lines`` (``N`` the block's
    N number as printed, ``.....`` without one).  The error lines are rs274's message and the
    text of the block it rejected.
    """
    tmp = workdir or tempfile.mkdtemp(prefix="rs274-")
    try:
        d = Path(tmp)
        (d / "tools.tbl").write_text("".join(f"T{n} P{n} ;\n" for n in range(1, 100)))
        path = ":".join([str(p) for p in subroutine_path] + [str(d)])
        (d / "lathe.ini").write_text("[RS274NGC]\nPARAMETER_FILE = sim.var\n"
                                     f"SUBROUTINE_PATH = {path}\nUSER_M_PATH = {path}\n"
                                     "[EMCIO]\nTOOL_TABLE = tools.tbl\n")
        (d / "prog.ngc").write_text(text)
        # rs274 keeps its tool table in $HOME/.tool.mmap, shared by every rs274 and LinuxCNC of
        # the user: concurrent runs (other test sessions) would swap tables under each other
        for _ in range(5):
            out = subprocess.run([RS274, "-g", "-t", "tools.tbl", "-i", "lathe.ini", "prog.ngc"],
                                 cwd=d, capture_output=True, text=True, timeout=timeout_s,
                                 stdin=subprocess.DEVNULL, errors="replace",
                                 env={**os.environ, "HOME": str(d)})
            # LinuxCNC 2.9's rs274 now and then dies of SIGBUS (exit 135) before it prints
            # its error; 0 and 1 are its answers.
            if out.returncode in (0, 1):
                break
        calls, errors = [], []
        for line in out.stdout.splitlines():
            if not line.strip() or line.strip() == "executing" or re.match(r"^T\d+ P\d+ .*;", line):
                continue
            m = _CANON.match(line)
            if m:
                name, raw = m.group(2), m.group(3)
                args = ([a.strip() for a in re.split(r"[ ,]+", raw.strip()) if a.strip()]
                        if name not in ("COMMENT", "MESSAGE") else [raw])
                calls.append((m.group(1), name, args) if with_lines else (name, args))
            else:
                errors.append(line)
        errors += [l for l in out.stderr.splitlines() if l.strip() and l.strip() != "executing"]
        if with_lines:
            # (PRINT, ...) goes to stderr too: the error is the last two lines, when rs274
            # says there was one (exit 1).
            errors = errors[-2:] if out.returncode == 1 else []
        return calls, errors
    finally:
        if workdir is None:
            shutil.rmtree(tmp, ignore_errors=True)


def rs274_motion(calls) -> list[tuple]:
    """Motion events from canonical calls, lengths in mm (X radius): ('rapid'|'feed', x, z),
    ('arc', x, z, xc, zc, turn), ('dwell', s)."""
    scale = 1.0
    events = []
    for name, args in calls:
        if name == "USE_LENGTH_UNITS":
            scale = MM_PER_INCH if "INCHES" in args[0] else 1.0
        elif name in ("STRAIGHT_TRAVERSE", "STRAIGHT_FEED", "STRAIGHT_PROBE"):
            kind = "rapid" if name == "STRAIGHT_TRAVERSE" else "feed"
            events.append((kind, float(args[0]) * scale, float(args[2]) * scale, scale))
        elif name == "ARC_FEED":
            z, x, zc, xc = (float(a) * scale for a in args[:4])
            events.append(("arc", x, z, xc, zc, int(args[4]), scale))
        elif name == "DWELL":
            events.append(("dwell", float(args[0])))
    return events


def rs274_speeds(calls) -> list[float]:
    """Programmed spindle speeds (SET_SPINDLE_SPEED), consecutive repeats dropped."""
    out = []
    for name, args in calls:
        if name == "SET_SPINDLE_SPEED":
            v = float(args[-1])
            if (out or v != 0.0) and (not out or abs(out[-1] - v) > 1e-3):
                out.append(v)
    return out


def our_motion(result) -> list[tuple]:
    """The same events from a :class:`gcode_ext.check.CheckResult`."""
    events = []
    for b in result.blocks:
        for m in b.moves:
            if m.kind in ("rapid",):
                events.append(("rapid", m.end[0], m.end[1]))
            elif m.kind in ("feed", "thread"):
                events.append(("feed", m.end[0], m.end[1]))
            elif m.kind == "arc":
                events.append(("arc", m.end[0], m.end[1], m.centre[0], m.centre[1], m.clockwise))
            elif m.kind == "dwell":
                events.append(("dwell", m.time_s))
    return events


def our_speeds(result) -> list[float]:
    """The spindle speed number in force (rpm in G97, surface speed in program units in G96),
    at each change, consecutive repeats dropped; M152/M153 blocks are not in rs274's input."""
    out = []
    for b in result.blocks:
        if b.skipped or any(op.kind.startswith("speed_") for op in b.ops):
            continue
        s = b.state
        v = s.surface_speed_m_per_min / (0.3048 if s.units == "G20" else 1.0) if s.css else s.rpm
        if (out or v != 0.0) and (not out or abs(out[-1] - v) > 1e-3):
            out.append(v)
    return out


def compare_motion(ours, theirs, *, tol_units: float = 1e-4) -> list[str]:
    """Differences between two event lists (empty when equal).  Positions are compared in the
    program's units to ``tol_units`` plus rs274's 4-decimal rounding."""
    problems = []
    if len(ours) != len(theirs):
        problems.append(f"{len(ours)} moves here, {len(theirs)} from rs274")
    for i, (a, b) in enumerate(zip(ours, theirs)):
        if a[0] != b[0]:
            problems.append(f"move {i}: {a[0]} here, {b[0]} from rs274")
            continue
        if a[0] == "dwell":
            if abs(a[1] - b[1]) > 1e-4:
                problems.append(f"move {i}: dwell {a[1]} s here, {b[1]} s from rs274")
            continue
        scale = b[-1]
        tol = (tol_units + 5e-5) * scale
        n = 2 if a[0] != "arc" else 4
        for j in range(1, 1 + n):
            if abs(a[j] - b[j]) > tol:
                problems.append(f"move {i} ({a[0]}): coordinate {j} {a[j]:.5f} mm here, "
                                f"{b[j]:.5f} mm from rs274")
                break
        if a[0] == "arc" and (a[5] != (b[5] < 0)):
            problems.append(f"move {i}: arc direction differs")
        if len(problems) > 10:
            break
    return problems


def wrap_subroutine(text: str, path: Path) -> str:
    """Make a subroutine file runnable: call it with its default arguments.

    Defaults come from ``; MACRODEFAULTS=`` (the macro tab of LinuxCNC's screens; ``true`` and
    ``false`` become ``1`` and ``0`` as the tab passes them), ``#n (=v ...)`` (ngcgui), or
    :data:`EXTRA_ARGS`.  Returns the text unchanged for a file that is not a subroutine.
    """
    m = re.search(r"^\s*o<([^>]+)>\s*sub\b", text, re.I | re.M)
    if not m:
        return text
    name = m.group(1)
    args = None
    d = re.search(r"MACRODEFAULTS\s*=\s*(.*)", text)
    if d:
        # LinuxCNC's macro tab (qtvcp/widgets/macro_widget.py) shows a default of true/false
        # as a check box and passes it as [1]/[0]; the interpreter itself has no TRUE/FALSE.
        args = [{"true": "1", "false": "0"}.get(a.strip().lower(), a.strip())
                for a in d.group(1).split(",")]
    elif path.stem in EXTRA_ARGS:
        args = EXTRA_ARGS[path.stem]
    else:
        found = re.findall(r"#(\d+)\s*\(\s*=\s*([-+0-9.]+)", text)
        if found:
            args = [v for _, v in sorted(found, key=lambda t: int(t[0]))]
    args = args or []
    lines = text.splitlines()
    end = max(i for i, l in enumerate(lines) if re.match(r"^\s*o<[^>]+>\s*endsub", l, re.I))
    body = "\n".join(lines[:end + 1])
    call = f"o<{name}> call " + " ".join(f"[{a}]" for a in args)
    return f"G18 G21 G8 G90\nG0 X20 Z5\n{body}\n{call}\nM2\n"


# Arguments for the gmoccapy lathe_configs subroutines that have no MACRODEFAULTS line (the
# same meaning as the macros/lathe files of the same name, metric).
EXTRA_ARGS = {
    "boring": ["10", "150", "0.5", "0.1", "-20", "0", "0", "1", "0"],
    "chamfer": ["30", "150", "0.5", "0.1", "-10", "2", "1", "45", "1", "0"],
    "drilling": ["6", "50", "0.1", "-20", "1", "1", "2", "1", "0"],
    "facing": ["30", "150", "0.5", "0.1", "0", "1", "0"],
    "grooving": ["10", "150", "0.05", "1", "0"],
    "radius": ["30", "150", "0.5", "0.1", "-10", "2", "1", "1", "0"],
    "threading": ["20", "100", "1", "1.5", "-20", "0", "0.8", "0.1", "1", "29", "1", "1"],
    "turning": ["20", "150", "0.5", "0.1", "-20", "0", "0", "1", "0"],
}
