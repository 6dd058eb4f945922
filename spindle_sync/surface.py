"""The workpiece surface: the part's radius over spindle angle and Z, cut tick by tick.

The part is a grid of radii, ``n_stations`` Z stations (bins of ``station_width_mm`` from
``z_start_mm``) by ``bins_per_rev`` angle bins.  **Angles are spindle phase**: angle bin ``i``
(centre ``(i + 0.5) / bins_per_rev`` revolutions) holds the material that passes under the tool
when the spindle phase is there, phase 0 being the encoder index.  A profile the program puts
at phase ``R`` (M154) is therefore cut at bin angle ``R`` when the actuator keeps time, and a
phase error of the cut shows directly as an angle error of the surface.

The blank is a cylinder of ``blank_diameter_mm`` whose axis is ``eccentricity_um`` off the
spindle axis, towards phase ``eccentricity_phase_deg`` (the runout is twice the eccentricity).

Cutting (:meth:`WorkpieceSurface.cut`) takes a chunk of loop ticks: spindle angle
(revolutions, continuous), tool-tip radius and Z.  The tool tip is flat, ``tool_width_mm``
wide, centred on its Z.  Wherever the tip is below the surface the material is removed; the
**chip** of a tick is the radial depth removed relative to what the previous revolution left at
that angle (regenerative: a pass that comes back to an angle finds the surface the previous pass
left, and ticks of one pass over a bin all see the surface before that pass).  Between two
ticks the tool follows a smooth (cubic) path; each bin records the tool's radius where the
spindle passes its centre, so the part is sampled at exact angles whatever the tick rate, and
the chip is integrated over each tick's arc (``csrc/cut.h``).

Examples
--------
A plunge of 50 um per revolution into a 2 mm wide disk of 100 mm, 5 revolutions at 1000 ticks/rev:

>>> import numpy as np
>>> s = WorkpieceSurface(100.0, bins_per_rev=720, station_width_mm=2.0, tool_width_mm=3.0)
>>> angle = np.arange(1, 5001) / 1000.0                  # revolutions
>>> r_tool = 50.0 + 0.010 - 0.050 * angle                 # starts 10 um outside the blank
>>> res = s.cut(angle, r_tool, z_mm=1.0)
>>> round(float(res.chip_um[-1]), 1), float(res.width_mm[-1])    # h = 50 um/rev, b = disk width
(50.0, 2.0)
>>> m = s.station_metrics()[0]
>>> round(m.diameter_mm, 2), round(m.roundness_um, 1)     # the last revolution's spiral step
(99.57, 49.9)
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

__all__ = ["WorkpieceSurface", "CutResult", "StationMetrics", "ProfileFit", "fit_harmonic"]

@dataclass(frozen=True)
class CutResult:
    """What one chunk of ticks removed, one entry per tick.

    Attributes
    ----------
    chip_um : numpy.ndarray
        Chip thickness ``h``: radial depth removed relative to the previous revolution, um,
        averaged over the arc the tick swept and over the engaged width (0 off the work).
        In a radial plunge this is the ``h`` of Eq 4.69.
    width_mm : numpy.ndarray
        Engaged width ``b``: the part of the tool's width that removed material, mm (a partly
        engaged tick counts in proportion to the arc it cut).
    area_mm2 : numpy.ndarray
        Chip cross-section ``b h``, mm^2 (``chip_um / 1000 * width_mm``).
    depth_um : numpy.ndarray
        Largest radial depth removed anywhere under the tool during the tick, um (the depth of
        cut ``b`` of longitudinal turning).
    """
    chip_um: np.ndarray
    width_mm: np.ndarray
    area_mm2: np.ndarray
    depth_um: np.ndarray


@dataclass(frozen=True)
class StationMetrics:
    """Size and form of one Z station.

    Attributes
    ----------
    z_mm : float
        Centre of the station, mm.
    diameter_mm : float
        Mean diameter (twice the mean radius over angle), mm.
    roundness_um : float
        Peak-to-valley of the radius over angle about the **spindle axis**, nothing removed
        (what a probe at the tool sees: runout plus form), um.
    roundness_lsc_um : float
        Peak-to-valley about the least-squares circle (the first harmonic, i.e. the part's
        eccentricity, removed), um.
    cut : bool
        Whether any material of this station was removed.
    """
    z_mm: float
    diameter_mm: float
    roundness_um: float
    roundness_lsc_um: float
    cut: bool


@dataclass(frozen=True)
class ProfileFit:
    """The ``lobes``-harmonic of the depth cut into one station: ``pp/2 cos(Q (theta - phase))``.

    Attributes
    ----------
    lobes : int
        ``Q``, lobes per revolution.
    phase_deg : float
        Angle of the deepest point of the first lobe, deg in ``[0, 360 / Q)``: where the profile
        was cut (the M154 ``R`` convention: depth into the work peaks at ``theta = R``).
    pp_um : float
        Peak-to-peak of that harmonic of the radius, um.
    """
    lobes: int
    phase_deg: float
    pp_um: float


def fit_harmonic(radius_mm: np.ndarray, lobes: int) -> tuple[np.ndarray, np.ndarray]:
    """The ``lobes`` harmonic of the depth cut into each row of a radius grid (bins of equal
    width from spindle phase 0): where its depth peaks and its p-p.

    Parameters
    ----------
    radius_mm : numpy.ndarray
        ``(stations, bins)``, mm.
    lobes : int
        ``Q`` >= 1.

    Returns
    -------
    tuple of numpy.ndarray
        Phase of the deepest point of the first lobe, deg in ``[0, 360/Q)`` (the M154 ``R``
        convention), and the p-p of that harmonic of the radius, um.

    Examples
    --------
    >>> th = np.deg2rad((np.arange(360) + 0.5))
    >>> r = 10.0 - 0.005 * np.cos(2 * (th - np.deg2rad(30.0)))      # cut 5 um deep at 30 deg
    >>> [v.round(3).tolist() for v in fit_harmonic(r[None], 2)]
    [[30.0], [10.0]]
    """
    q = int(lobes)
    if q < 1:
        raise ValueError(f"lobes must be >= 1, got {lobes}")
    r = np.asarray(radius_mm, dtype=float)
    nb = r.shape[-1]
    theta = np.deg2rad((np.arange(nb) + 0.5) * (360.0 / nb))
    # depth into the work = -radius; its harmonic c gives depth ~ |c| cos(Q theta + arg c)
    c = (-(r - r.mean(axis=-1, keepdims=True)) * np.exp(-1j * q * theta)).sum(axis=-1)
    c *= 2.0 / nb
    phase = np.mod(-np.rad2deg(np.angle(c)) / q, 360.0 / q)
    return phase, 2.0 * np.abs(c) * 1000.0


class WorkpieceSurface:
    """Radius of the part over (Z station, spindle-angle bin), cut by chunks of loop ticks.

    Parameters
    ----------
    blank_diameter_mm : float
        Diameter of the blank, mm.
    bins_per_rev : int, optional
        Angle bins per revolution (e.g. 720 or 1024).
    n_stations : int, optional
        Number of Z stations.
    station_width_mm : float, optional
        Width of each Z station, mm (a disk of the thesis' tests is one station of its width).
    z_start_mm : float, optional
        Z of the first station's lower edge, mm.
    eccentricity_um : float, optional
        Offset of the blank's axis from the spindle axis, um (runout p-p = twice this).
    eccentricity_phase_deg : float, optional
        Spindle phase at which the blank's radius is largest, deg.
    tool_width_mm : float, optional
        Width of the flat tool tip along Z, mm; default one station width.
    material : MaterialConfig, optional
        Cutting coefficients of the force the dry run's batch computes as it cuts (Eq 4.69);
        None: no force.
    edge_chip_um : float, optional
        Chip over which the edge forces build up to their full value, um (the ploughing of a
        rounded edge: a tool touching the surface by nanometres does not take the full edge
        force at once; ASSUMPTION).
    sub_samples : int, optional
        Chip samples per bin segment of a tick's arc (1..64); the surface itself is sampled at
        the bin centres, on the tool's path between ticks.

    Examples
    --------
    >>> s = WorkpieceSurface(50.0, bins_per_rev=360, eccentricity_um=10.0, eccentricity_phase_deg=90.5)
    >>> m = s.station_metrics()[0]
    >>> round(m.roundness_um, 2), round(m.roundness_lsc_um, 2)   # runout 20 um, round about its own centre
    (20.0, 0.0)
    >>> int(np.argmax(s.radius_mm[0])), float(s.angles_deg[90])
    (90, 90.5)
    """

    def __init__(self, blank_diameter_mm: float, *, bins_per_rev: int = 720, n_stations: int = 1,
                 station_width_mm: float = 1.0, z_start_mm: float = 0.0,
                 eccentricity_um: float = 0.0, eccentricity_phase_deg: float = 0.0,
                 tool_width_mm: float | None = None, material=None, edge_chip_um: float = 2.0,
                 sub_samples: int = 1):
        if not blank_diameter_mm > 0.0:
            raise ValueError(f"blank_diameter_mm must be > 0, got {blank_diameter_mm}")
        if int(bins_per_rev) < 4:
            raise ValueError(f"bins_per_rev must be >= 4, got {bins_per_rev}")
        if int(n_stations) < 1:
            raise ValueError(f"n_stations must be >= 1, got {n_stations}")
        if not station_width_mm > 0.0:
            raise ValueError(f"station_width_mm must be > 0, got {station_width_mm}")
        tool_width_mm = station_width_mm if tool_width_mm is None else float(tool_width_mm)
        if not tool_width_mm > 0.0:
            raise ValueError(f"tool_width_mm must be > 0, got {tool_width_mm}")
        r_mm = blank_diameter_mm / 2.0
        e_mm = abs(eccentricity_um) / 1000.0
        if e_mm >= r_mm:
            raise ValueError(f"eccentricity_um {eccentricity_um} exceeds the blank radius")
        self.bins_per_rev = int(bins_per_rev)
        self.n_stations = int(n_stations)
        self.station_width_mm = float(station_width_mm)
        self.z_start_mm = float(z_start_mm)
        self.tool_width_mm = tool_width_mm
        self.blank_diameter_mm = float(blank_diameter_mm)
        self.eccentricity_um = float(eccentricity_um)
        self.eccentricity_phase_deg = float(eccentricity_phase_deg)
        # exact radius about the spindle axis of a circle whose centre is e off that axis
        from actuator_rt.rt import blank_ring_mm
        ring = blank_ring_mm(self.bins_per_rev, r_mm, e_mm, eccentricity_phase_deg)
        self._r = np.tile(ring, (self.n_stations, 1)).ravel()      # flat: station * bins + bin
        self._blank = self._r.copy()
        # for a pass split over two chunks: the pass that last cut each bin and the surface before it
        self._last_pass = np.full(self._r.size, np.iinfo(np.int64).min, dtype=np.int64)
        self._before_pass = self._r.copy()
        # per station, an upper bound of the surface a pass may still find (the larger of the
        # present radius and the surface saved for a pass in progress): cutting only lowers both,
        # so the bound is kept per station and refreshed only where a cut touched
        self._top = np.maximum(self._r, self._before_pass).reshape(self.n_stations, -1).max(axis=1)
        self._lead_top = np.full(self.bins_per_rev, -np.inf)
        if not edge_chip_um > 0.0:
            raise ValueError(f"edge_chip_um must be > 0, got {edge_chip_um}")
        if not 1 <= int(sub_samples) <= 64:
            raise ValueError(f"sub_samples must be in 1..64, got {sub_samples}")
        self.sub_samples = int(sub_samples)
        from actuator_rt.rt import Cut
        m = material
        self._cut_block = Cut.block(
            bins_per_rev=self.bins_per_rev, n_stations=self.n_stations,
            station_width_mm=self.station_width_mm, z_start_mm=self.z_start_mm,
            tool_width_mm=self.tool_width_mm, force_on=m is not None,
            kt_n_per_mm2=m.kt_n_per_mm2 if m else 0.0, kte_n_per_mm=m.kte_n_per_mm if m else 0.0,
            kf=m.kf if m else 0.0, kfe_n_per_mm=m.kfe_n_per_mm if m else 0.0,
            edge_chip_um=edge_chip_um, top_mm=r_mm + e_mm + 1e-6, sub_samples=int(sub_samples))
        self._cut = Cut(self._cut_block, self._r, self._before_pass, self._last_pass,
                        self._lead_top)

    # -- geometry ----------------------------------------------------------------------------
    @property
    def angles_deg(self) -> np.ndarray:
        """Centres of the angle bins, deg of spindle phase."""
        return (np.arange(self.bins_per_rev) + 0.5) * (360.0 / self.bins_per_rev)

    @property
    def station_z_mm(self) -> np.ndarray:
        """Centres of the Z stations, mm."""
        return self.z_start_mm + (np.arange(self.n_stations) + 0.5) * self.station_width_mm

    @property
    def radius_mm(self) -> np.ndarray:
        """The present radius, mm, shape ``(n_stations, bins_per_rev)`` (a copy)."""
        return self._r.reshape(self.n_stations, self.bins_per_rev).copy()

    @property
    def radius_view_mm(self) -> np.ndarray:
        """The present radius, mm, shape ``(n_stations, bins_per_rev)``: a read-only view.

        No copy: it changes as the part is cut (take :attr:`radius_mm` to keep a state).

        Examples
        --------
        >>> s = WorkpieceSurface(40.0, bins_per_rev=8)
        >>> v = s.radius_view_mm
        >>> _ = s.cut(np.arange(1, 41) / 20.0, 19.99, z_mm=0.5)
        >>> round(float(v[0, 3]), 3), v.flags.writeable
        (19.99, False)
        """
        v = self._r.reshape(self.n_stations, self.bins_per_rev).view()
        v.flags.writeable = False
        return v

    @property
    def station_top_mm(self) -> np.ndarray:
        """Per station, an upper bound of its radius, mm (read-only): no tool below it cuts.

        Kept without scanning the grid: a cut refreshes the stations it touched.
        """
        v = self._top.view()
        v.flags.writeable = False
        return v

    # -- cutting -----------------------------------------------------------------------------
    @property
    def cut_state(self):
        """The C cut (:class:`actuator_rt.rt.Cut`) bound to this grid: what the dry run's batch
        cuts tick by tick, with the force of the configured material."""
        return self._cut

    def download_block(self) -> np.ndarray:
        """This blank for a cut in another process (the daemon's sim backend, ``BLOCK_CUT``):
        the ``LAYOUT["cut"]`` values of this surface, then the blank's radius, eccentricity
        (mm) and eccentricity phase (deg), from which every station starts
        (:func:`actuator_rt.rt.blank_ring_mm`).

        Examples
        --------
        >>> s = WorkpieceSurface(40.0, bins_per_rev=8, n_stations=3, eccentricity_um=10.0)
        >>> b = s.download_block()
        >>> from actuator_rt.rt import LAYOUT
        >>> b.size == len(LAYOUT["cut"]) + 3, b[-3:].tolist()
        (True, [20.0, 0.01, 0.0])
        """
        return np.concatenate((self._cut_block, [self.blank_diameter_mm / 2.0,
                                                 abs(self.eccentricity_um) / 1000.0,
                                                 self.eccentricity_phase_deg]))

    def refresh_top(self) -> None:
        """Recompute the per-station bound of the stations cut since the last refresh."""
        lo, hi = self._cut.take_touched()
        if hi > lo:
            nb = self.bins_per_rev
            sl = slice(lo * nb, hi * nb)
            self._top[lo:hi] = np.maximum(self._r[sl], self._before_pass[sl]).reshape(
                hi - lo, nb).max(axis=1)

    def cut_tool(self, angle_rev, cnc_radius_mm, actuator_um, z_mm) -> CutResult:
        """Cut with the tool at the CNC's radial position plus the actuator's (+ = into the work).

        Parameters
        ----------
        angle_rev : array_like
            Spindle angle per tick, revolutions, continuous.
        cnc_radius_mm : float or array_like
            Radius the CNC commands the tool to (X / 2 of a diameter-mode lathe), mm.
        actuator_um : float or array_like
            Actuator position, um, positive into the work (a smaller radius).
        z_mm : float or array_like
            Z of the tool tip's centre, mm.

        Returns
        -------
        CutResult
        """
        radius = np.asarray(cnc_radius_mm, dtype=float) - np.asarray(actuator_um, dtype=float) / 1000.0
        return self.cut(angle_rev, radius, z_mm)

    def cut(self, angle_rev, tool_radius_mm, z_mm) -> CutResult:
        """Remove the material under the tool for one chunk of ticks (the C cut, ``csrc/cut.h``).

        Chunks must follow each other in time; the surface keeps what it needs to join them
        (the last tick, and the pass in progress at each bin).

        Parameters
        ----------
        angle_rev : array_like
            Spindle angle per tick, revolutions, continuous (monotonic while cutting).
        tool_radius_mm : float or array_like
            Radius of the tool tip per tick, mm.
        z_mm : float or array_like
            Z of the tool tip's centre per tick, mm.

        Returns
        -------
        CutResult
            Per-tick chip thickness, engaged width, chip area and largest depth.
        """
        a = np.ascontiguousarray(angle_rev, dtype=float).ravel()
        n = a.size
        out = self._cut.run(a, np.broadcast_to(np.asarray(tool_radius_mm, dtype=float), (n,)),
                            np.broadcast_to(np.asarray(z_mm, dtype=float), (n,)))
        self.refresh_top()
        return CutResult(chip_um=out["chip_um"], width_mm=out["width_mm"],
                         area_mm2=out["chip_um"] / 1000.0 * out["width_mm"],
                         depth_um=out["depth_um"])

    # -- metrics -----------------------------------------------------------------------------
    @property
    def cut_stations(self) -> np.ndarray:
        """Per station, whether any of its material was removed (bool)."""
        return (self._r < self._blank).reshape(self.n_stations, -1).any(axis=1)

    def station_metrics(self) -> list[StationMetrics]:
        """Mean diameter, roundness and whether it was cut, for every Z station.

        Returns
        -------
        list of StationMetrics
        """
        r = self.radius_mm
        resid = r - self._harmonic(r, 0) - self._harmonic(r, 1)
        cut = self.cut_stations
        return [StationMetrics(z_mm=float(z), diameter_mm=float(2.0 * r[i].mean()),
                               roundness_um=float(np.ptp(r[i]) * 1000.0),
                               roundness_lsc_um=float(np.ptp(resid[i]) * 1000.0), cut=bool(cut[i]))
                for i, z in enumerate(self.station_z_mm)]

    def profile_error_pp_um(self, desired_radius_mm: Callable[[np.ndarray], np.ndarray] | np.ndarray,
                            stations=None) -> np.ndarray:
        """Peak-to-peak of (radius - desired radius) over angle, um, per station.

        A constant size error does not count (see :meth:`station_metrics` for the size); this
        is the form error against the commanded profile.

        Parameters
        ----------
        desired_radius_mm : callable or array_like
            ``f(angles_deg) -> radius mm`` over the bin centres, or an array of
            ``bins_per_rev`` radii (or ``(n_stations, bins_per_rev)``), mm.
        stations : array_like of int, optional
            Stations to evaluate; default all.

        Returns
        -------
        numpy.ndarray
            um, one per station evaluated.

        Examples
        --------
        >>> s = WorkpieceSurface(50.0, bins_per_rev=360, eccentricity_um=5.0)
        >>> ideal = lambda th: 25.0 + 0.005 * np.cos(np.deg2rad(th))
        >>> s.profile_error_pp_um(ideal).round(4).tolist()
        [0.0005]
        """
        r = self.radius_mm
        if callable(desired_radius_mm):
            desired = np.asarray(desired_radius_mm(self.angles_deg), dtype=float)
        else:
            desired = np.asarray(desired_radius_mm, dtype=float)
        desired = np.broadcast_to(desired, r.shape)
        sel = np.arange(self.n_stations) if stations is None else np.asarray(stations, dtype=int)
        err = r[sel] - desired[sel]
        return np.ptp(err, axis=1) * 1000.0

    def profile_fit(self, lobes: int, stations=None) -> list[ProfileFit]:
        """Fit ``pp/2 cos(Q (theta - phase))`` to the depth cut into each station (harmonic Q).

        Parameters
        ----------
        lobes : int
            ``Q``: 1 (eccentric) or 2 (ellipse), or more.
        stations : array_like of int, optional
            Stations to fit; default all.

        Returns
        -------
        list of ProfileFit
        """
        sel = np.arange(self.n_stations) if stations is None else np.asarray(stations, dtype=int)
        phase, pp = fit_harmonic(self.radius_view_mm[sel], lobes)
        return [ProfileFit(lobes=int(lobes), phase_deg=float(p), pp_um=float(a))
                for p, a in zip(phase, pp)]

    def phase_error_deg(self, lobes: int, program_phase_deg: float = 0.0, stations=None) -> float:
        """Largest angular error between where a profile was cut and where the program put it.

        For each station, the fitted phase of the ``lobes`` harmonic (:meth:`profile_fit`)
        minus the program's ``R`` (phase 0 = the index pulse), wrapped to half a lobe; the
        result is the signed error of largest magnitude (positive: cut late in spindle phase).

        Parameters
        ----------
        lobes : int
            Lobes per revolution of the programmed profile.
        program_phase_deg : float, optional
            The M154 ``R`` word, deg.
        stations : array_like of int, optional
            Stations to compare; default the stations that were cut (all if none was).

        Returns
        -------
        float
            deg, in ``[-180/lobes, 180/lobes)``.

        Examples
        --------
        >>> s = WorkpieceSurface(50.0, bins_per_rev=720, station_width_mm=2.0)
        >>> th = np.arange(1, 4001) / 1000.0                     # 4 revs, an ellipse at R = 30 deg
        >>> depth_mm = 0.020 + 0.015 * np.cos(2 * (2 * np.pi * th - np.deg2rad(33.0)))  # cut 3 deg late
        >>> _ = s.cut(th, 25.0 - depth_mm, z_mm=1.0)
        >>> round(s.phase_error_deg(2, 30.0), 1)
        3.0
        """
        if stations is None:
            cut = [i for i, m in enumerate(self.station_metrics()) if m.cut]
            stations = cut or None
        fits = self.profile_fit(lobes, stations)
        period = 360.0 / int(lobes)
        errs = np.array([(f.phase_deg - program_phase_deg + period / 2.0) % period - period / 2.0
                         for f in fits])
        return float(errs[np.argmax(np.abs(errs))])

    def _harmonic(self, r: np.ndarray, q: int) -> np.ndarray:
        """The q-th angular harmonic of each row of ``r`` (q = 0: the mean)."""
        if q == 0:
            return np.broadcast_to(r.mean(axis=1, keepdims=True), r.shape)
        theta = np.deg2rad(self.angles_deg)
        c = (r * np.exp(-1j * q * theta)).sum(axis=1, keepdims=True) * (2.0 / self.bins_per_rev)
        return np.real(c * np.exp(1j * q * theta))
