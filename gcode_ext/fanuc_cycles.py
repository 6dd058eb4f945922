"""The words of a Fanuc lathe's multiple repetitive cycles (G70-G76), in both block formats.

Fanuc (G-code system A) writes these cycles two ways, and shops use both:

============ =========================================== ===================================
cycle        two blocks (0i, 16/18/21 format)             one block (10/11 format, Haas)
============ =========================================== ===================================
G71, G72     ``G71 U(cut) R(retract)``                     ``G71 P Q U W D(cut) F``
             ``G71 P Q U(allowance) W F``                  (G72: the same, cut along Z)
             (G72: ``G72 W(cut) R``)
G73          ``G73 U(i) W(k) R(divisions)``                ``G73 P Q I K U W D(divisions) F``
             ``G73 P Q U W F``
G74, G75     ``G74 R(retract)``                            ``G74 X Z I K F D``
             ``G74 X(U) Z(W) P(step X) Q(step Z) R F``
G76          ``G76 P(m r a) Q(min cut) R(allowance)``      ``G76 X Z I K(height) D(first) F A``
             ``G76 X(U) Z(W) R(taper) P(height) Q(first)``
             ``F(lead)``
============ =========================================== ===================================

A first block of the two-block format only stores its values (:class:`CycleMemory`).  P and Q
of the second G76 block, and a D written without a decimal point, are in the least input
increment (0.001 mm, 0.0001 inch), as on the control.  The values the interpreter needs come
out in mm; a cycle the control would refuse raises :class:`WordError` naming the alarm
(PS0062, "illegal command in G71-G76").

Examples
--------
>>> mem = CycleMemory()
>>> remember("G71", {"U": 2.0, "R": 0.5}, mem)
True
>>> mem.depth_mm["G71"]
2.0
>>> g76_passes(height_mm=1.073, first_mm=0.268, finishing=2)
19
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from gcode_ext.errors import WordError

__all__ = ["CycleMemory", "remember", "roughing_depth_mm",
           "roughing_passes", "g76_thread", "g76_passes", "ROUGHING", "G76_DEFAULT_FINISHING"]

ROUGHING = ("G71", "G72", "G73")
# Parameter 5142 (finishing passes m of G76) as shipped.
G76_DEFAULT_FINISHING = 1


@dataclass
class CycleMemory:
    """What the first block of a two-block cycle leaves for the second (mm, counts)."""

    depth_mm: dict = field(default_factory=dict)       # G71/G72: depth of cut
    g73: tuple | None = None                           # (X relief, Z relief, divisions)
    g76: tuple | None = None                           # (finishing passes, min cut mm, allowance mm)


def remember(cycle: str, values: dict, mem: CycleMemory) -> bool:
    """Store a two-block format's first block; False when ``values`` is not one.

    Parameters
    ----------
    cycle : str
        ``'G71'`` ... ``'G76'``.
    values : dict
        Letter -> value in mm (U, W, R) or as written (P, Q of G76, R divisions of G73).
    mem : CycleMemory

    Returns
    -------
    bool
    """
    letters = set(values)
    if cycle in ("G71", "G72") and not letters & {"P", "Q", "X", "Z"}:
        cut = values.get("U" if cycle == "G71" else "W")
        if cut is not None:
            mem.depth_mm[cycle] = cut
        return True
    if cycle == "G73" and not letters & {"P", "Q", "X", "Z"}:
        mem.g73 = (values.get("U", 0.0), values.get("W", 0.0), values.get("R", 1.0))
        return True
    if cycle in ("G74", "G75") and not letters & {"X", "Z", "U", "W"}:
        return True
    if cycle == "G76" and not letters & {"X", "Z", "U", "W"}:
        mra = int(round(values.get("P", 0.0)))
        mem.g76 = (mra // 10000 or G76_DEFAULT_FINISHING, values.get("Q_mm", 0.0),
                   values.get("R", 0.0))
        return True
    return False


def roughing_depth_mm(cycle: str, one_block_d: float | None, mem: CycleMemory) -> float:
    """Depth of cut of a G71/G72 (the one-block D, else the first block's U or W).

    Raises
    ------
    WordError
        No depth, or not above zero.
    """
    depth = one_block_d if one_block_d is not None else mem.depth_mm.get(cycle)
    if depth is None or depth <= 0.0:
        axis = "U" if cycle == "G71" else "W"
        raise WordError("E_CYCLE_DEPTH", f"{cycle}: the depth of cut is not given or not "
                              f"above 0 (first block {cycle} {axis}.. R.., or D in the one-block "
                              "format) -- alarm PS0062, illegal command in G71-G76",
                              "D" if one_block_d is not None else None)
    return depth


def roughing_passes(cycle: str, radial_depth_mm: float, cut_mm: float | None,
                    divisions: float | None) -> int:
    """Passes of a roughing cycle over a profile ``radial_depth_mm`` deep."""
    if cycle == "G73":
        return max(1, int(round(divisions or 1)))
    return max(1, math.ceil(radial_depth_mm / max(cut_mm or 1.0, 1e-3)))


def g76_thread(values: dict, mem: CycleMemory, increment_mm: float) -> tuple[float, float, int]:
    """``(height_mm, first_cut_mm, finishing_passes)`` of a G76 that cuts.

    Parameters
    ----------
    values : dict
        The block's words: K/D (one-block, mm; a D without decimal point already scaled) or
        P/Q (two-block, counts of the least input increment).
    mem : CycleMemory
        The first block's values (two-block format).
    increment_mm : float
        The least input increment in mm.

    Raises
    ------
    WordError
        No thread height or first cut, or not above zero.
    """
    if "K" in values:
        height, first = abs(values["K"]), abs(values.get("D", 0.0))
        finishing = G76_DEFAULT_FINISHING
    else:
        height = abs(values.get("P", 0.0)) * increment_mm
        first = abs(values.get("Q", 0.0)) * increment_mm
        finishing = mem.g76[0] if mem.g76 else G76_DEFAULT_FINISHING
    if height <= 0.0 or first <= 0.0:
        raise WordError("E_CYCLE_DEPTH", "G76: thread height (P, or K) and first cut "
                              "(Q, or D) must be given and above 0 -- alarm PS0062, illegal "
                              "command in G71-G76", "P" if "P" in values else "K")
    return height, first, finishing


def g76_passes(*, height_mm: float, first_mm: float, finishing: int) -> int:
    """Passes of a G76: constant chip area, cut n at ``first * sqrt(n)`` until the height,
    plus the finishing passes."""
    return max(1, math.ceil((height_mm / first_mm) ** 2)) + max(0, finishing)
