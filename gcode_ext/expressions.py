"""Expressions compiled into Python closures (never ``eval``).

The parser calls the builders below while it transforms a line's syntax tree.  Each builder
returns either a plain ``float`` (the sub-expression is constant and was folded) or a function
``f(params) -> float | None`` evaluated when the line is executed.  ``None`` is Fanuc's vacant
value.  Errors raise :class:`EvalError` carrying the columns of the offending sub-expression.

Semantics follow rs274ngc: operators are left-associative; ``EQ``/``NE`` compare within
0.0001; ``MOD`` returns a non-negative remainder; trigonometry is in degrees; ``ROUND`` rounds
half away from zero; ``FIX``/``FUP`` are floor/ceiling.  In the Fanuc dialect ``AND OR XOR``
are bitwise on integers (logical on 0/1 conditions) and ``MOD`` keeps the dividend's sign.

Examples
--------
>>> e = binop("+", 1.0, binop("*", 2.0, 3.0, (1, 2), "linuxcnc"), (1, 2), "linuxcnc")
>>> e
7.0
>>> f = binop("/", 1.0, numbered_param(2.0, (3, 5), "linuxcnc"), (1, 5), "linuxcnc")
>>> from gcode_ext.parameters import Parameters
>>> p = Parameters(); p[2] = 4.0
>>> value(f, p)
0.25
>>> p[2] = 0.0
>>> value(f, p)
Traceback (most recent call last):
...
gcode_ext.expressions.EvalError: Attempt to divide by zero
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable

from gcode_ext.parameters import ParameterError, Parameters

__all__ = ["EvalError", "Expr", "value", "is_const", "number", "unary", "binop", "func",
           "atan", "power", "exists", "numbered_param", "named_param", "compile_postfix",
           "MAX_CLOSURE_DEPTH", "FUNCTIONS", "FANUC_FUNCTIONS", "EQUAL_TOLERANCE"]

Expr = float | Callable[[Parameters], float | None]
Cols = tuple[int, int]

# rs274ngc TOLERANCE_EQUAL
EQUAL_TOLERANCE = 0.0001
FUNCTIONS = ("abs", "acos", "asin", "atan", "cos", "exp", "fix", "fup", "round", "ln", "sin",
             "sqrt", "tan", "exists")
FANUC_FUNCTIONS = ("abs", "acos", "asin", "atan", "cos", "exp", "fix", "fup", "round", "ln", "sin",
                   "sqrt", "tan", "bin", "bcd", "pow")
_DEG = math.pi / 180.0


class EvalError(Exception):
    """An expression could not be evaluated; ``column``/``end_column`` locate it (1-based)."""

    def __init__(self, code: str, message: str, column: int, end_column: int) -> None:
        super().__init__(message)
        self.code = code
        self.message = message
        self.column = column
        self.end_column = end_column


def is_const(e: Expr) -> bool:
    """True for a folded constant."""
    return type(e) is float


def value(e: Expr, params: Parameters) -> float | None:
    """Evaluate ``e`` against ``params``."""
    return e if type(e) is float else e(params)


def _z(v: float | None) -> float:
    return 0.0 if v is None else v


def _finite(x: float, cols: Cols) -> float:
    if x != x or x in (math.inf, -math.inf):
        raise EvalError("E_NOT_A_NUMBER", "Calculation resulted in 'not a number'", *cols)
    return x


def _fold(fn: Callable[[Parameters], float | None], *parts: Expr) -> Expr:
    """Evaluate now if every part is constant and nothing fails; else defer to run time."""
    if all(type(p) is float for p in parts):
        try:
            v = fn(None)  # constant sub-trees never touch the parameters
        except EvalError:
            return fn
        if v is not None:
            return float(v)
    return fn


def number(text: str) -> float:
    """A numeric literal (``'10.'``, ``'.5'``, ``'3'``)."""
    return float(text)


def unary(op: str, a: Expr, cols: Cols) -> Expr:
    """``+a`` or ``-a``."""
    if op == "+":
        return a
    if type(a) is float:
        return -a

    def neg(p):
        v = a(p)
        return None if v is None else -v
    return neg


def _arith(op: str, x: float, y: float, cols: Cols, fanuc: bool) -> float:
    if op == "+":
        return x + y
    if op == "-":
        return x - y
    if op == "*":
        return _finite(x * y, cols)
    if op == "/":
        if y == 0.0:
            raise EvalError("E_DIV_ZERO", "Attempt to divide by zero", *cols)
        return _finite(x / y, cols)
    if op == "mod":
        if y == 0.0:
            raise EvalError("E_DIV_ZERO", "Attempt to divide by zero (MOD 0)", *cols)
        r = math.fmod(x, y)
        if not fanuc and r < 0.0:
            r += abs(y)
        return r
    if op == "**":
        return _pow(x, y, cols)
    if op == "eq":
        return 1.0 if abs(x - y) < EQUAL_TOLERANCE else 0.0
    if op == "ne":
        return 0.0 if abs(x - y) < EQUAL_TOLERANCE else 1.0
    if op == "gt":
        return 1.0 if x > y else 0.0
    if op == "ge":
        return 1.0 if x >= y else 0.0
    if op == "lt":
        return 1.0 if x < y else 0.0
    if op == "le":
        return 1.0 if x <= y else 0.0
    if fanuc:
        xi, yi = int(round(x)), int(round(y))
        if op == "and":
            return float(xi & yi)
        if op == "or":
            return float(xi | yi)
        if op == "xor":
            return float(xi ^ yi)
    else:
        if op == "and":
            return 0.0 if (x == 0.0 or y == 0.0) else 1.0
        if op == "or":
            return 1.0 if (x != 0.0 or y != 0.0) else 0.0
        if op == "xor":
            return 1.0 if ((x == 0.0) != (y == 0.0)) else 0.0
    raise EvalError("E_SYNTAX", f"unknown operator {op!r}", *cols)


def _pow(x: float, y: float, cols: Cols) -> float:
    if x < 0.0 and y != math.floor(y):
        raise EvalError("E_NEGATIVE_POWER", "Attempt to raise negative to non integer power",
                        *cols)
    if x == 0.0 and y < 0.0:
        raise EvalError("E_DIV_ZERO", "Attempt to divide by zero (0 to a negative power)", *cols)
    try:
        return _finite(math.pow(x, y), cols)
    except OverflowError:
        raise EvalError("E_NOT_A_NUMBER", "Calculation resulted in 'not a number'",
                        *cols) from None


def _vacant_equal(op: str, x: float | None, y: float | None) -> float:
    # Fanuc: vacant equals only vacant, so "#1 EQ #0" tests whether #1 is set.
    if x is None or y is None:
        same = x is None and y is None
    else:
        same = abs(x - y) < EQUAL_TOLERANCE
    return 1.0 if same == (op == "eq") else 0.0


def binop(op: str, a: Expr, b: Expr, cols: Cols, dialect: str) -> Expr:
    """``a op b`` with ``op`` in ``** * / mod + - eq ne gt ge lt le and or xor``."""
    fanuc = dialect == "fanuc"
    if fanuc and op in ("eq", "ne"):
        def cmp(p):
            return _vacant_equal(op, a if type(a) is float else a(p),
                                 b if type(b) is float else b(p))
        return _fold(cmp, a, b)
    if type(a) is float and type(b) is float:
        try:
            return _arith(op, a, b, cols, fanuc)
        except EvalError:
            pass
    if fanuc:
        def fn(p):
            x = a if type(a) is float else a(p)
            y = b if type(b) is float else b(p)
            return _arith(op, _z(x), _z(y), cols, True)
        return fn
    if op == "+" and type(b) is float:
        return lambda p: a(p) + b
    if op == "-" and type(b) is float:
        return lambda p: a(p) - b

    def fn(p):
        x = a if type(a) is float else a(p)
        y = b if type(b) is float else b(p)
        return _arith(op, x, y, cols, False)
    return fn


def _apply(name: str, x: float, cols: Cols) -> float:
    if name == "abs":
        return abs(x)
    if name in ("sin", "cos", "tan"):
        q = x / 90.0
        if abs(q - round(q)) < 1e-12:
            return _trig_at_right_angle(name, x)
        if name == "sin":
            return math.sin(x * _DEG)
        if name == "cos":
            return math.cos(x * _DEG)
        return _finite(math.tan(x * _DEG), cols)
    if name == "asin":
        if not -1.0 <= x <= 1.0:
            raise EvalError("E_DOMAIN", "Argument to asin out of range", *cols)
        return math.asin(x) / _DEG
    if name == "acos":
        if not -1.0 <= x <= 1.0:
            raise EvalError("E_DOMAIN", "Argument to acos out of range", *cols)
        return math.acos(x) / _DEG
    if name == "sqrt":
        if x < 0.0:
            raise EvalError("E_DOMAIN", "Negative argument to sqrt", *cols)
        return math.sqrt(x)
    if name == "ln":
        if x <= 0.0:
            raise EvalError("E_DOMAIN", "Zero or negative argument to ln", *cols)
        return math.log(x)
    if name == "exp":
        try:
            return _finite(math.exp(x), cols)
        except OverflowError:
            raise EvalError("E_NOT_A_NUMBER", "Calculation resulted in 'not a number'",
                            *cols) from None
    if name == "fix":
        return float(math.floor(_finite(x, cols)))
    if name == "fup":
        return float(math.ceil(_finite(x, cols)))
    if name == "round":
        _finite(x, cols)
        return float(math.floor(x + 0.5)) if x >= 0.0 else -float(math.floor(-x + 0.5))
    if name == "bin":  # Fanuc: BCD -> binary
        n, out, scale = int(abs(x)), 0, 1
        while n:
            out += (n & 0xF) * scale
            n >>= 4
            scale *= 10
        return float(out)
    if name == "bcd":  # Fanuc: binary -> BCD
        n, out, shift = int(abs(x)), 0, 0
        while n:
            out |= (n % 10) << shift
            n //= 10
            shift += 4
        return float(out)
    raise EvalError("E_UNKNOWN_FUNCTION", f"Unknown function {name.upper()}", *cols)


# rs274ngc computes SIN COS TAN in long double: sin((x * M_PIl) / 180) with M_PIl the 64-bit
# significand of pi.  At right angles that is not 0 or infinite, and it is not what double
# arithmetic gives either (TAN[90] is -3.99e19, SIN[180] -5.0e-20): both steps are done
# exactly here, so that a program comparing such a value takes the branch LinuxCNC takes.
@functools.cache
def _exact_pi():
    # fractions (and decimal under it) are imported by the first right angle, not by `check`.
    from fractions import Fraction
    return (Fraction, Fraction(0xC90FDAA22168C235, 1 << 62),     # M_PIl
            Fraction("3.14159265358979323846264338327950288419716939937510582097494459230781"))


def _round_long_double(q):
    """``q`` (a Fraction) rounded to a 64-bit significand, to nearest even (x87 long double)."""
    if q == 0:
        return q
    Fraction = _exact_pi()[0]
    sign, q = (-1, -q) if q < 0 else (1, q)
    shift = 63 - (q.numerator.bit_length() - q.denominator.bit_length())
    scaled = q * Fraction(2) ** shift
    while scaled >= 1 << 64:
        scaled, shift = scaled / 2, shift - 1
    while scaled < 1 << 63:
        scaled, shift = scaled * 2, shift + 1
    return sign * Fraction(round(scaled)) / Fraction(2) ** shift


def _trig_at_right_angle(name: str, x: float) -> float:
    Fraction, pi_long_double, pi = _exact_pi()
    r = _round_long_double(_round_long_double(Fraction(x) * pi_long_double) / 180)
    k = round(float(r) / (math.pi / 2))
    d = r - k * pi / 2                        # tiny: sin(k pi/2 + d) = s + c d
    s_k, c_k = (0, 1, 0, -1)[k % 4], (1, 0, -1, 0)[k % 4]
    sin, cos = s_k + c_k * d, c_k - s_k * d
    if name == "sin":
        return float(sin)
    if name == "cos":
        return float(cos)
    return float(sin / cos)


def func(name: str, a: Expr, cols: Cols, dialect: str) -> Expr:
    """``NAME[a]`` for the one-argument functions."""
    fanuc = dialect == "fanuc"
    if type(a) is float:
        try:
            return _apply(name, a, cols)
        except EvalError:
            return lambda p: _apply(name, a, cols)
    if fanuc:
        return lambda p: _apply(name, _z(value(a, p)), cols)
    return lambda p: _apply(name, a(p), cols)


def atan(a: Expr, b: Expr, cols: Cols) -> Expr:
    """``ATAN[a]/[b]`` (or Fanuc ``ATAN[a,b]``): atan2 in degrees."""
    def fn(p):
        return math.atan2(_z(value(a, p)), _z(value(b, p))) / _DEG
    return _fold(fn, a, b)


def power(a: Expr, b: Expr, cols: Cols) -> Expr:
    """Fanuc ``POW[a,b]``."""
    def fn(p):
        return _pow(_z(value(a, p)), _z(value(b, p)), cols)
    return _fold(fn, a, b)


def exists(name: str) -> Expr:
    """``EXISTS[#<name>]``: 1.0 when the named parameter is set."""
    return lambda p: 1.0 if p.exists(name) else 0.0


def numbered_param(index: Expr, cols: Cols, dialect: str) -> Callable[[Parameters], float | None]:
    """``#index`` (``index`` may itself be an expression, ``##1``)."""
    if type(index) is float:
        try:
            i = _RANGE[dialect].check_index(index)
        except ParameterError as exc:
            err = EvalError(exc.code, exc.message, *cols)

            def bad(p):
                raise err
            return bad
        return lambda p: p.numbered(i)

    def fn(p):
        return _read_numbered(p, index(p), cols)
    return fn


def _read_numbered(p: Parameters, i: float | None, cols: Cols) -> float | None:
    try:
        return p.numbered(p.check_index(0.0 if i is None else i))
    except ParameterError as exc:
        raise EvalError(exc.code, exc.message, *cols) from None


def named_param(name: str, cols: Cols) -> Callable[[Parameters], float]:
    """``#<name>`` (``name`` normalized: no brackets, no blanks, lower case)."""
    return lambda p: _read_named(p, name, cols)


def _read_named(p: Parameters, name: str, cols: Cols) -> float:
    try:
        return p.named(name)
    except ParameterError as exc:
        if name.startswith(("_hal[", "_ini[")):
            raise EvalError("E_UNSUPPORTED", f"#<{name}> reads a live HAL pin or INI value of "
                            "a running LinuxCNC: not supported by the checker", *cols) from None
        raise EvalError(exc.code, exc.message, *cols) from None


_RANGE = {"linuxcnc": Parameters("linuxcnc"), "fanuc": Parameters("fanuc")}


# ---------------------------------------------------------------------------------- postfix
# Deeper than this, an expression is evaluated by a loop over its postfix form instead of by
# nested closures, so that no program can exhaust Python's recursion limit (a Fanuc line may
# hold a sum of 10,000 terms, or functions nested 1,000 deep).
MAX_CLOSURE_DEPTH = 64


def compile_postfix(items: list[tuple], dialect: str) -> Expr:
    """Compile an expression given in postfix order into a constant or a closure.

    Parameters
    ----------
    items : list of tuple
        The expression's operations, operands first: ``("num", v)``, ``("neg",)``,
        ``("bin", op, cols)``, ``("func", name, cols)``, ``("atan", cols)``, ``("pow", cols)``,
        ``("exists", name)``, ``("named", name, cols)``, ``("numbered", cols)`` (the index is
        the operand before it).
    dialect : str
        ``'linuxcnc'`` or ``'fanuc'``.

    Returns
    -------
    float or callable
        Constant sub-expressions are folded; an expression nested deeper than
        :data:`MAX_CLOSURE_DEPTH` is evaluated iteratively, with the same semantics.

    Examples
    --------
    >>> compile_postfix([("num", 1.0), ("num", 2.0), ("bin", "+", (1, 4))], "linuxcnc")
    3.0
    >>> from gcode_ext.parameters import Parameters
    >>> p = Parameters(); p[1] = 0.5
    >>> deep = [("num", 1.0), ("numbered", (1, 3))] + [("func", "abs", (1, 2))] * 5000
    >>> compile_postfix(deep, "linuxcnc")(p)
    0.5
    """
    stack: list[tuple[Expr, int]] = []
    push, pop = stack.append, stack.pop
    for item in items:
        kind = item[0]
        if kind == "num":
            push((item[1], 0))
            continue
        if kind == "exists":
            push((exists(item[1]), 1))
            continue
        if kind == "named":
            push((named_param(item[1], item[2]), 1))
            continue
        if kind in ("bin", "atan", "pow"):
            b, db = pop()
            a, da = pop()
            if kind == "bin":
                e = binop(item[1], a, b, item[2], dialect)
            elif kind == "atan":
                e = atan(a, b, item[1])
            else:
                e = power(a, b, item[1])
            depth = max(da, db)
        else:
            a, depth = pop()
            if kind == "neg":
                e = unary("-", a, ())
            elif kind == "func":
                e = func(item[1], a, item[2], dialect)
            else:  # numbered
                e = numbered_param(a, item[1], dialect)
        depth = 0 if type(e) is float else depth + 1
        if depth > MAX_CLOSURE_DEPTH:
            return _postfix_evaluator(tuple(items), dialect == "fanuc")
        push((e, depth))
    return stack[-1][0]


def _postfix_evaluator(items: tuple, fanuc: bool) -> Callable[[Parameters], float | None]:
    """The closures' semantics, evaluated by a loop with a value stack."""
    def run(p):
        stack: list[float | None] = []
        push, pop = stack.append, stack.pop
        for item in items:
            kind = item[0]
            if kind == "num":
                push(item[1])
            elif kind == "bin":
                y, x = pop(), pop()
                op = item[1]
                if fanuc and (op == "eq" or op == "ne"):
                    push(_vacant_equal(op, x, y))
                else:
                    push(_arith(op, _z(x), _z(y), item[2], fanuc))
            elif kind == "neg":
                x = pop()
                push(None if x is None else -x)
            elif kind == "func":
                push(_apply(item[1], _z(pop()), item[2]))
            elif kind == "atan":
                y, x = pop(), pop()
                push(math.atan2(_z(x), _z(y)) / _DEG)
            elif kind == "pow":
                y, x = pop(), pop()
                push(_pow(_z(x), _z(y), item[1]))
            elif kind == "exists":
                push(1.0 if p.exists(item[1]) else 0.0)
            elif kind == "named":
                push(_read_named(p, item[1], item[2]))
            else:  # numbered
                push(_read_numbered(p, pop(), item[1]))
        return stack[-1]
    return run
