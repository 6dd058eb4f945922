"""The part of a run: the blank, the tool, the datum and the tolerances; given, or inferred.

The stock comes, item by item, from the command line (``--blank``, ``--part-z``,
``--eccentricity``, ``--tool-width``), else from a ``(piezoturn stock ...)`` line in the program
(:mod:`spindle_sync.part_directives`), else it is inferred from *all* the program's moves
(:func:`infer_workpiece`: rapids run in the air, feeds and dwells touch the work); the summary
always prints what was used and where it came from.  The blank's axis is the **datum** the part
must be concentric to (``--eccentricity A@PHI``: A um off the spindle axis towards PHI deg, a
runout of 2A um TIR with its high spot at PHI).

The surface model's Z stations are :data:`STATION_WIDTH_MM` wide (a quarter of a narrower tool)
whatever the part's length, so a long part is measured as finely as a short one.

Examples
--------
>>> wp = Workpiece(blank_diameter_mm=100.0, z_min_mm=-2.0, z_max_mm=0.0, tool_width_mm=0.4)
>>> wp.n_stations, wp.surface().n_stations
(20, 20)
>>> wp.describe()
'blank D 100.000 mm, Z -2.000 .. 0.000 mm, tool 0.4 mm wide (inferred from the moves)'
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from spindle_sync.cnc_trace import MOTION_CODES
from spindle_sync.surface import WorkpieceSurface
from spindle_sync.tolerances import Tolerances

__all__ = ["Workpiece", "infer_workpiece", "resolve_workpiece", "station_width_for",
           "ToolApproach", "angle_bins", "run_tolerances", "STATION_WIDTH_MM", "MAX_STATIONS"]

STATION_WIDTH_MM = 0.1
"""Width of a Z station of the surface model, mm (at most a quarter of the tool's width)."""
MAX_STATIONS = 6000
"""Most Z stations modelled (600 mm at 0.1 mm); a longer part gets wider stations, and says so."""

_INFERRED = "inferred from the moves"

MIN_BINS_PER_REV = 360
BINS_PER_LOBE = 48


def angle_bins(max_lobes: int) -> int:
    """Angle bins per revolution for a part whose profiles have up to ``max_lobes`` lobes: at
    least 360 (1 deg) and 48 per lobe, so the bins resolve the profile's shape alike for any
    lobe count (the form error of a 2-lobe ellipse changes by < 0.01 um from 360 to 720 bins).

    Parameters
    ----------
    max_lobes : int
        0 without a profile.

    Returns
    -------
    int

    Examples
    --------
    >>> angle_bins(0), angle_bins(2), angle_bins(10), angle_bins(30)
    (360, 360, 480, 1440)
    """
    return max(MIN_BINS_PER_REV, BINS_PER_LOBE * int(max_lobes))


@dataclass(frozen=True)
class Workpiece:
    """The blank, the tool, the datum and the tolerances of a run.

    Attributes
    ----------
    blank_diameter_mm : float
        Diameter of the blank, mm.
    z_min_mm, z_max_mm : float
        Axial extent of the part, mm.
    tool_width_mm : float
        Width of the flat tool tip, mm.
    station_width_mm : float
        Width of one Z station of the surface model, mm.
    bins_per_rev : int
        Angle bins of the surface model.
    eccentricity_um : float
        Offset of the blank's axis (the datum) from the spindle's, um (runout p-p = 2x).
    eccentricity_phase_deg : float
        Spindle phase of the blank's high spot, deg.
    sub_samples : int
        Chip samples per bin segment of a tick's arc (the surface model's resolution along
        the tool's path; the bins record the radius at their centres).
    tolerances : Tolerances or None
        What the features are judged against (None: the machine config's).
    sources : tuple of (str, str)
        Where each stock item came from: ``("blank", "--blank")``, ``("z", "program line 3")``;
        items not listed were inferred from the moves.
    """
    blank_diameter_mm: float
    z_min_mm: float
    z_max_mm: float
    tool_width_mm: float = 0.4
    station_width_mm: float = STATION_WIDTH_MM
    bins_per_rev: int = 360
    eccentricity_um: float = 0.0
    eccentricity_phase_deg: float = 0.0
    sub_samples: int = 1
    tolerances: Tolerances | None = None
    sources: tuple = field(default=())

    def __post_init__(self):
        # back from as_dict (a log header): the tolerances and sources as plain mappings
        if isinstance(self.tolerances, dict):
            object.__setattr__(self, "tolerances", Tolerances.from_dict(self.tolerances))
        if isinstance(self.sources, dict):
            object.__setattr__(self, "sources", tuple(sorted(self.sources.items())))
        elif self.sources and not isinstance(self.sources[0], tuple):
            object.__setattr__(self, "sources", tuple(tuple(s) for s in self.sources))

    @property
    def n_stations(self) -> int:
        """Z stations over the part."""
        return max(1, int(round((self.z_max_mm - self.z_min_mm) / self.station_width_mm)))

    def source(self, item: str) -> str:
        """Where a stock item (``"blank"``, ``"z"``, ``"eccentricity"``, ``"tool"``) came from."""
        return dict(self.sources).get(item, _INFERRED)

    def surface(self, material=None, edge_chip_um: float = 2.0) -> WorkpieceSurface:
        """A fresh surface model of this blank.

        Parameters
        ----------
        material : MaterialConfig, optional
            Cutting coefficients of the force computed as it is cut; None: no force.
        edge_chip_um : float, optional
            Chip over which the edge forces build up, um.

        Returns
        -------
        WorkpieceSurface
        """
        return WorkpieceSurface(self.blank_diameter_mm, bins_per_rev=self.bins_per_rev,
                                n_stations=self.n_stations,
                                station_width_mm=(self.z_max_mm - self.z_min_mm) / self.n_stations,
                                z_start_mm=self.z_min_mm, eccentricity_um=self.eccentricity_um,
                                eccentricity_phase_deg=self.eccentricity_phase_deg,
                                tool_width_mm=self.tool_width_mm, material=material,
                                edge_chip_um=edge_chip_um, sub_samples=self.sub_samples)

    def describe(self) -> str:
        """One line for the summary: the stock used and where each item came from."""
        names = {"blank": "blank", "z": "Z", "tool": "tool", "eccentricity": "datum"}
        items = ["blank", "z", "tool"]
        if self.eccentricity_um or "eccentricity" in dict(self.sources):
            items.append("eccentricity")
        groups: dict[str, list[str]] = {}
        for item in items:
            groups.setdefault(self.source(item), []).append(names[item])
        # + 0.0 after rounding: a face at -1e-17 mm reads "0.000", not "-0.000"
        z0, z1 = (round(v, 3) + 0.0 for v in (self.z_min_mm, self.z_max_mm))
        text = (f"blank D {self.blank_diameter_mm:.3f} mm, Z {z0:.3f} .. {z1:.3f} mm, "
                f"tool {self.tool_width_mm:g} mm wide")
        if self.eccentricity_um:
            text += (f", datum (the blank's axis) {self.eccentricity_um:g} um off the spindle "
                     f"axis towards {self.eccentricity_phase_deg:g} deg "
                     f"({2 * self.eccentricity_um:g} um TIR)")
        where = (next(iter(groups)) if len(groups) == 1 else
                 "; ".join(f"{'/'.join(v)} {k}" for k, v in groups.items()))
        return f"{text} ({where})"

    def as_dict(self) -> dict:
        """JSON-ready form (also what a live run's log header keeps)."""
        out = {k: getattr(self, k) for k in self.__dataclass_fields__}
        out["tolerances"] = None if self.tolerances is None else self.tolerances.as_dict()
        out["sources"] = dict(self.sources)
        return out


def station_width_for(tool_width_mm: float, length_mm: float) -> float:
    """The Z station width: :data:`STATION_WIDTH_MM`, at most a quarter of the tool, so that the
    part's length never changes what a station measures; wider only beyond
    :data:`MAX_STATIONS` stations.

    Examples
    --------
    >>> station_width_for(0.4, 2.4), station_width_for(0.4, 60.0), station_width_for(0.2, 1.0)
    (0.1, 0.1, 0.05)
    """
    width = min(STATION_WIDTH_MM, tool_width_mm / 4.0)
    return max(width, length_mm / MAX_STATIONS)


# ------------------------------------------------------------------------------- the inference
_CUTTING = ("feed", "arc", "thread")


def infer_workpiece(moves, *, tool_width_mm: float = 0.4, stock_mm: float = 0.1) -> Workpiece:
    """The blank that the program's moves cut, guessed when it is not given.

    * A plunge (a feed inward in X) starts at the blank's surface; a longitudinal feed has
      ``stock_mm`` of stock on the radius and starts and ends 0.5 mm in the air; a program
      whose only contact is a dwell (the actuator does the cutting) touches the blank there.
    * Rapids run in the air: the part ends where a rapid passes below the blank's radius.
    * The first move starts wherever the machine stood, so only its end counts.

    Parameters
    ----------
    moves : iterable of gcode_ext.motion.Move
    tool_width_mm : float
    stock_mm : float
        Radial stock over a longitudinal pass, mm.

    Returns
    -------
    Workpiece

    Examples
    --------
    >>> from gcode_ext.motion import Move
    >>> plunge = [Move("rapid", "G0", (0.0, 0.0), (52.0, -1.0)),
    ...           Move("rapid", "G0", (52.0, -1.0), (50.2, -1.0)),
    ...           Move("feed", "G1", (50.2, -1.0), (50.0, -1.0)),
    ...           Move("dwell", "G4", (50.0, -1.0), (50.0, -1.0))]
    >>> wp = infer_workpiece(plunge)
    >>> wp.blank_diameter_mm, (wp.z_min_mm, wp.z_max_mm)
    (100.4, (-1.2, -0.8))
    """
    moves = [m for m in moves if m.kind in ("rapid", "dwell", *_CUTTING)]
    if not moves:
        return Workpiece(100.0, -1.0, 1.0, tool_width_mm,
                         station_width_mm=station_width_for(tool_width_mm, 2.0))
    # the first move starts where the machine stood: only its end is the program's
    first = moves[0]
    moves[0] = first._replace(start=first.end)
    feeds = [m for m in moves if m.kind in _CUTTING and m.start != m.end]
    touch = feeds or [m for m in moves if m.kind == "dwell"]
    if not touch:
        return Workpiece(100.0, -1.0, 1.0, tool_width_mm,
                         station_width_mm=station_width_for(tool_width_mm, 2.0))
    diam = _blank_diameter(touch, stock_mm)
    z_lo, z_hi = _part_span(touch, tool_width_mm)
    z_lo, z_hi = _clear_of_rapids([m for m in moves if m.kind == "rapid"], diam / 2.0,
                                  z_lo, z_hi, tool_width_mm)
    if z_hi - z_lo < tool_width_mm:
        mid = 0.5 * (z_lo + z_hi)
        z_lo, z_hi = mid - tool_width_mm / 2.0, mid + tool_width_mm / 2.0
    return Workpiece(diam, z_lo, z_hi, tool_width_mm,
                     station_width_mm=station_width_for(tool_width_mm, z_hi - z_lo))


def _blank_diameter(touch, stock_mm: float) -> float:
    """Where the cutting moves say the blank's surface is, diameter mm."""
    diam = 0.0
    for m in touch:
        (x0, _), (x1, _) = m.start, m.end
        if m.kind == "dwell":
            diam = max(diam, 2.0 * abs(x0))
        elif abs(x1 - x0) > 1e-9:
            # a plunge starts at the surface (the tool came there by rapid, in the air); an
            # outward feed starts where it was cutting
            diam = max(diam, 2.0 * abs(x0))
        else:
            diam = max(diam, 2.0 * (abs(x0) + stock_mm))
    return diam


def _part_span(touch, tool_width_mm: float) -> tuple[float, float]:
    """The Z range the cutting moves cover; a longitudinal pass starts and ends in the air."""
    zs = [z for m in touch for z in (m.start[1], m.end[1])]
    z_lo, z_hi = min(zs), max(zs)
    margin = max(tool_width_mm / 2.0 + 0.05, 0.5)
    if z_hi - z_lo > 2.0 * margin + tool_width_mm:
        z_lo, z_hi = z_lo + margin, z_hi - margin
    return z_lo, z_hi


def _clear_of_rapids(rapids, radius_mm: float, z_lo: float, z_hi: float,
                     tool_width_mm: float) -> tuple[float, float]:
    """Shorten the part so that no rapid passes through it below the blank's radius."""
    half = tool_width_mm / 2.0
    mid = 0.5 * (z_lo + z_hi)
    lo, hi = z_lo, z_hi
    for m in rapids:
        (x0, z0), (x1, z1) = m.start, m.end
        t = np.linspace(0.0, 1.0, 65)
        x, z = np.abs(x0 + (x1 - x0) * t), z0 + (z1 - z0) * t
        inside = x < radius_mm - 1e-6
        if not inside.any():
            continue
        za, zb = float(z[inside].min()) - half, float(z[inside].max()) + half
        if zb <= lo or za >= hi:
            continue
        if za >= mid:
            hi = min(hi, za)
        elif zb <= mid:
            lo = max(lo, zb)
    # a rapid through the middle of the cut is the program's business, not the blank's
    return (lo, hi) if hi - lo >= tool_width_mm else (z_lo, z_hi)


# --------------------------------------------------------------------------- what is given
def resolve_workpiece(moves, *, machine=None, directives=None, blank_mm=None, part_z_mm=None,
                      tool_width_mm=None, eccentricity=None, tolerances=None,
                      profile_lobes: int = 0) -> Workpiece:
    """The part of a run: the command line over the program's stock and tolerance lines over
    what the moves imply, item by item; tolerances over the machine config's.

    Parameters
    ----------
    moves : iterable of gcode_ext.motion.Move
    machine : gcode_ext.machine.MachineConfig, optional
        Its ``[tolerances]`` are the defaults.
    directives : spindle_sync.part_directives.PartDirectives, optional
        The program's ``(piezoturn stock ...)`` / ``(piezoturn tolerance ...)`` lines.
    blank_mm, part_z_mm, tool_width_mm, eccentricity : optional
        ``--blank``, ``--part-z`` (ZMIN, ZMAX), ``--tool-width``, ``--eccentricity`` (um, deg).
    tolerances : dict, optional
        ``--tolerance`` values (``{"form_um": 0.3}``).
    profile_lobes : int
        The most lobes of the program's profiles (the angle bins: :func:`angle_bins`).

    Returns
    -------
    Workpiece
    """
    given: dict[str, tuple] = {}
    if directives is not None:
        for item, (value, line) in directives.stock.items():
            given[item] = (value, f"program line {line}")
    for item, value, option in (("blank", blank_mm, "--blank"), ("z", part_z_mm, "--part-z"),
                                ("tool", tool_width_mm, "--tool-width"),
                                ("eccentricity", eccentricity, "--eccentricity")):
        if value is not None:
            given[item] = (value, option)
    tool = float(given["tool"][0]) if "tool" in given else 0.4
    wp = infer_workpiece(moves, tool_width_mm=tool)
    changes: dict = {}
    if "blank" in given:
        changes["blank_diameter_mm"] = float(given["blank"][0])
    if "z" in given:
        changes["z_min_mm"], changes["z_max_mm"] = map(float, given["z"][0])
    if "eccentricity" in given:
        changes["eccentricity_um"], changes["eccentricity_phase_deg"] = map(
            float, given["eccentricity"][0])
    lo, hi = changes.get("z_min_mm", wp.z_min_mm), changes.get("z_max_mm", wp.z_max_mm)
    changes["station_width_mm"] = station_width_for(tool, hi - lo)
    changes["bins_per_rev"] = angle_bins(profile_lobes)
    tol = run_tolerances(machine, directives, tolerances)
    sources = tuple(sorted((item, where) for item, (_, where) in given.items()))
    return replace(wp, **changes, tolerances=tol, sources=sources)


def run_tolerances(machine, directives=None, tolerances=None) -> Tolerances:
    """The tolerances of a run: ``--tolerance`` over the program's ``(piezoturn tolerance ...)``
    line over the machine config's ``[tolerances]``, item by item.

    Parameters
    ----------
    machine : gcode_ext.machine.MachineConfig
    directives : spindle_sync.part_directives.Directives, optional
    tolerances : dict, optional
        ``--tolerance`` values (``{"form_um": 0.3}``).

    Returns
    -------
    Tolerances

    Examples
    --------
    >>> from gcode_ext.machine import MachineConfig
    >>> run_tolerances(MachineConfig(), tolerances={"form_um": 0.3}).form_um
    0.3
    """
    tol = Tolerances.of_machine(machine)
    if directives is not None and directives.tolerances:
        tol = tol.with_values(directives.tolerances, f"program line {directives.tolerance_line}")
    if tolerances:
        tol = tol.with_values(dict(tolerances), "--tolerance")
    return tol


# ------------------------------------------------------------------------ the tool's approach
_MOVING = np.array([MOTION_CODES[k] for k in ("rapid", "feed", "arc", "thread")])


class ToolApproach:
    """Where the tool is for the cut before the program has brought it to the work.

    The mock CNC starts at its program zero, which may lie inside the blank, while a real
    machine starts wherever its tool stood, clear of the work: the tool is taken to be away
    (at :attr:`far_mm`) until it has first been outside the blank or the program's first move
    has ended (a program may go straight to its start point).  One rule for the dry run, the
    live report and the ideal part; chunk by chunk (the result does not depend on the split).

    Parameters
    ----------
    workpiece : Workpiece

    Examples
    --------
    >>> from spindle_sync.cnc_trace import CncTrace
    >>> wp = Workpiece(100.0, -2.0, 0.0)
    >>> n = 4
    >>> tr = CncTrace.empty()
    >>> import dataclasses
    >>> tr = dataclasses.replace(tr, **{f: np.zeros(n, getattr(tr, f).dtype)
    ...                                for f in tr.__dataclass_fields__})
    >>> tr = dataclasses.replace(tr, x_mm=np.array([10.0, 30.0, 50.0, 50.0]),
    ...     state=np.array([MOTION_CODES["rapid"]] * 3 + [MOTION_CODES["feed"]], np.int8),
    ...     line=np.array([5, 5, 5, 6], np.int32))
    >>> ToolApproach(wp).x_mm(tr).tolist()    # away until the rapid of line 5 has ended
    [110.0, 110.0, 110.0, 50.0]
    """

    def __init__(self, workpiece: Workpiece):
        self.limit_mm = workpiece.blank_diameter_mm / 2.0 + workpiece.eccentricity_um / 1000.0 + 0.5
        self.far_mm = workpiece.blank_diameter_mm + 10.0
        self.reached = False
        self._first_line: int | None = None

    def x_mm(self, trace) -> np.ndarray:
        """The CNC's X (radius, mm) for the cut over one chunk of the trace."""
        n = len(trace)
        if self.reached or n == 0:
            return trace.x_mm
        start = n
        outside = np.flatnonzero(np.abs(trace.x_mm) > self.limit_mm)
        if outside.size:
            start = int(outside[0])
        moving = np.isin(trace.state, _MOVING)
        line = trace.line.astype(np.int64)
        if self._first_line is None:
            first = np.flatnonzero(moving)
            if first.size:
                self._first_line = int(line[first[0]])
                after = np.arange(n) > first[0]
            else:
                after = np.zeros(n, dtype=bool)
        else:
            after = np.ones(n, dtype=bool)
        if self._first_line is not None:
            ended = np.flatnonzero(after & ((line != self._first_line) | ~moving))
            if ended.size:
                start = min(start, int(ended[0]))
        self.reached = start < n
        return np.where(np.arange(n) < start, self.far_mm, trace.x_mm)
