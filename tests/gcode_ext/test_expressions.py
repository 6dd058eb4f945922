"""Tests of gcode_ext.expressions through the parser: precedence and rs274ngc semantics.

Expected values were checked with LinuxCNC's own `rs274 -g` (Debian bookworm linuxcnc-uspace)
where noted.
"""

import math

import pytest

from gcode_ext.expressions import EvalError, value
from gcode_ext.parameters import Parameters
from gcode_ext.parser import LineParser

LC = LineParser("linuxcnc")
FA = LineParser("fanuc")


def ev(expr, params=None, parser=LC):
    pl = parser.parse(f"X{expr}")
    assert pl.error is None, pl.error
    return value(pl.words[0][1], params or Parameters(parser.dialect))


@pytest.mark.parametrize("expr,expected", [
    ("[2**3**2]", 64.0),            # left-associative (rs274: 64)
    ("[-2**2]", 4.0),               # unary minus binds to the value (rs274: 4)
    ("[-7 mod 3]", 2.0),            # non-negative remainder (rs274: 2)
    ("[1 + 2 eq 3 and 1]", 1.0),    # AND lowest, comparisons below + (rs274: 1)
    ("[round[-2.5]]", -3.0),        # half away from zero (rs274: -3)
    ("[fix[-2.5]]", -3.0), ("[fup[-2.5]]", -2.0),
    ("[1 + 2 * 3]", 7.0), ("[[1 + 2] * 3]", 9.0), ("[10 / 4]", 2.5),
    ("[2 * 3 ** 2]", 18.0), ("[1 - 2 - 3]", -4.0),
    ("[1 lt 2 or 0]", 1.0), ("[1 xor 1]", 0.0), ("[0 xor 3]", 1.0),
    ("[1 eq 1.00005]", 1.0), ("[1 ne 1.001]", 1.0), ("[2 ge 2]", 1.0), ("[2 gt 2]", 0.0),
    ("[sin[30]]", 0.5), ("[cos[60]]", 0.5), ("[tan[45]]", 1.0), ("[asin[1]]", 90.0),
    ("[acos[0]]", 90.0), ("[atan[1]/[-1]]", 135.0), ("[sqrt[16]]", 4.0),
    ("[abs[-3]]", 3.0), ("[exp[0]]", 1.0), ("[ln[exp[2]]]", 2.0), ("-[1+1]", -2.0),
    ("sin[90]", 1.0),
])
def test_linuxcnc_values(expr, expected):
    assert ev(expr) == pytest.approx(expected, abs=1e-9)


@pytest.mark.parametrize("expr,code", [
    ("[1/0]", "E_DIV_ZERO"), ("[3 mod 0]", "E_DIV_ZERO"), ("[sqrt[-1]]", "E_DOMAIN"),
    ("[ln[0]]", "E_DOMAIN"), ("[acos[2]]", "E_DOMAIN"), ("[asin[-1.5]]", "E_DOMAIN"),
    ("[-2**0.5]", "E_NEGATIVE_POWER"), ("[exp[1000]]", "E_NOT_A_NUMBER"),
    ("[0**-1]", "E_DIV_ZERO"), ("#<nope>", "E_UNDEFINED_PARAM"), ("#0", "E_PARAM_RANGE"),
    ("#5602", "E_PARAM_RANGE"), ("#1.5", "E_NON_INTEGER"),
])
def test_linuxcnc_errors_carry_code_and_columns(expr, code):
    with pytest.raises(EvalError) as info:
        ev(expr)
    assert info.value.code == code
    assert 2 <= info.value.column < info.value.end_column <= len(expr) + 2


def test_error_span_is_the_failing_subexpression():
    pl = LC.parse("G1 X[1 + [2 / 0]]")
    with pytest.raises(EvalError) as info:
        value(pl.words[1][1], Parameters())
    assert (info.value.column, info.value.end_column) == (11, 16)  # '2 / 0'


def test_parameters_and_indirection():
    p = Parameters()
    p[1] = 2.0
    p[2] = 7.0
    p["r"] = 1.5
    assert ev("#1", p) == 2.0 and ev("##1", p) == 7.0 and ev("#[#1 - 1]", p) == 2.0
    assert ev("[#<r> * 2]", p) == 3.0 and ev("-#<r>", p) == -1.5
    assert ev("[exists[#<r>]]", p) == 1.0 and ev("[exists[#<q>]]", p) == 0.0


def test_fanuc_precedence_and_vacant():
    p = Parameters("fanuc")
    assert ev("[1+2*3]", parser=FA) == 7.0
    assert ev("[5 AND 3]", parser=FA) == 1.0          # bitwise
    assert ev("[4 OR 1]", parser=FA) == 5.0
    assert ev("[-7 MOD 3]", parser=FA) == -1.0        # sign of the dividend
    assert ev("[#1 EQ #0]", p, FA) == 1.0             # vacant equals only vacant
    assert ev("[#1 EQ 0]", p, FA) == 0.0
    assert ev("[#1 + 2]", p, FA) == 2.0               # vacant is 0 in arithmetic
    assert ev("[POW[2,10]]", parser=FA) == 1024.0
    assert ev("[ATAN[1,1]]", parser=FA) == pytest.approx(45.0)
    assert ev("[BCD[12]]", parser=FA) == 18.0 and ev("[BIN[18]]", parser=FA) == 12.0
    assert value(FA.parse("X#1").words[0][1], p) is None


def test_constants_are_folded_but_errors_deferred():
    assert type(LC.parse("X[1 + 2 * sin[30]]").words[0][1]) is float
    assert callable(LC.parse("X[1 / 0]").words[0][1])
    assert math.isclose(ev("[1 + 2 * sin[30]]"), 2.0)


@pytest.mark.parametrize("name,deg,rs274", [
    ("tan", 90, -39867976298117103616.0), ("tan", -90, 39867976298117103616.0),
    ("tan", 270, -5444589336769236992.0), ("sin", 180, -5.0165576127e-20),
    ("cos", 90, -2.5082788063e-20), ("sin", 360, 1.00331152253e-19)])
def test_trigonometry_at_right_angles_is_rs274s_long_double(name, deg, rs274):
    # rs274 -g prints these (DEBUG of TAN[90], SIN[180]*1e24 ...): LinuxCNC computes in long
    # double, so a program comparing such a value takes the branch LinuxCNC takes.
    from gcode_ext.expressions import _apply
    assert _apply(name, float(deg), (1, 2)) == pytest.approx(rs274, rel=1e-10)
