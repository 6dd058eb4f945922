"""Modal groups of G- and M-codes, and the modal state of a lathe program.

The groups follow the LinuxCNC G-code reference (modal groups table) for the ``linuxcnc``
dialect and the Fanuc lathe G-code system A for ``fanuc``.  Two codes of one group in one block
are an error in both controls.  A code is a string such as ``"G1"``, ``"G33.1"``, ``"M3"``:
:func:`code_name` turns a word value into it.

Examples
--------
>>> code_name("G", 1.0), code_name("G", 33.1), code_name("M", 3.0)
('G1', 'G33.1', 'M3')
>>> g_group("G2", "linuxcnc"), g_group("G98", "linuxcnc"), g_group("G98", "fanuc")
('motion', 'canned_return', 'feed_mode')
>>> m_group("M150"), m_group("M8"), m_group("M70")
('actuator', 'coolant', 'modal_save')
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace

__all__ = ["code_name", "g_group", "m_group", "LINUXCNC_G_GROUPS", "FANUC_G_GROUPS",
           "M_GROUPS", "CANNED_CYCLES", "ModalState"]


def code_name(letter: str, value: float) -> str:
    """Canonical name of a G or M word: ``G1``, ``G33.1``, ``M150``.

    Parameters
    ----------
    letter : str
        ``'G'`` or ``'M'``.
    value : float
        The word's value (one decimal at most is meaningful).

    Returns
    -------
    str

    Examples
    --------
    >>> code_name("G", 90.1), code_name("G", 0.0)
    ('G90.1', 'G0')
    """
    tenths = round(value * 10)
    whole, frac = divmod(tenths, 10)
    return f"{letter}{whole}" if frac == 0 else f"{letter}{whole}.{frac}"


def _table(spec: dict[str, str]) -> dict[str, str]:
    out = {}
    for group, codes in spec.items():
        for c in codes.split():
            out[c] = group
    return out


# LinuxCNC G-code reference, "Modal Groups".  Group 0 (non-modal) codes may appear together
# with each other only when they are not both axis users; that check is in the interpreter.
LINUXCNC_G_GROUPS = _table({
    "non_modal": "G4 G10 G28 G28.1 G30 G30.1 G52 G53 G92 G92.1 G92.2 G92.3",
    "motion": "G0 G1 G2 G3 G33 G33.1 G38.2 G38.3 G38.4 G38.5 G73 G74 G76 G80 G81 G82 G83 G84 "
              "G85 G86 G87 G88 G89 G5 G5.1 G5.2 G70 G71 G71.1 G71.2 G72 G72.1 G72.2",
    "plane": "G17 G18 G19 G17.1 G18.1 G19.1",
    "distance": "G90 G91",
    "arc_distance": "G90.1 G91.1",
    "feed_mode": "G93 G94 G95",
    "units": "G20 G21",
    "cutter_comp": "G40 G41 G42 G41.1 G42.1",
    "tool_length": "G43 G43.1 G43.2 G49",
    "canned_return": "G98 G99",
    "coord_system": "G54 G55 G56 G57 G58 G59 G59.1 G59.2 G59.3",
    "path_control": "G61 G61.1 G64",
    "spindle_mode": "G96 G97",
    "diameter_mode": "G7 G8",
})

# Fanuc lathe, G-code system A (Fanuc 0i-TF operator's manual, list of G codes).
FANUC_G_GROUPS = _table({
    "non_modal": "G4 G9 G10 G11 G27 G28 G30 G31 G50 G53 G65 G70 G71 G72 G73 G74 G75 G76",
    "motion": "G0 G1 G2 G3 G32 G34 G90 G92 G94",
    # Group 10, drilling cycles of lathes with live tools (G80 cancels; in safe start lines).
    "drill_cycle": "G80 G83 G84 G85 G87 G88 G89",
    "polar": "G12.1 G13.1 G112 G113",
    "cylindrical": "G7.1",
    "stroke_check": "G22 G23",
    "spindle_check": "G25 G26",
    "plane": "G17 G18 G19",
    "units": "G20 G21",
    "cutter_comp": "G40 G41 G42",
    "feed_mode": "G98 G99",
    "spindle_mode": "G96 G97",
    "coord_system": "G54 G55 G56 G57 G58 G59",
    "macro_modal": "G66 G67",
    "path_control": "G61 G62 G63 G64",
    "tool_length": "G43 G44 G49",
})

M_GROUPS = _table({
    "stopping": "M0 M1 M2 M30 M60",
    "tool_change": "M6 M61",
    "spindle": "M3 M4 M5 M19",
    "coolant": "M7 M8 M9",
    "override": "M48 M49 M50 M51 M52 M53",
    "io": "M62 M63 M64 M65 M66 M67 M68",
    "modal_save": "M70 M71 M72 M73",
    "actuator": "M150 M151 M152 M153 M154 M155 M156 M159",
    "subprogram": "M98 M99",
})

# Cycles that the CNC expands itself: we pass them through unchanged and only estimate them.
CANNED_CYCLES = {
    "linuxcnc": frozenset("G70 G71 G71.1 G71.2 G72 G72.1 G72.2 G73 G74 G76 G81 G82 G83 G84 "
                          "G85 G86 G87 G88 G89".split()),
    "fanuc": frozenset("G70 G71 G72 G73 G74 G75 G76 G90 G92 G94".split()),
}


def g_group(code: str, dialect: str) -> str | None:
    """Modal group of a G-code in ``dialect``, or None when the code is unknown there.

    Parameters
    ----------
    code : str
        E.g. ``'G96'``.
    dialect : str
        ``'linuxcnc'`` or ``'fanuc'``.

    Returns
    -------
    str or None
    """
    table = LINUXCNC_G_GROUPS if dialect == "linuxcnc" else FANUC_G_GROUPS
    return table.get(code)


def m_group(code: str) -> str | None:
    """Modal group of an M-code, or None for a machine-specific (unknown) one.

    Parameters
    ----------
    code : str
        E.g. ``'M3'``.

    Returns
    -------
    str or None
    """
    return M_GROUPS.get(code)


@dataclass(frozen=True)
class ModalState:
    """Everything modal about a lathe program at one block, in the program's own terms.

    Lengths that are stored are already in mm; speeds are as programmed, converted to metric
    (``surface_speed_m_per_min``).  ``motion`` is the motion code in force (``None`` after G80).

    Examples
    --------
    >>> s = ModalState()
    >>> s.motion, s.units, s.diameter_mode, s.feed_mode
    ('G0', 'G21', False, 'per_min')
    >>> css = s.evolve(spindle_mode="G96", spindle_dir="cw", surface_speed_m_per_min=240.0)
    >>> round(css.rpm_at(50.0, max_rpm=3000.0), 1)
    763.9
    """

    motion: str | None = "G0"
    plane: str = "G18"
    distance: str = "G90"
    arc_distance: str = "G91.1"
    feed_mode: str = field(default="per_min", metadata={"choices": ("per_min", "per_rev", "inverse_time")})
    units: str = "G21"
    diameter_mode: bool = False
    cutter_comp: str = "G40"
    tool_length: str = "G49"
    canned_return: str = "G98"
    coord_system: str = "G54"
    path_control: str = "G64"
    spindle_mode: str = "G97"
    spindle_dir: str = field(default="off", metadata={"choices": ("cw", "ccw", "off")})
    rpm: float = 0.0
    surface_speed_m_per_min: float = 0.0
    css_max_rpm: float | None = None
    feed_mm: float = 0.0
    tool: int = 0
    coolant: frozenset = frozenset()

    def evolve(self, **changes) -> "ModalState":
        """A copy with ``changes`` applied (fields of this class only).

        Equal to :func:`dataclasses.replace`, without its per-call field loop (the interpreter
        evolves the state on most blocks of a program).
        """
        if not _FIELD_NAMES.issuperset(changes):
            return replace(self, **changes)  # raises the TypeError naming the bad field
        new = _new_object(ModalState)
        d = new.__dict__
        d.update(self.__dict__)
        d.update(changes)
        return new

    @property
    def css(self) -> bool:
        """True in constant surface speed mode (G96)."""
        return self.spindle_mode == "G96"

    def rpm_at(self, radius_mm: float, *, max_rpm: float) -> float:
        """Spindle speed at a tool radius: S in G97, ``1000 V / (pi D)`` clamped in G96.

        Parameters
        ----------
        radius_mm : float
            Tool position from the spindle axis.
        max_rpm : float
            Machine limit (the G96 clamp, ``D`` or ``G50 S``, applies first when lower).

        Returns
        -------
        float
            rpm; 0 when the spindle is off.
        """
        if self.spindle_dir == "off":
            return 0.0
        if not self.css:
            return min(self.rpm, max_rpm)
        clamp = max_rpm if self.css_max_rpm is None else min(self.css_max_rpm, max_rpm)
        d_mm = 2.0 * abs(radius_mm)
        if d_mm <= 0.0:
            return clamp
        return min(clamp, 1000.0 * self.surface_speed_m_per_min / (math.pi * d_mm))


_FIELD_NAMES = frozenset(f.name for f in fields(ModalState))
_new_object = object.__new__
