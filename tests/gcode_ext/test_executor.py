"""Tests of gcode_ext.executor: LinuxCNC control flow, laziness, streaming, diagnostics."""

import pathlib

import pytest

from gcode_ext.errors import Diagnostics
from gcode_ext.executor import LineStore, execute
from gcode_ext.parameters import Parameters

DATA = pathlib.Path(__file__).parent / "data"


def run(text, **kw):
    d = Diagnostics()
    blocks = list(execute(text, filename="t.ngc", dialect=kw.pop("dialect", "linuxcnc"),
                          diagnostics=d, **kw))
    return blocks, d


def xs(blocks, letter="X"):
    return [b.get(letter) for b in blocks if b.get(letter) is not None]


def test_assignments_take_effect_after_the_line():
    blocks, d = run("#1=1\n#1=2 #2=#1 G1 X#1\nG1 X#2\nM2")
    assert xs(blocks) == [1.0, 1.0] and not d.has_errors


def test_sub_call_arguments_locals_and_return_value():
    prog = """o<add> sub
  #<t> = [#1 + #2]
o<add> endsub [#<t>]
#1 = 100
o<add> call [2] [3]
G1 X#<_value> Z#1
M2"""
    blocks, d = run(prog)
    assert (blocks[0].get("X"), blocks[0].get("Z")) == (5.0, 100.0) and not d.has_errors


def test_forward_call_to_a_sub_defined_later():
    blocks, d = run("o100 call [7]\nM2\no100 sub\nG1 X#1\no100 endsub\n")
    assert [b.call_depth for b in blocks] == [1, 0] and xs(blocks) == [7.0]


def test_if_elseif_else():
    prog = """o1 if [#1 EQ 1]
G1 X1
o1 elseif [#1 EQ 2]
G1 X2
o1 else
G1 X3
o1 endif
M2"""
    for value, expected in ((1, 1.0), (2, 2.0), (5, 3.0)):
        p = Parameters()
        p[1] = float(value)
        blocks, _ = run(prog, params=p)
        assert xs(blocks) == [expected]


def test_loops_break_continue_repeat_do():
    prog = """#1 = 0
o10 while [#1 LT 10]
  #1 = [#1 + 1]
  o11 if [#1 EQ 2]
    o10 continue
  o11 endif
  o12 if [#1 EQ 5]
    o10 break
  o12 endif
  G1 X#1
o10 endwhile
o20 repeat [2]
  G1 Z1
o20 endrepeat
#2 = 0
o30 do
  #2 = [#2 + 1]
  G1 Y#2
o30 while [#2 LT 3]
M2"""
    blocks, d = run(prog)
    assert xs(blocks) == [1.0, 3.0, 4.0]
    # The break out of o10 stops o30's first loop-back, as in LinuxCNC 2.9 (rs274ngc keeps
    # its "doing break" flag past the loop; rs274 -g prints Y1 only).
    assert xs(blocks, "Z") == [1.0, 1.0] and xs(blocks, "Y") == [1.0]
    assert all(b.in_loop for b in blocks[:-1]) and not blocks[-1].in_loop
    assert not d.has_errors
    blocks, _ = run(prog.replace("o10 break", "o10 continue"))
    assert xs(blocks, "Y") == [1.0, 2.0, 3.0]


def test_return_from_inside_an_if():
    prog = """o1 sub
o2 if [#1 GT 0]
o2   return [1]
o2 endif
o1 endsub [2]
o1 call [1]
G1 X#<_value>
o1 call [0]
G1 X#<_value>
M2"""
    blocks, d = run(prog)
    assert xs(blocks) == [1.0, 2.0] and not d.has_errors


def test_runaway_loop_hits_the_iteration_cap():
    blocks, d = run("o1 while [1]\nG1 X1\no1 endwhile\nM2", max_iterations=50)
    assert len(blocks) == 51 and d.codes() == ["E_ITERATION_LIMIT"]
    assert d.items[0].span.line == 3


def test_recursion_depth_is_capped():
    blocks, d = run("o1 sub\no1 call\no1 endsub\no1 call\nM2")
    assert "E_CALL_DEPTH" in d.codes()


def test_external_sub_and_structure_errors():
    _, d = run("o<elsewhere> call\nM2")
    assert d.codes() == ["E_EXTERNAL_SUB"] and "elsewhere.ngc" in d.items[0].message
    _, d = run("o1 endwhile\no2 if [1]\nG1 X1\nM2")
    assert d.codes()[0] == "E_OWORD_MISMATCH"
    _, d = run("o1 sub\nG1 X1\n")
    assert "E_UNTERMINATED" in d.codes()


def test_program_end_and_percent_framing():
    blocks, d = run("%\nG1 X1\n%\nG1 X2\n")
    assert xs(blocks) == [1.0] and not d.items
    blocks, d = run("G1 X1\nM30\nG1 X2\n")
    assert xs(blocks) == [1.0] and not d.items
    _, d = run("G1 X1\n")
    assert d.codes() == ["W_NO_PROGRAM_END"] and not d.has_errors


def test_messages_debug_substitution_and_abort():
    prog = "#<r> = 2.5\n(MSG, r is #<r>)\n(DEBUG, r is #<r> #1)\n(ABORT, stop #<r>)\nG1 X1\nM2"
    blocks, d = run(prog)
    msgs = [b.messages[0][:2] for b in blocks]
    assert msgs == [("MSG", " r is #<r>"), ("DEBUG", " r is 2.500000 0.000000"),
                    ("ABORT", " stop 2.500000")]
    assert d.codes() == ["E_ABORT"]


def test_block_delete_switch():
    prog = "/G1 X1\n/#1=5\nG1 X#1\nM2"
    on, _ = run(prog, block_delete=True)
    off, _ = run(prog)
    assert xs(on) == [0.0] and xs(off) == [1.0, 5.0] and off[0].block_delete


def test_evaluation_is_lazy_so_the_consumer_can_write_parameters():
    p = Parameters()
    d = Diagnostics()
    gen = execute("M66 P0 L3 Q1\nG1 X#5399\nM2", filename="t", dialect="linuxcnc",
                  diagnostics=d, params=p)
    first = next(gen)
    assert first.has("M", 66)
    p.set_system(5399, 42.0)
    assert next(gen).get("X") == 42.0


def test_errors_do_not_stop_the_run():
    blocks, d = run("G1 X[1/0]\no1 if [#<u>]\nG1 X1\no1 endif\nG1 X2\nM2")
    assert xs(blocks) == [2.0] and d.codes() == ["E_DIV_ZERO", "E_UNDEFINED_PARAM"]


def test_line_store_streams_from_an_iterable():
    lines = iter(["G0 X1\n", "G1 X2\r\n"])
    s = LineStore(lines)
    assert s.get(0) == "G0 X1" and s.count_read == 1
    assert s.get(1) == "G1 X2" and s.get(0) == "G0 X1" and s.get(5) is None


def test_spans_and_block_fields():
    blocks, _ = run("N5 G1 X[1 + 1] Z-2 (cut)\nM2")
    b = blocks[0]
    assert b.line_number == 5.0 and b.comments == ("cut",) and b.dialect == "linuxcnc"
    assert (b.span.line, b.span.column, b.span.end_column) == (1, 1, len(b.text) + 1)
    assert [(w.letter, w.span.column, w.span.end_column) for w in b.words] == \
        [("G", 4, 6), ("X", 7, 15), ("Z", 16, 19)]


def test_sample_program_runs_clean():
    d = Diagnostics()
    path = DATA / "linuxcnc_sub.ngc"
    with open(path) as fh:
        blocks = list(execute(fh, filename=str(path), dialect="linuxcnc", diagnostics=d))
    assert not d.items
    assert sum(1 for b in blocks if b.has("M", 150)) == 3
    assert blocks[-1].has("M", 30)


@pytest.mark.parametrize("path", sorted(pathlib.Path("/usr/share/linuxcnc/ncfiles").glob("*.ngc")))
def test_linuxcnc_shipped_programs_do_not_crash(path):
    d = Diagnostics()
    with open(path, encoding="utf-8", errors="surrogateescape") as fh:
        for _ in execute(fh, filename=path.name, dialect="linuxcnc", diagnostics=d,
                         max_iterations=2000):
            pass
    for item in d.items:
        assert item.span.line >= 1 and item.code


# ---------------------------------------------------------------- simple lines
from hypothesis import given, settings, strategies as st  # noqa: E402

from gcode_ext.executor import _SIMPLE  # noqa: E402
from gcode_ext.parser import LineParser  # noqa: E402


@settings(max_examples=300, deadline=None)
@given(st.lists(st.sampled_from(["G0", "G1", "G01", "g00", "G1.5", "G10", "X1", "x-2.5", "Z.5",
                                 "Z+3.", "F100", "f0.1", "X1 2", "(c)", "(msg,hi)", " ", "\t",
                                 "M3", "#1", "N10", "G 1", "X 1"]), max_size=6))
def test_simple_lines_are_read_as_the_grammar_reads_them(parts):
    line = " ".join(parts)
    m = _SIMPLE.fullmatch(line)
    if m is None or m.lastindex is None:
        return
    g, x, z, f = m.group(1, 2, 3, 4)
    pl = LineParser("linuxcnc").parse(line)
    assert pl.kind == "words" and pl.const and not pl.messages
    want = [("G", float(g))] if g is not None else []
    want += [(k, float(v)) for k, v in (("X", x), ("Z", z), ("F", f)) if v is not None]
    assert [(w[0], w[1]) for w in pl.words] == want


def test_a_subs_own_return_values_are_read_when_it_is_defined():
    # rs274 reads "o<s0> return [acos[2]]" while it skips the definition: an error although
    # nothing calls o<s0>; an o-word of another name on the way is not read.
    _, d = run("o<s0> sub\nG0 X1\no<s0> return [acos[2]]\no<s0> endsub\nG0 X5\nM2")
    assert [(x.code, x.span.line) for x in d.items] == [("E_DOMAIN", 3)]
    _, d = run("o<a> sub\no200 if [acos[3]]\no200 endif\no<a> endsub\nG0 X5\nM2")
    assert not d.items
