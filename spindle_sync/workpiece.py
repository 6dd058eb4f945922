"""The blank and the tool of a dry run: given, or inferred from the program's moves.

Examples
--------
>>> wp = Workpiece(blank_diameter_mm=100.0, z_min_mm=-2.0, z_max_mm=0.0, tool_width_mm=0.4)
>>> wp.n_stations, wp.surface().n_stations
(20, 20)
"""

from __future__ import annotations

from dataclasses import dataclass

from spindle_sync.surface import WorkpieceSurface

__all__ = ["Workpiece", "infer_workpiece", "angle_bins"]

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
    """The blank and the tool of a dry run.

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
        Offset of the blank's axis from the spindle's, um (runout p-p = 2x).
    eccentricity_phase_deg : float
        Spindle phase of the blank's high spot, deg.
    sub_samples : int
        Chip samples per bin segment of a tick's arc (the surface model's resolution along
        the tool's path; the bins record the radius at their centres).
    """
    blank_diameter_mm: float
    z_min_mm: float
    z_max_mm: float
    tool_width_mm: float = 0.4
    station_width_mm: float = 0.1
    bins_per_rev: int = 360
    eccentricity_um: float = 0.0
    eccentricity_phase_deg: float = 0.0
    sub_samples: int = 1

    @property
    def n_stations(self) -> int:
        """Z stations over the part."""
        return max(1, int(round((self.z_max_mm - self.z_min_mm) / self.station_width_mm)))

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

    def as_dict(self) -> dict:
        """JSON-ready form."""
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


def infer_workpiece(moves, *, tool_width_mm: float = 0.4, stock_mm: float = 0.1,
                    max_stations: int = 100) -> Workpiece:
    """A blank that the program's feed moves cut: guessed from the moves when not given.

    The part spans the Z range of the feed moves (at least one tool width); the blank's diameter
    is where the first plunge (a feed in X) starts, or the diameter of a longitudinal feed plus
    ``stock_mm`` on the radius.

    Parameters
    ----------
    moves : iterable of gcode_ext.motion.Move
    tool_width_mm : float
    stock_mm : float
        Radial stock over a longitudinal pass, mm.
    max_stations : int
        The station width grows so that at most this many stations are modelled.

    Returns
    -------
    Workpiece
    """
    feeds = [m for m in moves if m.kind in ("feed", "arc", "thread")]
    if not feeds:
        return Workpiece(100.0, -1.0, 1.0, tool_width_mm)
    diam = 0.0
    zs = []
    for m in feeds:
        (x0, z0), (x1, z1) = m.start, m.end
        zs += [z0, z1]
        if abs(x1 - x0) > 1e-9:
            diam = max(diam, 2.0 * max(abs(x0), abs(x1)))
        else:
            diam = max(diam, 2.0 * (abs(x0) + stock_mm))
    z_lo, z_hi = min(zs), max(zs)
    # a longitudinal pass starts and ends in the air: the part lies inside its travel
    margin = max(tool_width_mm / 2.0 + 0.05, 0.5)
    if z_hi - z_lo > 2.0 * margin + tool_width_mm:
        z_lo, z_hi = z_lo + margin, z_hi - margin
    if z_hi - z_lo < tool_width_mm:
        mid = 0.5 * (z_lo + z_hi)
        z_lo, z_hi = mid - tool_width_mm / 2.0, mid + tool_width_mm / 2.0
    width = max(0.05, (z_hi - z_lo) / max_stations)
    width = max(width, 0.1) if (z_hi - z_lo) > 1.0 else width
    width = (z_hi - z_lo) / max(1, round((z_hi - z_lo) / width))
    return Workpiece(diam, z_lo, z_hi, tool_width_mm, station_width_mm=width)
