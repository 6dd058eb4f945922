"""Tests of gcode_ext.errors: formatting with caret, collection, JSON."""

import json

from gcode_ext.errors import Diagnostic, Diagnostics, GcodeError, caret_line
from gcode_ext.executor import execute
from gcode_ext.source import Span


def test_format_points_under_the_span():
    d = Diagnostic("error", "E_DIV_ZERO", "Attempt to divide by zero",
                   Span("p.ngc", 7, 5, 10), "G1 X[1/0]")
    lines = d.format().splitlines()
    assert lines[0] == "p.ngc:7:5: error: Attempt to divide by zero [E_DIV_ZERO]"
    assert lines[1] == "  G1 X[1/0]"
    assert lines[2] == "      ^~~~~"
    assert lines[2].index("^") == lines[1].index("[")


def test_caret_keeps_tabs_aligned():
    out = caret_line("\tG1 X?", Span("f", 1, 6, 7))
    assert out.splitlines()[1] == "  \t    ^"


def test_collector_counts_and_json():
    d = Diagnostics(max_items=2)
    for i in range(3):
        d.error("E_X", f"m{i}", Span("f", i + 1, 1, 2))
    d.note("N_Y", "n", Span("f", 9, 1, 2))
    assert d.has_errors and d.count("error") == 3 and d.count("note") == 1
    assert len(d.items) == 2 and d.dropped == 2
    data = json.loads(d.to_json())
    assert data[0]["line"] == 1 and data[0]["code"] == "E_X"


def test_gcode_error_show():
    e = GcodeError("E_SYNTAX", "bad", Span("f", 2, 3, 4))
    assert e.show("ab?").splitlines()[-1] == "    ^"
    assert isinstance(e, Exception) and "f:2:3" in str(e)


def test_every_error_of_a_run_is_reported_with_line_and_column():
    prog = "G1 X[1/0]\nG1 X#<nope>\nG1 X1 ?\nG1 X[foo[2]]\nG0 X0\nM2\n"
    d = Diagnostics()
    blocks = list(execute(prog, filename="e.ngc", dialect="linuxcnc", diagnostics=d))
    assert [b.span.line for b in blocks] == [5, 6]
    got = [(x.code, x.span.line, x.span.column) for x in d.items]
    assert got == [("E_DIV_ZERO", 1, 6), ("E_UNDEFINED_PARAM", 2, 5), ("E_BAD_CHAR", 3, 7),
                   ("E_UNKNOWN_FUNCTION", 4, 6)]
    assert all(x.source_line for x in d.items)


def test_the_same_problem_at_the_same_place_is_recorded_once():
    from gcode_ext.errors import Diagnostics
    from gcode_ext.source import Span
    d = Diagnostics()
    for _ in range(3):
        d.error("E_X", "bad", Span("f", 2, 1, 3))
        d.warning("W_X", "odd", Span("f", 2, 1, 3))
    d.error("E_X", "bad", Span("f", 3, 1, 3))
    assert d.codes() == ["E_X", "W_X", "E_X"] and d.repeats == 2   # repeated errors only


def test_a_loop_repeating_an_error_stops_the_check_with_a_note():
    from gcode_ext.check import MAX_REPEATED_REPORTS, check_program
    text = ("#1 = 0\no1 while [#1 LT 5000]\n#1 = [#1 + 1]\nG0 X1 X2\no1 endwhile\n"
            "o2 while [#1 LT 9000]\n#1 = [#1 + 1]\nG97 S800 M3\nG96 S100\nG97\no2 endwhile\nM2\n")
    r = check_program(text)
    assert r.diagnostics.codes() == ["E_WORD_REPEATED", "N_CHECK_STOPPED"]
    assert str(MAX_REPEATED_REPORTS) in r.diagnostics.items[1].message
    # A warning repeated in a loop is not a reason to stop.
    r = check_program(text.replace("G0 X1 X2", "G0 X1"))
    assert r.diagnostics.codes() == ["W_G97_NO_S"] and r.ok
