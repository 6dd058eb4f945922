"""What a run keeps of the part as it is cut: the part before each operation, and what cut
each Z station.

The dry run (:mod:`spindle_sync.dryrun`) cuts the part inside the C batch, tick by tick with the
force; the live report (:func:`spindle_sync.livejob.result_from_log`) cuts it from the logged tool
positions with the same C cut (:meth:`spindle_sync.surface.WorkpieceSurface.cut_tool`).  Both keep
the record here: a snapshot of the surface when each schedule op begins (for the size before an
operation and the marks it leaves) and, per station, the profile that cut it.  The features of
the finished part and their figures are :mod:`spindle_sync.features`' (against the ideal part);
the station marks here are a summary the run result carries.

Examples
--------
>>> import numpy as np
>>> from spindle_sync.surface import WorkpieceSurface
>>> s = WorkpieceSurface(20.0, bins_per_rev=8, n_stations=2, station_width_mm=1.0, tool_width_mm=0.5)
>>> rec = CutRecord(s, profile_ops={1})
>>> rec.mark(np.array([0.5, 0.5]), np.array([1.0, 1.0]), np.array([1.0, 1.0]), np.array([1, 1]))
>>> rec.station_profile.tolist()                  # station 0 cut by the profile of op 1
[1, -3]
"""

from __future__ import annotations

import numpy as np

__all__ = ["CutRecord", "UNCUT", "ROUND", "MIXED"]

UNCUT = -3
"""Station mark: no tool has touched it."""
ROUND = -1
"""Station mark: cut with no profile on."""
MIXED = -2
"""Station mark: cut while a profile was ramping, or by passes of different kinds."""


class CutRecord:
    """Snapshots at op starts and per-station marks of one part.

    Parameters
    ----------
    surface : spindle_sync.surface.WorkpieceSurface
    profile_ops : set of int
        Schedule indices of the ProfileOn ops.
    """

    def __init__(self, surface, profile_ops):
        self.surface = surface
        self.profile_ops = frozenset(int(i) for i in profile_ops)
        self.snapshots: dict[int, np.ndarray] = {}
        self.station_profile = np.full(surface.n_stations, UNCUT, dtype=np.int64)
        self._last_active = -1

    def ops_began(self, active: int) -> None:
        """Ops up to ``active`` have begun: the part as it is now is the part before each."""
        for i in range(self._last_active + 1, int(active) + 1):
            self.snapshots[i] = self.surface.radius_mm
        self._last_active = max(self._last_active, int(active))

    def mark(self, z_mm: np.ndarray, chip_um: np.ndarray, gain: np.ndarray,
             active: np.ndarray) -> None:
        """Remember, per station, what cut it in a stretch of ticks: a profile at full gain, a
        round pass, or a mix.  Each run of ticks of one kind marks the stations it cut, so the
        marks do not depend on how the run was cut into chunks.

        Parameters
        ----------
        z_mm, chip_um, gain, active : numpy.ndarray
            Per tick: tool Z (mm), chip (um), profile gain, the op that has begun last.
        """
        engaged = np.flatnonzero(chip_um > 0.0)
        if not engaged.size:
            return
        g = gain[engaged]
        act = active[engaged]
        profiles = np.array(sorted(self.profile_ops), dtype=np.int64)
        # the profile of each tick: the last ProfileOn that has begun
        pos = np.searchsorted(profiles, act, side="right") - 1
        prof = profiles[np.maximum(pos, 0)] if profiles.size else np.full(act.size, ROUND)
        kind = np.where(g >= 1.0 - 1e-12, np.where(pos >= 0, prof, MIXED),
                        np.where(g > 1e-12, MIXED, ROUND))
        cuts = np.flatnonzero(np.diff(kind)) + 1
        for a, b in zip(np.concatenate(([0], cuts)), np.concatenate((cuts, [kind.size]))):
            self._mark_run(z_mm[engaged[a:b]], int(kind[a]))

    def _mark_run(self, z: np.ndarray, kind: int) -> None:
        s = self.surface
        w = s.station_width_mm
        half = s.tool_width_mm / 2.0
        s0 = int(np.clip(np.floor((z.min() - half - s.z_start_mm) / w), 0, s.n_stations))
        s1 = int(np.clip(np.ceil((z.max() + half - s.z_start_mm) / w), 0, s.n_stations))
        if s1 <= s0:
            return
        # a station cut by passes of different kinds keeps the marks of each: it is no longer
        # the pure form of either
        seg = self.station_profile[s0:s1]
        self.station_profile[s0:s1] = np.where((seg == UNCUT) | (seg == kind), kind, MIXED)

    def cut_logged(self, angle_rev, x_mm, position_um, z_mm, active, gain) -> np.ndarray:
        """Cut the part from a logged run (tool positions known), in pieces split where a later
        op begins, keeping the record; returns the chip per tick, um."""
        n = len(angle_rev)
        chip = np.zeros(n)
        active = np.asarray(active, dtype=np.int64)
        prev = np.concatenate(([self._last_active], active[:-1]))
        starts = np.flatnonzero(active > np.maximum.accumulate(prev))
        a = 0
        for b in list(starts) + [n]:
            if b > a:
                chip[a:b] = self.surface.cut_tool(angle_rev[a:b], x_mm[a:b], position_um[a:b],
                                                  z_mm[a:b]).chip_um
                self.mark(z_mm[a:b], chip[a:b], gain[a:b], active[a:b])
            if b < n:
                self.ops_began(int(active[b]))
            a = b
        return chip
