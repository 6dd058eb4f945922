"""Ways out of an infeasible operation, found by search and re-checked before they are shown.

A way out is one change to the program (a lower spindle speed, a smaller amplitude, a longer
ramp, ...) that makes *every* check of the operation pass.  Its value is rounded towards safety
(speeds down to 1 rpm, amplitudes down to 0.1 um, ramps up to 0.01 rev) and then run through the
same checks again: a way out that does not pass is never offered.

:func:`largest_passing` finds, on a grid and then by bisection, the largest value up to a bound
below which a vectorised predicate holds everywhere (a way out "reduce the speed to <= N rpm"
promises every speed up to N, not just N).

Examples
--------
>>> import numpy as np
>>> round(largest_passing(lambda x: x ** 2 <= 2.0, 10.0), 6)
1.414214
>>> largest_passing(lambda x: np.ones_like(x, dtype=bool), 10.0)
10.0
>>> largest_passing(lambda x: x > 5.0, 10.0)      # fails near zero: no speed passes
0.0
>>> floor_to(2.26, 0.1), ceil_to(0.051, 0.01)
(2.2, 0.06)
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

__all__ = ["WayOut", "largest_passing", "floor_to", "ceil_to", "join", "other_law", "speed_way_out"]


@dataclass(frozen=True)
class WayOut:
    """One change to the program that passes every check of its operation (re-checked).

    Attributes
    ----------
    kind : str
        What changes: ``'rpm'`` (the spindle speed in force), ``'pp_um'`` (the profile's
        amplitude, M154 ``P``), ``'offset_um'`` (the offset it rides on, M150 ``P``),
        ``'ramp_revs'`` (a ramp's length, M150 ``Q`` / M154-M155 ``K``) or ``'law'`` (another
        feedback law, named in ``text``).
    value : float
        The new value: the largest (``rpm``, ``pp_um``) or smallest (``ramp_revs``) that passes,
        or the value to use (``offset_um``; 0 for ``law``).
    text : str
        The advice in the machinist's words, e.g. ``reduce the speed to <= 1297 rpm``.
    diameter_mm : float or None
        Under G96, the smallest diameter at which the speed way out holds.
    """
    kind: str
    value: float
    text: str
    diameter_mm: float | None = None


def floor_to(x: float, step: float) -> float:
    """``x`` rounded down to a multiple of ``step`` (advice that must not exceed a limit)."""
    return round(math.floor(x / step + 1e-9) * step, 10)


def ceil_to(x: float, step: float) -> float:
    """``x`` rounded up to a multiple of ``step`` (advice that must not fall below a limit)."""
    return round(math.ceil(x / step - 1e-9) * step, 10)


def largest_passing(ok: Callable[[np.ndarray], np.ndarray], upper: float, *,
                    grid: int = 400, bisections: int = 40) -> float:
    """The largest ``x`` in ``[0, upper]`` with ``ok`` true on all of ``(0, x]``.

    ``ok`` is evaluated on a grid (geometric from ``1e-4 upper``, so the small values a
    non-monotonic check may fail at are seen), then the first failure is located by bisection.

    Parameters
    ----------
    ok : callable
        ``ok(x: ndarray) -> bool ndarray``, element-wise.
    upper : float
        The bound (> 0).
    grid : int, optional
        Grid points.
    bisections : int, optional
        Steps refining the edge between the last passing and the first failing grid point.

    Returns
    -------
    float
        ``upper`` when everything passes, 0 when the smallest grid value already fails.
    """
    xs = np.geomspace(1e-4 * upper, upper, grid)
    good = np.asarray(ok(xs), dtype=bool)
    if good.all():
        return float(upper)
    first_bad = int(np.argmin(good))
    if first_bad == 0:
        return 0.0
    lo, hi = float(xs[first_bad - 1]), float(xs[first_bad])
    for _ in range(bisections):
        mid = 0.5 * (lo + hi)
        if bool(np.asarray(ok(np.array([mid])))[0]):
            lo = mid
        else:
            hi = mid
    return lo


def join(way_outs) -> str:
    """The advice of several ways out as one phrase (``a or b or c``); '' for none."""
    texts = [w.text for w in way_outs]
    if not texts:
        return ""
    # "reduce the speed to ... or reduce the amplitude to ..." reads better with the verb once
    out = [texts[0]]
    for t in texts[1:]:
        if out[0].startswith("reduce ") and t.startswith("reduce "):
            t = t[len("reduce "):]
        out.append(t)
    return " or ".join(out)


def speed_way_out(rpm: float, surface_m_per_min: float | None) -> WayOut:
    """The speed way out ``reduce the speed to <= N rpm``; under G96 also the smallest
    diameter at which the surface speed stays within it.

    Examples
    --------
    >>> speed_way_out(1598.0, None).text
    'reduce the speed to <= 1598 rpm'
    >>> speed_way_out(1000.0, 360.0).text
    'reduce the speed to <= 1000 rpm (at 360 m/min: a diameter >= 114.6 mm)'
    """
    text, d_mm = f"reduce the speed to <= {rpm:.0f} rpm", None
    if surface_m_per_min:
        d_mm = ceil_to(abs(surface_m_per_min) * 1000.0 / (math.pi * rpm), 0.1)
        text += f" (at {abs(surface_m_per_min):g} m/min: a diameter >= {d_mm:.1f} mm)"
    return WayOut("rpm", rpm, text, d_mm)


def other_law(loop, passes: Callable[[object], bool]) -> WayOut | None:
    """The first other feedback law under which an operation passes every check.

    Parameters
    ----------
    loop : actuator_rt.setup.LoopSetup
        The loop in use (its designs set up the others, :meth:`LoopSetup.with_law`).
    passes : callable
        ``passes(other_loop) -> bool``: every check of the operation on that loop.

    Returns
    -------
    WayOut or None
        ``use the pid law (--law pid)``; None when no other law passes (or the loop has no
        designs to set one up from).
    """
    if loop is None or getattr(loop, "designs", None) is None:
        return None
    from actuator_rt.setup import LAWS
    for law in LAWS:
        if law == loop.law:
            continue
        try:
            other = loop.with_law(law)
        except ValueError:               # a law the controller config cannot provide
            continue
        if passes(other):
            return WayOut("law", 0.0, f"use the {law} law (--law {law})")
    return None
