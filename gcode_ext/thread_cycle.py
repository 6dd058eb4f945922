"""LinuxCNC's G76 threading cycle as the moves rs274ngc makes of it.

``G76 P(pitch) Z(end) I(peak offset) J(first cut) K(thread depth) [R(degression)]
[Q(compound angle)] [H(spring passes)] [E(taper length)] [L(taper ends)]``, from the tool's
position (the drive line).  Each pass: a rapid back to the clearance X, a rapid in to the pass
depth (or a synchronised angled entry with E and L1/L3), the thread along Z at the pitch (an
angled exit with L2/L3), and a rapid out; the depth of pass ``n`` is ``J n^(1/R)`` past the
peak offset, moved along Z by the compound angle, until K; then H spring passes at full depth
and a rapid to the block's end point.  ``I`` positive is an internal (boring) thread.  As in
LinuxCNC 2.9's interpreter (the moves ``rs274 -g`` prints); in diameter mode (G7) I, J and K
are diameters.

Examples
--------
>>> moves = g76_moves((10.0, 2.0), (10.0, -10.0), i_mm=-1.0, j_mm=0.2, k_mm=0.5, pitch_mm=1.0)
>>> len(moves), moves[0], moves[-1]
(13, ('rapid', 10.3, 2.0), ('rapid', 10.0, -10.0))
"""

from __future__ import annotations

import math

from gcode_ext.errors import WordError

__all__ = ["g76_moves"]


def g76_moves(start: tuple[float, float], end: tuple[float, float], *, i_mm: float,
              j_mm: float, k_mm: float, pitch_mm: float, degression: float | None = None,
              compound_deg: float = 0.0, spring_passes: int = 0, taper_mm: float = 0.0,
              taper_ends: int = 0) -> list[tuple]:
    """The moves of one G76 block: ``('rapid', x, z)`` or ``('thread', x, z, pitch_mm)``.

    Parameters
    ----------
    start, end : tuple of float
        ``(x_radius_mm, z_mm)``: the drive line's start (the tool's position) and the block's
        end point.
    i_mm, j_mm, k_mm : float
        Peak offset, first cut depth, thread depth, as radii.
    pitch_mm : float
        Thread pitch (P).
    degression : float, optional
        R (1 or more; below 1 or absent: 1).
    compound_deg : float
        Q, the compound slide angle.
    spring_passes : int
        H.
    taper_mm, taper_ends : float, int
        E and L (1 entry, 2 exit, 3 both).

    Returns
    -------
    list of tuple

    Raises
    ------
    WordError
        I zero, J not above 0, K not above J.
    """
    if i_mm == 0.0:
        raise WordError("E_G76_WORDS", "In G76, I must not be 0", "I")
    if j_mm <= 0.0:
        raise WordError("E_G76_WORDS", "In G76, J must be greater than 0", "J")
    if k_mm <= j_mm:
        raise WordError("E_G76_WORDS", "In G76, K must be greater than J", "K")
    safe_x, start_z = start
    end_z = end[1]
    boring = i_mm > 0.0
    full_dia_depth = abs(i_mm)
    cut_increment = abs(j_mm)
    height = abs(k_mm)
    end_depth = height + abs(i_mm)
    angle = math.radians(compound_deg)
    if end_z > start_z:
        angle = -angle
    r = degression if degression is not None and degression >= 1.0 else 1.0
    taper = max(taper_mm, 0.0)
    taper_pitch = pitch_mm * math.hypot(taper, height) / taper if taper > 0.0 else pitch_mm
    if end_z > start_z:
        taper = -taper
    flags = max(taper_ends, 0)
    target_z = end_z + height * math.tan(angle)

    def x_at(depth: float) -> float:
        return safe_x + depth if boring else safe_x - depth

    def one_pass(depth: float, out: list) -> None:
        zoff = (depth - full_dia_depth) * math.tan(angle)
        out.append(("rapid", x_at(depth - end_depth), start_z - zoff))             # back
        if taper and flags & 1:
            out.append(("thread", x_at(depth - height), start_z - zoff, taper_pitch))
            out.append(("thread", x_at(depth), start_z - zoff - taper, taper_pitch))
        else:
            out.append(("rapid", x_at(depth), start_z - zoff))                     # in
        if taper and flags & 2:
            out.append(("thread", x_at(depth), target_z - zoff + taper, pitch_mm))
            out.append(("thread", x_at(depth - height), target_z - zoff, taper_pitch))
        else:
            out.append(("thread", x_at(depth), target_z - zoff, pitch_mm))          # over
        out.append(("rapid", x_at(depth - end_depth), target_z - zoff))           # out

    moves: list[tuple] = []
    depth = full_dia_depth + cut_increment
    n = 1
    while depth < end_depth:
        one_pass(depth, moves)
        n += 1
        depth = full_dia_depth + cut_increment * n ** (1.0 / r)
    for _ in range(max(spring_passes, 0) + 1):
        one_pass(end_depth, moves)
    moves.append(("rapid", end[0], end[1]))
    return moves
