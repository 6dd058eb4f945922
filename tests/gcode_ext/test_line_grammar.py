"""Tests of gcode_ext.line_grammar: the shipped LALR tables, their fallback, deep expressions."""

import subprocess
import sys

import pytest

from gcode_ext import line_grammar
from gcode_ext.parser import LineParser


def test_shipped_tables_are_made_from_this_grammar():
    # Editing rs274.lark without `python -m gcode_ext.line_grammar` fails here (the checker
    # still works, building the tables from the .lark file on every start).
    assert line_grammar.tables_current()


def test_stale_tables_fall_back_to_the_grammar_file(tmp_path, monkeypatch):
    stale = tmp_path / "rs274.tables.pickle"
    stale.write_bytes(b"not a pickle")
    monkeypatch.setattr(line_grammar, "TABLES_PATH", str(stale))
    monkeypatch.setattr(line_grammar, "_LARK", None)
    assert not line_grammar.tables_current()
    lark = line_grammar.grammar()
    assert lark.parse("g1x[1+#2]", start="lcnc_line").data == "lcnc_line"
    # Writing the tables makes them current again.
    line_grammar.write_tables(str(stale))
    assert line_grammar.tables_current()
    monkeypatch.setattr(line_grammar, "_LARK", None)
    assert line_grammar.grammar().parse("#1=sin[30]", start="fanuc_line").data == "fanuc_line"


def test_plain_programs_never_load_lark():
    code = ("import sys\nfrom gcode_ext.check import check_program\n"
            "r = check_program('G21 G18\\nG0 X10 Z2 (c)\\nG1 Z-5 F100\\nM2\\n')\n"
            "assert r.ok\nprint('lark' in sys.modules)\n"
            "check_program('#1 = 2\\nG0 X#1\\nM2\\n')\nprint('lark' in sys.modules)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.split()
    assert out == ["False", "True"]


def test_a_sum_of_ten_thousand_terms():
    from gcode_ext.parameters import Parameters
    p = LineParser("fanuc")
    params = Parameters("fanuc")
    params.assign(101, 0.5)
    pl = p.parse("G0 X[" + "+".join(["#101"] * 10_000) + "]")
    assert pl.error is None
    assert pl.words[1][1](params) == pytest.approx(5000.0)
    pl = p.parse("G0 X[" + "+".join(["1"] * 10_000) + "]")
    assert pl.words[1][1] == 10_000.0


def test_linuxcnc_lines_longer_than_rs274_reads_are_an_error():
    p = LineParser("linuxcnc")
    assert p.parse("G0 X1 (" + "a" * 244 + ")").error is None   # 252 characters
    err = p.parse("G0 X1 (" + "a" * 245 + ")").error            # 253: "Command too long"
    assert err[0] == "E_LINE_TOO_LONG" and err[2] == 253
