"""LinuxCNC's drilling cycles (G73, G81-G89) as the moves rs274ngc makes of them.

On a lathe these cycles drill along the spindle axis: plane G17, the hole at an X position
(usually X0), from the R plane down to Z.  The moves follow LinuxCNC 2.9's interpreter: a
rapid to the R plane when the tool is below it, then for each of the L repeats a rapid to the
hole at the clearance height, a rapid down to R (when it differs), the cycle's own feeds,
dwells and rapids, and the retract to the clearance height -- the old Z (G98) or R (G99).
Peck cycles (G73, G83) back off by 0.010 inch (0.254 mm) between pecks, as rs274ngc does.  In
G91, R is measured from the Z where the series of cycle blocks began (the initial level), and
Z from R; the series' later blocks take R, Z, P and Q from the block before when they omit
them.  (This is what ``rs274 -g`` of LinuxCNC 2.9 prints, measured; where it differs from the
G-code manual the measurement is kept.)

Examples
--------
>>> p = DrillParams(x_mm=0.0, bottom_z_mm=-5.0, r_mm=1.0, repeats=1)
>>> [(k, round(a, 3), round(b, 3)) for k, a, b in drill_moves("G81", p, start=(5.0, 10.0),
...                                                         retract_old_z=False)]
[('rapid', 0.0, 10.0), ('rapid', 0.0, 1.0), ('feed', 0.0, -5.0), ('rapid', 0.0, 1.0)]
"""

from __future__ import annotations

from dataclasses import dataclass

from gcode_ext.errors import WordError

__all__ = ["DRILL_CYCLES", "DrillParams", "drill_moves", "PECK_BACKOFF_MM"]

DRILL_CYCLES = frozenset("G73 G81 G82 G83 G84 G85 G86 G87 G88 G89".split())
# rs274ngc G83_RAPID_DELTA: 0.010 inch, in mm whatever the program's units.
PECK_BACKOFF_MM = 0.254


@dataclass
class DrillParams:
    """What one cycle block drills, in mm (program coordinates, X a radius).

    ``x_mm`` is the hole (absolute) and ``x_step_mm`` the step per repeat (G91); ``r_mm`` and
    ``bottom_z_mm`` are absolute.  ``dwell_s`` for G82/G86/G88/G89, ``peck_mm`` for G73/G83,
    ``offset_x_mm``/``middle_z_mm`` for G87.
    """

    x_mm: float
    bottom_z_mm: float
    r_mm: float
    repeats: int = 1
    x_step_mm: float = 0.0
    dwell_s: float = 0.0
    peck_mm: float = 0.0
    offset_x_mm: float = 0.0
    middle_z_mm: float = 0.0


def drill_moves(cycle: str, p: DrillParams, *, start: tuple[float, float],
                retract_old_z: bool, initial_z_mm: float | None = None
                ) -> list[tuple[str, float, float]]:
    """The moves of one cycle block: ``('rapid'|'feed', x_mm, z_mm)`` or ``('dwell', s, 0)``.

    Parameters
    ----------
    cycle : str
        One of :data:`DRILL_CYCLES`.
    p : DrillParams
        The hole, the planes and the cycle's own words.
    start : tuple of float
        ``(x_mm, z_mm)`` where the tool is.
    retract_old_z : bool
        G98 (back to the old Z, when above R) rather than G99 (back to R).
    initial_z_mm : float, optional
        Z where the series of blocks of this cycle began (default: the start's Z).  rs274
        2.9 raises the tool to R when that *initial level* is below R, even on a later block
        of the series.

    Returns
    -------
    list of tuple

    Raises
    ------
    WordError
        R below Z, or a peck of zero or less.
    """
    if p.r_mm < p.bottom_z_mm - 1e-12:
        raise WordError("E_CYCLE_R_BELOW_Z", "R less than Z in cycle in XY plane: R is the "
                         "plane the drill starts from, above the bottom Z", "R")
    if cycle in ("G73", "G83") and p.peck_mm <= 0.0:
        raise WordError("E_CYCLE_Q", "Negative or zero q value used: Q is the depth of each "
                         "peck", "Q")
    moves: list[tuple[str, float, float]] = []
    x, old_z = start
    r = p.r_mm
    if (old_z if initial_z_mm is None else initial_z_mm) < r:
        moves.append(("rapid", x, r))
        old_z = r
    clear = old_z if retract_old_z else r
    x = p.x_mm - p.x_step_mm
    for _ in range(p.repeats):
        x += p.x_step_mm
        moves.append(("rapid", x, old_z))
        if old_z != r:
            moves.append(("rapid", x, r))
        moves.extend(_body(cycle, p, x, r, clear))
        old_z = clear
    return moves


def _body(cycle: str, p: DrillParams, x: float, r: float, clear: float) -> list[tuple]:
    bottom = p.bottom_z_mm
    if cycle == "G81":
        return [("feed", x, bottom), ("rapid", x, clear)]
    if cycle == "G82":
        return [("feed", x, bottom), ("dwell", p.dwell_s, 0.0), ("rapid", x, clear)]
    if cycle in ("G73", "G83"):
        out = []
        depth = r - p.peck_mm
        while depth > bottom:
            out.append(("feed", x, depth))
            if cycle == "G83":
                out.append(("rapid", x, r))  # rs274 2.9: out to R between pecks
            out.append(("rapid", x, depth + PECK_BACKOFF_MM))
            depth -= p.peck_mm
        return out + [("feed", x, bottom), ("rapid", x, clear)]
    if cycle == "G84":
        # Tapping: in, reverse the spindle, out at the feed (rs274 2.9 dwells 0 s between).
        return [("feed", x, bottom), ("dwell", p.dwell_s, 0.0), ("feed", x, clear)]
    if cycle == "G85":
        # rs274 2.9: out at the feed to R, then a rapid to the clearance height.
        return [("feed", x, bottom), ("feed", x, r), ("rapid", x, clear)]
    if cycle == "G86":
        return [("feed", x, bottom), ("dwell", p.dwell_s, 0.0), ("rapid", x, clear)]
    if cycle == "G87":
        off, mid = p.offset_x_mm, p.middle_z_mm
        return [("rapid", off, r), ("rapid", off, bottom), ("rapid", x, bottom),
                ("feed", x, mid), ("feed", x, bottom), ("rapid", off, bottom),
                ("rapid", off, clear), ("rapid", x, clear)]
    if cycle == "G88":
        # The operator retracts by hand after the program stop.
        return [("feed", x, bottom), ("dwell", p.dwell_s, 0.0)]
    if cycle == "G89":
        return [("feed", x, bottom), ("dwell", p.dwell_s, 0.0), ("feed", x, clear)]
    raise ValueError(f"{cycle} is not a drilling cycle")
