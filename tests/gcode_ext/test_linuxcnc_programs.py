"""Acceptance on the lathe programs LinuxCNC ships (Debian package ``linuxcnc-uspace``).

1. Every program is accepted, or rejected with a diagnostic naming a construct we do not
   support (probing, an external subroutine file, an axis a 2-axis lathe does not have, ...),
   or rejected for a fault ``rs274`` rejects it for too (:data:`AS_RS274`).
2. Programs without canned cycles that we accept move exactly as ``rs274 -g`` says.

Subroutine files (macros, ngcgui) are run by calling them with their default arguments.
"""

import re
from pathlib import Path

import pytest

from gcode_ext.check import check_program

from _rs274 import (RS274, compare_motion, lathe_programs, our_motion, our_speeds, rs274_motion,
                    rs274_speeds, run_rs274, wrap_subroutine)

PROGRAMS = lathe_programs()
pytestmark = pytest.mark.skipif(not PROGRAMS or RS274 is None,
                                reason="linuxcnc-uspace is not installed (apt-get install linuxcnc-uspace)")

# Diagnostics that name a construct outside what we support, rather than a fault of the program.
UNSUPPORTED = {
    "E_UNSUPPORTED": "probing / splines",
    "E_EXTERNAL_SUB": "subroutine in another file",
    "E_AXIS_NOT_ON_MACHINE": "an axis a 2-axis lathe does not have",
}
# Faults of a program that rs274 reports too: our code -> rs274's message.
AS_RS274 = {"E_NON_INTEGER": "Non integer value for integer",
            "E_G76_WORDS": "In G76, K must be greater than J"}
_CANNED = re.compile(r"\bG\s*0*(7[0-6](\.\d)?|8[1-9]|73)\b", re.I)


def _ids(paths):
    return [f"{p.parent.name}/{p.name}" for p in paths]


def _text(path: Path) -> str:
    return wrap_subroutine(path.read_text(errors="replace"), path)


def test_programs_are_listed():
    names = {p.name for p in PROGRAMS}
    assert {"lathe_pawn.ngc", "axis-lathe.ngc", "turning.ngc", "lathe-g76.ngc"} <= names
    assert len(PROGRAMS) >= 25


@pytest.mark.parametrize("name", ["chamfer.ngc", "radius.ngc", "threading.ngc"])
def test_macro_tab_check_boxes_are_passed_as_numbers(name):
    # MACRODEFAULTS "true"/"false" are check boxes of LinuxCNC's macro tab, which calls the
    # subroutine with [1]/[0]: these macros are then accepted.
    path = Path("/usr/share/linuxcnc/ncfiles/macros/lathe") / name
    if not path.is_file():
        pytest.skip(f"{path} is not installed")
    text = _text(path)
    assert re.search(r"call( \[[-.0-9]+\])+\s*$", text.splitlines()[-2])
    result = check_program(text, filename=path.name, max_iterations=200_000)
    if name == "radius.ngc":
        # Its defaults give the tool number .015 (M6 T#6): rs274 rejects that too.
        assert result.diagnostics.codes() == ["E_NON_INTEGER"]
        assert "M6 T#6" in result.diagnostics.items[0].source_line
        assert run_rs274(text)[1][:2] == ["Non integer value for integer", "M6 T#6 G43"]
        return
    if name == "threading.ngc":
        # Its defaults give a thread depth K below the first cut J: rs274 rejects that too.
        errors = [d for d in result.diagnostics.items if d.severity == "error"]
        assert [d.code for d in errors] == ["E_G76_WORDS"]
        assert run_rs274(text)[1][0] == "In G76, K must be greater than J"
        return
    assert result.ok, result.diagnostics.format()
    assert result.summary()["moves"] > 0


@pytest.mark.parametrize("path", PROGRAMS, ids=_ids(PROGRAMS))
def test_accepted_or_rejected_naming_the_construct(path):
    result = check_program(_text(path), filename=path.name, max_iterations=200_000)
    errors = [d for d in result.diagnostics.items if d.severity == "error"]
    for d in errors:
        if d.code in AS_RS274:
            _, rs274_errors = run_rs274(_text(path))
            assert rs274_errors and rs274_errors[0] == AS_RS274[d.code], d.format()
            continue
        assert d.code in UNSUPPORTED, d.format()
        assert d.message


def _comparable(paths):
    out = []
    for p in paths:
        text = _text(p)
        if _CANNED.search(re.sub(r"\(.*?\)|;.*", "", text)):
            continue
        out.append(p)
    return out


COMPARABLE = _comparable(PROGRAMS)


def test_enough_programs_are_compared():
    assert len(COMPARABLE) >= 12


@pytest.mark.parametrize("path", COMPARABLE, ids=_ids(COMPARABLE))
def test_motion_equals_rs274(path):
    text = _text(path)
    result = check_program(text, filename=path.name, max_iterations=200_000)
    if not result.ok:
        pytest.skip("rejected (see test_accepted_or_rejected_naming_the_construct): "
                    + result.diagnostics.items[0].code)
    calls, errors = run_rs274(text)
    if errors and errors[0].startswith("File ended with no percent sign or program end"):
        # rs274 makes this an error after the last block; we warn (W_NO_PROGRAM_END).
        assert "W_NO_PROGRAM_END" in result.diagnostics.codes()
        errors = []
    assert not errors, errors
    ours, theirs = our_motion(result), rs274_motion(calls)
    assert compare_motion(ours, theirs) == []
    a, b = our_speeds(result), rs274_speeds(calls)
    assert len(a) == len(b) and all(x == pytest.approx(y, abs=1e-3) for x, y in zip(a, b))
