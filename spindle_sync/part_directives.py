"""The part a program declares in comments: its stock and the tolerances it must meet.

Two comment lines, anywhere in the program, each at most once (the same names and ranges as the
command line's options, which win over them)::

    (piezoturn stock blank=100.2mm part-z=-2.4,0mm eccentricity=4um@137deg tool-width=0.4mm)
    (piezoturn tolerance form=0.3um diameter=2um concentricity=1um mark=0.5um)

Stock items: ``blank`` (diameter, mm), ``part-z`` (ZMIN,ZMAX, mm), ``eccentricity``
(``UM@DEG``: the blank's axis, the datum, UM um off the spindle axis towards DEG deg),
``tool-width`` (mm); units may be left out (mm, um and deg as named).  Tolerance items need
their unit (``um`` or ``mm``).  A comment that begins with ``piezoturn`` and holds an ``=`` but
is neither line is an error, so that a misspelt directive is not silently ignored.  Problems
are diagnostics on the line and column of the item (``E_PART_DIRECTIVE``).

Examples
--------
>>> d = read_directives("G0 X1\\n(piezoturn stock blank=50mm part-z=-10,0)\\n"
...                     "(PIEZOTURN TOLERANCE form=0.3um)\\n", "p.ngc")
>>> d.stock["blank"], d.stock["z"], d.tolerances, d.tolerance_line
((50.0, 2), ((-10.0, 0.0), 2), {'form_um': 0.3}, 3)
>>> bad = read_directives("(piezoturn stock blank=-5)\\n", "p.ngc")
>>> print(bad.diagnostics.items[0].format().splitlines()[0])
p.ngc:1:18: error: stock 'blank': expected a blank diameter above 0 and at most 2000 mm, got -5 [E_PART_DIRECTIVE]
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

from gcode_ext.errors import Diagnostics
from gcode_ext.source import Span
from spindle_sync.config import range_problem
from spindle_sync.tolerances import parse_tolerance_items

__all__ = ["PartDirectives", "read_directives", "CODE", "STOCK_LIMITS"]

CODE = "E_PART_DIRECTIVE"

STOCK_LIMITS = {
    "blank": {"above": 0.0, "max": 2000.0, "unit": "mm"},
    "part_z": {"min": -5000.0, "max": 5000.0, "unit": "mm"},
    "tool_width": {"above": 0.0, "max": 50.0, "unit": "mm"},
    "eccentricity": {"min": 0.0, "max": 1000.0, "unit": "um"},
    "phase": {"min": -360.0, "max": 360.0, "unit": "deg"},
}
"""The range of each stock value, the same for the command line's options and the program's
stock line."""

_COMMENT = re.compile(r"\(([^)]*)\)")
_HEAD = re.compile(r"\s*piezoturn\b\s*:?\s*([A-Za-z_-]*)\s*:?", re.IGNORECASE)
_STOCK_ITEMS = {"blank": ("blank", "mm", "a blank diameter"),
                "part-z": ("z", "mm", None),
                "tool-width": ("tool", "mm", "a tool width"),
                "eccentricity": ("eccentricity", "um", None)}


@dataclass
class PartDirectives:
    """What the program's ``(piezoturn ...)`` lines say.

    Attributes
    ----------
    stock : dict
        Item (``"blank"``, ``"z"``, ``"tool"``, ``"eccentricity"``) -> ``(value, line)``.
    tolerances : dict
        ``{"form_um": ...}`` of the tolerance line.
    tolerance_line : int or None
    diagnostics : gcode_ext.errors.Diagnostics
    """
    stock: dict = field(default_factory=dict)
    tolerances: dict = field(default_factory=dict)
    tolerance_line: int | None = None
    diagnostics: Diagnostics = field(default_factory=Diagnostics)


def read_directives(text: str, filename: str) -> PartDirectives:
    """Read the stock and tolerance lines of a program.

    Parameters
    ----------
    text : str
        The program.
    filename : str
        Its name in diagnostics.

    Returns
    -------
    PartDirectives
    """
    out = PartDirectives()
    seen: dict[str, int] = {}
    for number, line in enumerate(text.splitlines(), start=1):
        if "piezoturn" not in line.lower():
            continue
        for m in _COMMENT.finditer(line):
            head = _HEAD.match(m.group(1))
            if not head:
                continue
            word = head.group(1).lower()
            body_col = m.start(1) + head.end() + 1          # 1-based column of the items
            body = m.group(1)[head.end():]

            def problem(msg, col=body_col, width=max(1, len(body.rstrip()))):
                out.diagnostics.add("error", CODE, msg,
                                    Span(filename, number, col, col + width), line)
            kind = {"stock": "stock", "tolerance": "tolerance", "tolerances": "tolerance"}.get(word)
            if kind is None:
                if "=" in body:
                    problem(f"unknown piezoturn line {word!r}: expected (piezoturn stock ...) "
                            "or (piezoturn tolerance ...)", m.start(1) + 1)
                continue
            if kind in seen:
                problem(f"a second {kind} line (the first is on line {seen[kind]})")
                continue
            seen[kind] = number
            if kind == "tolerance":
                try:
                    out.tolerances = parse_tolerance_items(body)
                    out.tolerance_line = number
                except ValueError as exc:
                    problem(str(exc))
            else:
                _read_stock(body, body_col, number, out, problem)
    return out


def _read_stock(body: str, col0: int, number: int, out: PartDirectives, problem) -> None:
    for item in re.finditer(r"\S+", body):
        col = col0 + item.start()
        name, eq, value = item.group(0).partition("=")
        spec = _STOCK_ITEMS.get(name.lower())
        if not eq or spec is None:
            problem(f"expected NAME=VALUE with NAME one of {', '.join(_STOCK_ITEMS)}, got "
                    f"{item.group(0)!r}", col, len(item.group(0)))
            return
        key, unit, what = spec
        try:
            if key == "z":
                parsed = _pair(value)
            elif key == "eccentricity":
                parsed = _eccentricity(value)
            else:
                parsed = _length(value, unit, STOCK_LIMITS[key if key != "tool" else "tool_width"],
                                 what)
        except ValueError as exc:
            problem(f"stock {name.lower()!r}: {exc}", col, len(item.group(0)))
            return
        out.stock[key] = (parsed, number)


def _length(text: str, unit: str, limits: dict, what: str | None) -> float:
    m = re.fullmatch(r"([-+0-9.eE]+)\s*(mm|um|deg)?", text.strip())
    if not m or (m.group(2) and m.group(2) != unit):
        raise ValueError(f"expected {what or 'a number'} in {unit}, got {text!r}")
    try:
        value = float(m.group(1))
    except ValueError:
        raise ValueError(f"expected {what or 'a number'} in {unit}, got {text!r}") from None
    bad = range_problem(value, limits, what)
    if bad:
        raise ValueError(bad)
    return value


def _pair(text: str) -> tuple[float, float]:
    core = text[:-2] if text.endswith("mm") else text
    parts = core.split(",")
    if len(parts) != 2:
        raise ValueError(f"expected ZMIN,ZMAX in mm, e.g. part-z=-20,0, got {text!r}")
    lo, hi = (_length(p, "mm", STOCK_LIMITS["part_z"], "a Z position") for p in parts)
    if not lo < hi:
        raise ValueError(f"expected ZMIN below ZMAX, got {text!r}")
    return lo, hi


def _eccentricity(text: str) -> tuple[float, float]:
    um, at, deg = text.partition("@")
    if not at or not deg:
        raise ValueError(f"expected UM@DEG, e.g. eccentricity=4um@137deg, got {text!r}")
    return (_length(um, "um", STOCK_LIMITS["eccentricity"], "an eccentricity"),
            _length(deg, "deg", STOCK_LIMITS["phase"], "a phase"))
